"""inverse.fit_bump on generated scenes: renders, seconds and held-out PSNR (and the true map's
own PSNR, same renders) per scene and method.

Methods, each with a budget of 200 iterations from a flat map:

* ``ours``: ``inverse.fit_bump`` with its defaults;
* ``adam``: plain ``mi.ad.Adam`` on the texels (``levels=1, precondition=0``, lr 0.03);
* ``tutorial``: the schedule of Mitsuba's heightmap tutorial (caustics_optimization: Adam on
  the texels, the resolution doubled at fixed iterations, no preconditioner;
  ``levels=3, precondition=0``) - Mitsuba has no bump-map tutorial, this is its
  texture-space height-map recipe.

Scenes: ``scenes.bump_fit.generated`` (fixed seeds; ``issue14`` is the issue's case: 3 views
at 62° fov, two coloured point lights, roughplastic alpha 0.25, slopes up to 50°, 128²
images, 64² map, targets at 1024 spp); the held-out view is rendered at 256 spp with one seed
for the fitted and the true map alike. ``python -m benchmarks.bench_fit_bump --small``
runs the 64² / 32² versions.
"""
from __future__ import annotations

import sys
import time

import numpy as np

METHODS = {"ours": {}, "adam": {"levels": 1, "precondition": 0}, "tutorial": {"levels": 3, "precondition": 0}}
EVAL_SPP = 256


def scenes_list(small=False):
    res, hres = (64, 32) if small else (128, 64)
    base = dict(res=res, height_res=hres)
    return {
        "issue14": (14, "height", dict(base, views=3, lights=2, light_type="point", max_slope=50, alpha=0.25)),
        "height-random": (21, "height", base),
        "tilt-random": (22, "tilt", base),
        "normal-random": (23, "normal", base),
    }


def measure(small=False, methods=METHODS, names=None):
    """{scene: {method: (renders, seconds, held-out PSNR, true map's PSNR)}}."""
    import mitsuba as mi
    import inverse
    from inverse.fit_bump import psnr
    from scenes import bump_fit as bf
    inverse.register()
    out = {}
    for name, (seed, kind, kw) in scenes_list(small).items():
        if names and name not in names:
            continue
        truth_scene, _, _, targets = bf.generated_case(seed, kind, **kw)
        n = len(targets)

        def held_out(s):
            return psnr(np.array(mi.render(s, sensor=n - 1, spp=EVAL_SPP, seed=77)), targets[-1])
        ceiling = held_out(truth_scene)
        rows = {}
        for method, settings in methods.items():
            start, _ = bf.generated(seed, kind, texture=bf.flat_texture(kind, kw["height_res"]), **kw)
            scene = mi.load_dict(start, optimize=False)
            t = time.perf_counter()
            r = inverse.fit_bump(scene, targets[:-1], bf.param_of(kind), sensors=list(range(n - 1)), **settings)
            rows[method] = (r.renders, time.perf_counter() - t, held_out(scene), ceiling)
        out[name] = rows
    return out


def run():
    rows = []
    for name, res in measure().items():
        text = "; ".join(f"{m} {n} r/{s:.0f}s/{p:.1f} dB" for m, (n, s, p, _) in res.items())
        ceiling = next(iter(res.values()))[3]
        rows.append((f"{name} (true map {ceiling:.1f} dB): {text}", res["ours"][1], res["adam"][1]))
    return rows


def _main(argv):
    import argparse
    import mitsuba_plugins
    mitsuba_plugins.register()
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_fit_bump")
    p.add_argument("--small", action="store_true", help="64² images, 32² maps")
    p.add_argument("--scene", action="append", default=None, help="scene name(s) to run")
    args = p.parse_args(argv)
    for name, res in measure(args.small, names=args.scene).items():
        for method, (n, s, psnr_, ceiling) in res.items():
            print(f"{name:14s} {method:9s} renders {n:5d}  {s:7.1f} s  held-out {psnr_:5.1f} dB  "
                  f"(true map {ceiling:5.1f} dB)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
