"""Entry point of a Worker's child process: ``python -m benchmarks.gl._child``
(kept apart from worker.py, which the package imports, so runpy does not run
a module that is already loaded)."""
from benchmarks.gl.worker import _serve

if __name__ == "__main__":
    _serve()
