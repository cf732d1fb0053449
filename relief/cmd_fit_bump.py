"""``relief fit bump``: fit a bump map (height, tilt or normal map texels) to
one target image per sensor.

    relief fit bump SCENE.xml --target v0.exr --target v1.exr --param KEY
                    [--iterations N] [--lr 0.03] [--smoothness 0] [--levels 1]
                    [--precondition L] [--sensors 0,1] [--backend mitsuba|raster]
                    [--free-texels] [--starts current,search,START.exr]
                    [--checkpoint-every N] [--resume] [-o out/fit_bump]

Writes, into the output folder: ``texture.exr`` (the fitted texture data, rows
as Mitsuba's bitmap stores them, so it loads back as the same texture),
``loss.png`` (loss and texel RMS per iteration), ``results.json`` (settings
and history) and ``view<k>.exr``/``.png`` (the last iteration's renders).
"""
from __future__ import annotations

import json
import os

from mitsuba_plugins import ReliefError


def add_bump_parser(kinds):
    from .cmd_fit import add_common_args
    p = kinds.add_parser("bump", help="fit a bump/normal map texture to one target image per sensor",
                         description="Fit the texels of a height, tilt or normal map (Adam, coarse to fine, "
                                     "Sobolev-preconditioned) so the renders of the sensors match the targets.")
    add_common_args(p, "out/fit_bump")
    p.add_argument("--iterations", type=int, default=None, metavar="N",
                   help="Adam iterations (default 200; --max-steps is the same)")
    p.add_argument("--lr", type=float, default=0.03, help="Adam's learning rate in texture units (default 0.03)")
    p.add_argument("--smoothness", type=float, default=0.0,
                   help="weight of the squared texel-difference penalty (default 0)")
    p.add_argument("--levels", type=int, default=1, help="coarse-to-fine stages, halving each (default 1)")
    p.add_argument("--precondition", type=float, default=None, metavar="LAMBDA",
                   help="λ of the (I + λL)^-1 preconditioner at full resolution (default: map size / 8; 0: off)")
    p.add_argument("--sensors", default=None, metavar="I,J,...",
                   help="sensor indices the targets belong to, in order (default: all sensors)")
    p.add_argument("--backend", choices=("mitsuba", "raster"), default="mitsuba",
                   help="mitsuba (the scene's integrator, default) or raster (noise-free direct light)")
    p.add_argument("--raster-spp", type=int, default=4, help="samples per pixel of the raster backend (a square)")
    p.add_argument("--free-texels", action="store_true",
                   help="fit a tilt or normal map's slopes texel by texel (default: as the gradient of a height "
                        "field, the integrability constraint)")
    p.add_argument("--starts", default=None, metavar="S,S,...",
                   help="fit from each start and keep the fit whose renders match the targets best "
                        "(inverse.fit_bump_starts): current (the scene's texture), search (the per-texel "
                        "search) or an EXR texture; default: the scene's texture alone")
    p.set_defaults(func=run_bump)


def _sensors(text):
    if text is None:
        return None
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ReliefError(f"--sensors: expected comma-separated indices, got {text!r}") from None


def _starts(text):
    """None, or the starts of ``--starts``: names kept, EXR paths read."""
    if text is None:
        return None
    from mitsuba_plugins.imageio import read_exr
    starts = [x.strip() for x in text.split(",") if x.strip()]
    if not starts:
        raise ReliefError(f"--starts: expected current, search or EXR paths, comma-separated, got {text!r}")
    return [x if x in ("current", "search") else read_exr(x) for x in starts]


def _check_numbers(args):
    from .cmd_fit import check_common_numbers
    from .option_checks import integer, number
    check_common_numbers(args)
    for dest in ("iterations", "levels"):
        integer(args, dest, 1)
    integer(args, "raster_spp", 1, square=args.backend == "raster")
    number(args, "lr", 0, strict=True)
    for dest in ("smoothness", "precondition"):
        number(args, dest, 0, strict=False)


def run_bump(args):
    import inverse
    from .cmd_fit import checkpoint_path, load_fit_scene, plot_history, read_targets
    from mitsuba_plugins.imageio import atomic_path, write_exr, write_image
    _check_numbers(args)
    iterations = args.iterations if args.iterations is not None else (args.max_steps or 200)
    sensors = _sensors(args.sensors)
    scene = load_fit_scene(args)
    targets = read_targets(args.target)
    starts = _starts(args.starts)
    if starts is not None and (args.checkpoint_every or args.resume or args.checkpoint):
        raise ReliefError("--starts: not with --checkpoint, --checkpoint-every or --resume "
                          "(one checkpoint file cannot hold several fits)")
    settings = dict(iterations=iterations, lr=args.lr, smoothness=args.smoothness, levels=args.levels,
                    precondition=args.precondition, sensors=sensors, spp=args.spp or 0, seed=args.seed,
                    backend=args.backend, raster_spp=args.raster_spp,
                    integrable=False if args.free_texels else None, progress=True)
    if starts is None:
        result = inverse.fit_bump(scene, targets, args.param, checkpoint=checkpoint_path(args),
                                  checkpoint_every=args.checkpoint_every, resume=args.resume, **settings)
    else:
        result = inverse.fit_bump_starts(scene, targets, args.param, starts=starts, **settings)
    os.makedirs(args.outdir, exist_ok=True)
    written = []
    tex = os.path.join(args.outdir, "texture.exr")
    write_exr(tex, result.value)
    written.append(tex)
    written.append(plot_history(os.path.join(args.outdir, "loss.png"), result, "texel RMS"))
    if result.final_image is not None:
        for k, img in enumerate(result.final_image):
            written += write_image(os.path.join(args.outdir, f"view{k}.exr"), img)
    summary = {"param": args.param, "targets": args.target, "sensors": sensors, "texture": tex,
               "shape": list(result.value.shape), "iterations": iterations, "lr": args.lr,
               "smoothness": args.smoothness, "levels": args.levels, "precondition": args.precondition,
               "backend": args.backend, "integrable": not args.free_texels, "starts": args.starts,
               "renders": result.renders, "seconds": result.seconds,
               "method": result.method, "status": result.status, "message": result.message,
               "history": result.history}
    path = os.path.join(args.outdir, "results.json")
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            json.dump(summary, f, indent=1)
    written.append(path)
    for p in written:
        print(p)
    loss = f", final loss {result.history[-1]['loss']:.4e}" if result.history else ""
    print(f"fit bump: {args.param} {tuple(result.value.shape)} [{result.status}] ({result.message}; "
          f"{result.renders} renders, "
          f"{result.seconds:.1f} s{loss})")
    return 0
