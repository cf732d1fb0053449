"""``relief render SCENE -o out.exr``: path-trace with Mitsuba, write EXR + PNG preview."""
from __future__ import annotations

from .load_errors import one_line
from .option_checks import integer, seed_option
from .scene_args import add_scene_args, load_scene


def add_parser(sub):
    p = sub.add_parser("render", help="render a scene with Mitsuba into an EXR and a PNG preview")
    add_scene_args(p)
    p.add_argument("-o", "--output", default="out/render.exr", help="output .exr (a .png preview is written beside it)")
    p.add_argument("--spp", type=int, default=None, help="samples per pixel (default: the scene's sampler)")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0); the render is the mean of up to 8 passes, pass i at Mitsuba seed (seed * 1000003 + i) mod 2^32")
    p.set_defaults(func=run)


def render_with_progress(scene, spp=None, seed=0, passes=None, desc="render"):
    """Render in passes of equal spp (one progress step each) and average them:
    the estimate of one render with the total spp."""
    import drjit as dr
    import mitsuba as mi
    import numpy as np
    from tqdm import tqdm
    sensor = scene.sensors()[0]
    total = spp or sensor.sampler().sample_count()
    passes = passes or max(1, min(8, total // 4))
    while total % passes:
        passes -= 1
    acc = None
    for i in tqdm(range(passes), desc=desc, unit="pass", leave=False):
        # Mitsuba takes a UInt32 seed: wrap, so every --seed in range works
        img = mi.render(scene, spp=total // passes, seed=(seed * 1_000_003 + i) % 2 ** 32)
        dr.eval(img)
        acc = img if acc is None else acc + img
    return np.array(acc / passes)


def run(args):
    from mitsuba_plugins.imageio import check_image_path, write_image
    integer(args, "spp", 1)
    seed_option(args)
    check_image_path(args.output)
    scene = load_scene(args.scene, args.variant)
    from mitsuba_plugins import ReliefError
    _check_integrator(scene, args.scene)
    try:
        img = render_with_progress(scene, args.spp, args.seed)
    except ReliefError:
        raise
    except Exception as e:      # Mitsuba's own (e.g. "No integrator specified!"), in one line
        raise ReliefError(one_line(e, args.scene)) from None
    for path in write_image(args.output, img):
        print(path)


def _check_integrator(scene, spec):
    """Mitsuba's Python AD integrators (``relief_specular``, which the ``glass``
    builder names) render in JIT variants only; in a scalar variant Mitsuba
    stops inside its sampler ("set_samples_per_wavefront should not be used
    in scalar variants"), which does not say why: say so, naming both."""
    import drjit as dr
    import mitsuba as mi
    from mitsuba_plugins import ReliefError
    integrator = scene.integrator()
    if dr.is_jit_v(mi.Float) or not isinstance(integrator, mi.CppADIntegrator):
        return
    from inverse import specular
    name = specular.NAME if type(integrator).__module__ == specular.__name__ \
        else str(integrator).split("[")[0].strip()
    raise ReliefError(f"{spec}: integrator '{name}' renders in JIT variants only (llvm_ad_rgb, "
                      f"cuda_ad_rgb, ...), not in {mi.variant()}; choose one with --variant or "
                      "RELIEF_VARIANT")
