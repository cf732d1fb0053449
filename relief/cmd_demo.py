"""``relief demo``: render the default scene into out/ (EXR + PNG)."""
from __future__ import annotations

import os
import time


def add_parser(sub):
    p = sub.add_parser("demo", help="render the default scene into out/")
    p.add_argument("-o", "--outdir", default="out")
    p.add_argument("--variant", default=None)
    p.add_argument("--spp", type=int, default=None)
    p.set_defaults(func=run)


def run(args):
    import mitsuba as mi
    import mitsuba_plugins
    import scenes
    from relief.cmd_render import render_with_progress
    from relief.imageio import write_image
    mitsuba_plugins.register(args.variant)
    t0 = time.time()
    params = {} if args.spp is None else {"spp": args.spp}
    scene = mi.load_dict(scenes.build("default", **params))
    img = render_with_progress(scene, desc="path tracing")
    for path in write_image(os.path.join(args.outdir, "demo_path.exr"), img):
        print(path)
    print(f"demo: {time.time() - t0:.1f} s")
