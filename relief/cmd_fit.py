"""``relief fit KIND ...``: fit scene parameters to target images.

One sub-subcommand per kind of fit; ``_KINDS`` maps its name to the function
that adds its parser (``add(kinds_subparsers)``), so another kind (``fit
bump``) slots in with one line and can reuse :func:`add_common_args`,
:func:`load_fit_scene` and :func:`write_outputs`.

    relief fit ior SCENE.xml --target t.exr --param KEY --init 1.3 [--method lm]
                             [--checkpoint-every N] [--resume] [-o out/fit_ior]
"""
from __future__ import annotations

import importlib
import json
import os

from mitsuba_plugins import ReliefError

IOR_METHODS = ("scan", "lm", "bfgs", "adam")     # inverse.fit_ior.METHODS (not imported: keeps --help fast)

# kind -> "module:function" adding its parser to the ``fit`` subparsers
_KINDS = {
    "ior": "relief.cmd_fit:add_ior_parser",
    "bump": "relief.cmd_fit_bump:add_bump_parser",
    "scene": "relief.cmd_fit_scene:add_scene_parser",
}


def add_parser(sub):
    p = sub.add_parser("fit", help="fit scene parameters (ior, ...) to target images",
                       description="Fit scene parameters to target images; one subcommand per kind of fit.")
    kinds = p.add_subparsers(dest="kind", required=True, metavar="KIND")
    for spec in _KINDS.values():
        mod, fn = spec.split(":")
        getattr(importlib.import_module(mod), fn)(kinds)


def add_common_args(p, default_outdir: str):
    """Options every fit shares."""
    from .scene_args import add_scene_args
    add_scene_args(p)
    p.add_argument("--target", action="append", required=True, metavar="IMAGE",
                   help="target image (EXR, or PNG/JPEG taken as sRGB); one per sensor where a fit allows several")
    p.add_argument("--param", required=True, metavar="KEY", help="mi.traverse key of the parameter to fit")
    p.add_argument("-o", "--outdir", default=default_outdir, help=f"output folder (default {default_outdir})")
    p.add_argument("--spp", type=int, default=None, help="samples per pixel of every render (default: the scene's sampler count; "
                   "fit ior's scan: four times it)")
    p.add_argument("--seed", type=int, default=0, help="the fixed seed of every render (default 0)")
    p.add_argument("--max-steps", type=int, default=None, help="steps at most")
    p.add_argument("--checkpoint-every", type=int, default=0, metavar="N",
                   help="write a checkpoint every N steps (and at the end)")
    p.add_argument("--checkpoint", default=None, metavar="PATH",
                   help="checkpoint file (default OUTDIR/checkpoint.npz)")
    p.add_argument("--resume", action="store_true", help="continue the fit from its checkpoint")


def check_common_numbers(args):
    """The numeric options every fit shares, before anything is loaded."""
    from .option_checks import integer, seed_option
    integer(args, "spp", 1)
    seed_option(args)
    integer(args, "max_steps", 1)
    integer(args, "checkpoint_every", 0)


def load_fit_scene(args):
    """Register relief's plugins and inverse's integrator, then load the scene."""
    import inverse
    from .scene_args import load_scene
    inverse.register(args.variant)
    return load_scene(args.scene, args.variant)


def read_targets(paths):
    from mitsuba_plugins.imageio import read_image
    return [read_image(p) for p in paths]


def checkpoint_path(args):
    return args.checkpoint or os.path.join(args.outdir, "checkpoint.npz")


def write_outputs(outdir: str, result, param_label: str, image=None, extra=None) -> list[str]:
    """results.json, loss.png (loss and parameter per step) and fit.exr/.png."""
    from mitsuba_plugins.imageio import atomic_path, write_image
    os.makedirs(outdir, exist_ok=True)
    written = []
    summary = {"value": _jsonable(result.value), "renders": result.renders, "seconds": result.seconds,
               "method": result.method, "status": result.status, "converged": result.converged,
               "message": result.message,
               "history": result.history, **(extra or {})}
    path = os.path.join(outdir, "results.json")
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            json.dump(summary, f, indent=1)
    written.append(path)
    written.append(plot_history(os.path.join(outdir, "loss.png"), result, param_label))
    if image is not None:
        written += write_image(os.path.join(outdir, "fit.exr"), image)
    return written


def plot_history(path: str, result, param_label: str) -> str:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from mitsuba_plugins.imageio import atomic_path
    steps = [h["step"] for h in result.history]
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.4))
    a.semilogy(steps, np.maximum(result.losses, 1e-30), "o-", ms=3)
    a.set_xlabel("step")
    a.set_ylabel("loss (MSE)")
    a.grid(alpha=0.3)
    b.plot(steps, result.values, "o-", ms=3, color="C1")
    b.set_xlabel("step")
    b.set_ylabel(param_label)
    b.grid(alpha=0.3)
    fig.suptitle(f"{result.method}: {result.renders} renders, {result.seconds:.1f} s")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
    return path


def _jsonable(v):
    try:
        return float(v)
    except TypeError:
        return [float(x) for x in v]


# -- fit ior ---------------------------------------------------------------------
def add_ior_parser(kinds):
    p = kinds.add_parser("ior", help="fit an index of refraction (a relief_dielectric's eta)",
                         description="Fit the eta of a relief_dielectric so the render matches the target.")
    add_common_args(p, "out/fit_ior")
    p.add_argument("--init", type=float, required=True, help="starting eta")
    p.add_argument("--method", choices=IOR_METHODS, default="scan",
                   help="scan (default: coarse scan + Brent, derivative-free), lm, bfgs or adam")
    p.add_argument("--bounds", type=float, nargs=2, default=(1.0, 2.5), metavar=("LO", "HI"),
                   help="scan: range of eta scanned (default 1.0 2.5)")
    p.add_argument("--xtol", type=float, default=None,
                   help="scan: final bracket width (default 1e-3); lm/bfgs: stall tolerance (default 1e-4)")
    p.add_argument("--lr", type=float, default=0.02, help="Adam's learning rate (default 0.02)")
    p.add_argument("--max-depth", type=int, default=None,
                   help="path depth of the renders (-1: unlimited; default: the scene's integrator's, "
                        "6 without one)")
    p.set_defaults(func=run_ior)


def _check_ior_numbers(args):
    from .option_checks import bounds, integer, number
    check_common_numbers(args)
    for dest in ("init", "xtol", "lr"):
        number(args, dest, 0, strict=True)
    bounds(args)
    if args.max_depth != -1:          # -1: unlimited, as Mitsuba's path
        integer(args, "max_depth", 1)


def loss_at_value(result, target):
    """The loss at ``result.value``: the step that evaluated it (the method's
    own loss; scan's is the decorrelated error), else the mean squared error
    of the render there (Adam's value is the step after its last render)."""
    import numpy as np
    for h in reversed(result.history):
        if h["value"] == result.value:
            return float(h["loss"])
    if result.final_image is None:
        return None
    return float(np.mean((np.asarray(result.final_image, np.float64) - np.asarray(target, np.float64)) ** 2))


def run_ior(args):
    import inverse
    if len(args.target) != 1:
        raise ReliefError(f"--target: fit ior takes one target image, got {len(args.target)}")
    _check_ior_numbers(args)
    scene = load_fit_scene(args)
    (target,) = read_targets(args.target)
    result = inverse.fit_ior(scene, target, args.param, init=args.init, method=args.method, spp=args.spp or 0,
                             seed=args.seed, max_steps=args.max_steps, lr=args.lr, max_depth=args.max_depth,
                             bounds=tuple(args.bounds), xtol=args.xtol,
                             checkpoint=checkpoint_path(args), checkpoint_every=args.checkpoint_every,
                             resume=args.resume, progress=True)
    value_loss = loss_at_value(result, target)
    for path in write_outputs(args.outdir, result, f"eta ({args.param})", result.final_image,
                              {"loss": value_loss, "param": args.param, "init": args.init,
                               "target": args.target[0]}):
        print(path)
    loss = f", loss {value_loss:.4e} at {result.value:.6f}" if value_loss is not None else ""
    print(f"fit ior: {args.param} = {result.value:.6f} [{result.status}] ({result.message}; "
          f"{len(result.history)} steps, {result.renders} renders, {result.seconds:.1f} s{loss})")
    return 0
