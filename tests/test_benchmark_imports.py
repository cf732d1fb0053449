"""The benchmarks import only the project's packages and libraries: no
sys.path entries into the tests, no test modules (their shared builders and
gradient checks live in scenes.common and inverse.gradient_check), and every
project module they import exists (bench_visibility_gradients once lost its
helper when the tests moved, and make bench failed)."""
import ast
import importlib.util
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCH = os.path.join(ROOT, "benchmarks")
PROJECT = ("benchmarks", "inverse", "mitsuba_plugins", "raster", "relief", "scenes")


def _imports(tree):
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
    return names


def test_benchmarks_import_no_test_helpers():
    checked = 0
    for name in sorted(os.listdir(BENCH)):
        if not name.endswith(".py"):
            continue
        src = open(os.path.join(BENCH, name)).read()
        assert "sys.path" not in src, f"benchmarks/{name} changes sys.path"
        for mod in _imports(ast.parse(src)):
            top = mod.split(".")[0]
            assert not (top.startswith("test_") or (top.startswith("_") and not top.startswith("__"))), \
                f"benchmarks/{name} imports the test helper {mod!r}"
            if top in PROJECT:
                assert importlib.util.find_spec(mod) is not None, f"benchmarks/{name} imports {mod!r}: no such module"
                checked += 1
    assert checked >= 10
