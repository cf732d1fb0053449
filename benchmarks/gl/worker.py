"""A Renderer in a child process, for llvmpipe thread counts.

llvmpipe takes its rasterizer thread count from LP_NUM_THREADS once, when the
context is created, so one process cannot time 1 and 2 threads side by side
with a Dr.Jit renderer that it also runs. A Worker starts
``python -m benchmarks.gl._child`` with LP_NUM_THREADS=n, keeps a Renderer
there and forwards method calls; meshes stay in the child and come back as
:class:`MeshRef` handles, accepted wherever a Mesh is. Timing happens in the
child (:meth:`Worker.time`), so the pipe's cost is not measured.
"""
from __future__ import annotations

import os
import pickle
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class MeshRef:
    """Handle of a Mesh that lives in a Worker's process."""
    id: int
    n_triangles: int


def _swap(obj, table):
    if isinstance(obj, MeshRef):
        return table[obj.id]
    if isinstance(obj, list):
        return [_swap(o, table) for o in obj]
    if isinstance(obj, tuple):
        return tuple(_swap(o, table) for o in obj)
    if isinstance(obj, dict):
        return {k: _swap(v, table) for k, v in obj.items()}
    return obj


class Worker:
    """``Worker(threads=2, width=512, height=512, **renderer_kwargs)``: a
    child process with LP_NUM_THREADS=threads and a Renderer of that size. ``threads=None``
    leaves llvmpipe's default (one thread per core). Use as a context manager
    or call :meth:`close`.

    - ``w.call("mesh", positions, faces, normals, albedo=...)`` -> MeshRef;
      any Renderer method by name, arguments pickled (numpy arrays are fine).
    - ``w.time("shade", m, vp, eye, lights, repeat=5, warmup=2)`` -> best
      seconds of the pass in the child, with ``read=False`` unless given and
      glFinish after each run.
    - ``w.info`` -> the child's GL renderer string and LP_NUM_THREADS.
    """

    def __init__(self, threads: int | None = None, width: int = 512, height: int = 512, **renderer_kwargs):
        env = dict(os.environ)
        if threads is None:
            env.pop("LP_NUM_THREADS", None)
        else:
            env["LP_NUM_THREADS"] = str(int(threads))
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self._p = subprocess.Popen([sys.executable, "-m", "benchmarks.gl._child"], cwd=root, env=env,
                                   stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        self.threads = threads
        self.info = self._rpc("__init__", (width, height), renderer_kwargs)

    def _rpc(self, name, args, kwargs):
        if self._p is None:
            raise RuntimeError("benchmarks.gl.Worker: closed")
        pickle.dump((name, args, kwargs), self._p.stdin, protocol=pickle.HIGHEST_PROTOCOL)
        self._p.stdin.flush()
        try:
            ok, value = pickle.load(self._p.stdout)
        except EOFError:
            raise RuntimeError(f"benchmarks.gl.Worker: child died (exit code {self._p.wait()})") from None
        if not ok:
            raise RuntimeError(f"benchmarks.gl.Worker: {name} failed in the child:\n{value}")
        return value

    def call(self, method: str, *args, **kwargs):
        return self._rpc("call", (method, args), kwargs)

    def mesh(self, *args, **kwargs) -> MeshRef:
        return self.call("mesh", *args, **kwargs)

    def time(self, method: str, *args, repeat: int = 5, warmup: int = 2, **kwargs) -> float:
        kwargs.setdefault("read", False)
        return self._rpc("time", (method, args, repeat, warmup), kwargs)

    def close(self):
        if self._p is not None:
            try:
                self._rpc("exit", (), {})
            except RuntimeError:
                pass
            self._p.stdin.close()
            self._p.wait()
            self._p.stdout.close()
            self._p = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


def _serve():
    import traceback

    # The protocol owns the original stdout; prints (ours or a library's) go to stderr.
    proto_out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    proto_in = sys.stdin.buffer
    from benchmarks.gl import renderer as R
    from benchmarks.gl import time_pass

    r, meshes = None, {}
    while True:
        try:
            name, args, kwargs = pickle.load(proto_in)
        except EOFError:
            return
        try:
            if name == "exit":
                value = None
            elif name == "__init__":
                r = R.Renderer(*args, **kwargs)
                value = r.info
            elif name == "call":
                method, margs = args
                value = getattr(r, method)(*_swap(list(margs), meshes), **_swap(kwargs, meshes))
                if isinstance(value, R.Mesh):
                    meshes[len(meshes)] = value
                    value = MeshRef(len(meshes) - 1, value.n_triangles)
            elif name == "time":
                method, margs, repeat, warmup = args
                fn, a, k = getattr(r, method), _swap(list(margs), meshes), _swap(kwargs, meshes)
                value = time_pass(lambda: fn(*a, **k), repeat, warmup=warmup, renderer=r)
            else:
                raise ValueError(f"unknown request {name!r}")
            reply = (True, value)
        except Exception:
            reply = (False, traceback.format_exc())
        pickle.dump(reply, proto_out, protocol=pickle.HIGHEST_PROTOCOL)
        proto_out.flush()
        if name == "exit":
            return

