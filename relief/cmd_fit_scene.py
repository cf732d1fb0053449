"""``relief fit scene``: fit light and shape poses to target images through
the rasterizer's visibility gradients (:func:`inverse.fit_scene`)."""
from __future__ import annotations

import json
import os

from mitsuba_plugins import ReliefError


def add_scene_parser(kinds):
    from .scene_args import add_scene_args
    p = kinds.add_parser("scene", help="fit light positions and shape poses (raster visibility gradients)",
                         description="Fit light positions, shape translations and rotations so that the "
                                     "rasterizer's renders match the targets (Adam; shadows and silhouettes "
                                     "are differentiable).")
    add_scene_args(p)
    p.add_argument("--target", action="append", required=True, metavar="IMAGE",
                   help="target image (EXR, or PNG/JPEG taken as sRGB), one per sensor in order")
    p.add_argument("--fit", action="append", required=True, metavar="KEY=HOW",
                   help="mi.traverse key and how to fit it: value, translate, rotate:AX,AY,AZ or vertex:I "
                        "(e.g. lamp.position=value, box.vertex_positions=rotate:0,1,0, "
                        "caster.vertex_positions=vertex:2); repeatable")
    p.add_argument("-o", "--outdir", default="out/fit_scene", help="output folder (default out/fit_scene)")
    p.add_argument("--iterations", type=int, default=100, help="Adam steps (default 100)")
    p.add_argument("--lr", type=float, default=0.02, help="Adam's learning rate (default 0.02)")
    p.add_argument("--spp", type=int, default=4, help="raster samples per pixel, a square (default 4)")
    p.add_argument("--shadows", default="map", help="raster shadows (default map)")
    p.add_argument("--checkpoint-every", type=int, default=0, metavar="N",
                   help="write a checkpoint every N steps (and at the end)")
    p.add_argument("--checkpoint", default=None, metavar="PATH",
                   help="checkpoint file (default OUTDIR/checkpoint.npz)")
    p.add_argument("--resume", action="store_true", help="continue the fit from its checkpoint")
    p.set_defaults(func=run_scene)


def parse_fit(specs) -> dict:
    """{key: how} from KEY=HOW strings."""
    out = {}
    for s in specs:
        key, sep, how = s.partition("=")
        if not sep or not key:
            raise ReliefError(f"--fit: expected KEY=HOW, got {s!r}")
        if how.startswith("rotate:"):
            try:
                axis = [float(x) for x in how[len("rotate:"):].split(",")]
            except ValueError:
                axis = []
            if len(axis) != 3:
                raise ReliefError(f"--fit {s!r}: expected rotate:AX,AY,AZ (three numbers)")
            out[key] = ("rotate", axis)
        elif how.startswith("vertex:"):
            i = how[len("vertex:"):]
            if not i.isdigit():
                raise ReliefError(f"--fit {s!r}: expected vertex:I (a vertex index)")
            out[key] = ("vertex", int(i))
        elif how in ("value", "translate"):
            out[key] = how
        else:
            raise ReliefError(f"--fit {s!r}: expected value, translate, rotate:AX,AY,AZ or vertex:I, got {how!r}")
    return out


def run_scene(args):
    import numpy as np

    import inverse
    import raster
    from .cmd_fit import load_fit_scene, plot_history, read_targets
    from mitsuba_plugins.imageio import atomic_path, write_image
    from .option_checks import integer, number
    integer(args, "iterations", 1)
    number(args, "lr", 0, strict=True)
    integer(args, "spp", 1, square=True)
    integer(args, "checkpoint_every", 0)
    params = parse_fit(args.fit)
    scene = load_fit_scene(args)
    targets = read_targets(args.target)
    result = inverse.fit_scene(scene, targets, params, iterations=args.iterations, lr=args.lr, spp=args.spp,
                               shadows=args.shadows,
                               checkpoint=args.checkpoint or os.path.join(args.outdir, "checkpoint.npz"),
                               checkpoint_every=args.checkpoint_every, resume=args.resume, progress=True)
    os.makedirs(args.outdir, exist_ok=True)
    written = [plot_history(os.path.join(args.outdir, "loss.png"), result, "latents")]
    for k in range(len(targets)):
        img = np.asarray(raster.render(scene, sensor=k, spp=args.spp, shadows=args.shadows).color)
        written += write_image(os.path.join(args.outdir, f"fit{k}.exr"), img)
    summary = {"fit": {k: (list(v) if isinstance(v, tuple) else v) for k, v in params.items()},
               "value": {k: v.tolist() for k, v in result.value.items()}, "targets": args.target,
               "iterations": args.iterations, "lr": args.lr, "spp": args.spp, "shadows": args.shadows,
               "renders": result.renders, "seconds": result.seconds, "history": result.history}
    path = os.path.join(args.outdir, "results.json")
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            json.dump(summary, f, indent=1)
    written.append(path)
    for key, v in result.value.items():
        print(f"{key}: {np.round(v, 5).tolist()}")
    print("wrote " + ", ".join(written))
    return 0
