"""Bump-map fit: seconds per iteration, relief_bumpmap vs Mitsuba's bumpmap in the same fit.

Case: scenes.bump_fit at 128² images, a 64² height map, 3 views, two point
lights, direct integrator, 12 spp (the goal case of issue 6). Each timed call
runs ``ITERS`` iterations of ``inverse.fit_bump`` with its default three
stages (the renders cost the same at every stage: the texture is always
64²), setup included; the row reports seconds per iteration. Rows:

* ``mitsuba``: relief_bumpmap vs the built-in bumpmap, both through
  ``mi.render``-equivalent integrator passes (the issue's 1.1x budget);
* ``raster``: the raster backend (noise-free direct light, 2x2 samples) with
  relief_bumpmap vs the built-in bumpmap fit through Mitsuba.

``python -m benchmarks.bench_fit_bump --goal`` runs the whole 200-iteration
fit instead and prints the PSNR of the view held out of the fit.
"""
from __future__ import annotations

import sys
import time

ITERS = 5


def _case(bsdf, heights="noise", res=128, height_res=64, lights="white"):
    import mitsuba as mi
    from scenes import bump_fit as bf
    scene = mi.load_dict(bf.bump_fit(res=res, height_res=height_res, heights=heights, bsdf=bsdf, lights=lights))
    return scene


def _targets(res=128, height_res=64, lights="white", spp=144):
    import mitsuba as mi
    from scenes import bump_fit as bf
    truth = mi.load_dict(bf.bump_fit(res=res, height_res=height_res, lights=lights))
    return bf.render_targets(truth, spp=spp)


def run():
    import inverse
    from scenes import bump_fit as bf
    from .timing import interleaved
    targets = _targets()
    train = targets[:-1]
    sensors = [0, 1, 2]
    ours_scene, ref_scene = _case("relief_bumpmap"), _case("bumpmap")

    def fit(scene, backend="mitsuba"):
        return lambda: inverse.fit_bump(scene, train, bf.PARAM, sensors=sensors, iterations=ITERS,
                                        levels=3, backend=backend)
    rows = []
    a, b = interleaved(fit(ours_scene), fit(ref_scene), repeat=5, warmup=1)
    rows.append(("mitsuba: relief_bumpmap vs bumpmap [s/iter]", a / ITERS, b / ITERS))
    a, b = interleaved(fit(ours_scene, "raster"), fit(ref_scene), repeat=5, warmup=1)
    rows.append(("raster backend vs bumpmap via mitsuba [s/iter]", a / ITERS, b / ITERS))
    return rows


def goal(iterations=200, lights="white", bsdf="relief_bumpmap", backend="mitsuba", **kw):
    """The issue's goal case end to end; returns a dict of measured numbers."""
    import mitsuba as mi
    import numpy as np
    import inverse
    from inverse.fit_bump import psnr
    from scenes import bump_fit as bf
    targets = _targets(lights=lights)
    truth = mi.load_dict(bf.bump_fit(lights=lights, bsdf=bsdf))
    n = len(truth.sensors())
    ceiling = psnr(np.array(mi.render(truth, sensor=n - 1, spp=144, seed=5000)), targets[-1])
    scene = _case(bsdf, heights="flat" if bsdf == "relief_bumpmap" else "noise", lights=lights)
    start = psnr(np.array(mi.render(scene, sensor=n - 1, spp=144, seed=5000)), targets[-1])
    t = time.perf_counter()
    result = inverse.fit_bump(scene, targets[:-1], bf.PARAM, sensors=list(range(n - 1)),
                              iterations=iterations, backend=backend, progress=True, **kw)
    seconds = time.perf_counter() - t
    views = [psnr(np.array(mi.render(scene, sensor=s, spp=144, seed=5000 + s)), targets[s]) for s in range(n)]
    return {"held_out_psnr": views[-1], "train_psnr": views[:-1], "start_psnr": start,
            "true_heights_psnr": ceiling, "iterations": iterations, "seconds_per_iteration": seconds / iterations,
            "final_loss": result.history[-1]["loss"], "settings": {"lights": lights, "bsdf": bsdf,
                                                                  "backend": backend, **kw}}


def _main(argv):
    import argparse
    import mitsuba_plugins
    mitsuba_plugins.register()
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_fit_bump")
    p.add_argument("--goal", action="store_true", help="run the 200-iteration goal fit and report PSNR")
    p.add_argument("--iterations", type=int, default=200)
    p.add_argument("--lights", default="white")
    p.add_argument("--bsdf", default="relief_bumpmap")
    p.add_argument("--backend", default="mitsuba")
    p.add_argument("--levels", type=int, default=3)
    p.add_argument("--precondition", type=float, default=None)
    p.add_argument("--lr", type=float, default=0.03)
    args = p.parse_args(argv)
    if args.goal:
        res = goal(args.iterations, args.lights, args.bsdf, args.backend, levels=args.levels,
                   precondition=args.precondition, lr=args.lr)
        for k, v in res.items():
            print(f"{k}: {v}")
        return 0
    for case, ours, ref in run():
        print(f"{case}: ours {ours:.4f} s, reference {ref:.4f} s, ratio {ours / ref:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
