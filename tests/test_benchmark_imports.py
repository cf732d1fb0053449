"""The benchmarks borrow reference helpers from the tests (finite differences,
scene builders) through sys.path entries: every such module they import must
exist in one of the folders they add (bench_visibility_gradients lost its
helper when the tests moved to tests/raster/core, and make bench failed)."""
import ast
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCH = os.path.join(ROOT, "benchmarks")


def _added_folders(src):
    """Folders a module puts on sys.path: os.path.join(os.path.dirname(__file__), "..", ...) literals."""
    out = []
    for m in re.finditer(r"sys\.path\.insert\(0, os\.path\.join\(os\.path\.dirname\(__file__\), ([^)]*)\)\)", src):
        parts = [ast.literal_eval(p.strip()) for p in m.group(1).split(",")]
        out.append(os.path.normpath(os.path.join(BENCH, *parts)))
    return out


def _borrowed(tree):
    """Modules imported anywhere in the file that are not packages of the
    project or libraries: the tests' helpers (test_*, _*)."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
    return {n for n in names if n.startswith("test_") or (n.startswith("_") and not n.startswith("__"))}


def test_benchmarks_find_the_test_helpers_they_import():
    checked = 0
    for name in sorted(os.listdir(BENCH)):
        if not name.endswith(".py"):
            continue
        src = open(os.path.join(BENCH, name)).read()
        folders = _added_folders(src)
        for mod in _borrowed(ast.parse(src)):
            assert any(os.path.exists(os.path.join(f, mod + ".py")) for f in folders), \
                f"benchmarks/{name} imports {mod!r}, found in none of {folders}"
            checked += 1
    assert checked >= 3
