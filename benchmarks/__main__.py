"""python -m benchmarks [NAME ...]: run bench_*.py modules (all, or those named, with or
without the bench_ prefix), print ratio tables."""
from __future__ import annotations

import importlib
import pkgutil
import sys

import benchmarks


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    import mitsuba_plugins
    mitsuba_plugins.register()
    mods = sorted(m.name for m in pkgutil.iter_modules(benchmarks.__path__) if m.name.startswith("bench_"))
    if argv:
        unknown = [a for a in argv if a not in mods and f"bench_{a}" not in mods]
        if unknown:
            print(f"unknown benchmark(s) {unknown}; expected some of {[m[6:] for m in mods]}", file=sys.stderr)
            return 2
        mods = [m for m in mods if m in argv or m[6:] in argv]
    for name in mods:
        mod = importlib.import_module(f"benchmarks.{name}")
        print(f"\n== {name}: {(mod.__doc__ or '').strip().splitlines()[0] if mod.__doc__ else ''}")
        rows = mod.run()
        width = max([len(r[0]) for r in rows] + [10])
        print(f"{'case':<{width}}  {'ours [ms]':>10}  {'ref [ms]':>10}  {'ratio':>6}")
        for case, ours, ref in rows:
            print(f"{case:<{width}}  {ours * 1e3:10.2f}  {ref * 1e3:10.2f}  {ours / ref:6.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
