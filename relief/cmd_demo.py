"""``relief demo``: the default scene, path-traced by Mitsuba with relief's
plugins and rasterized by relief's Dr.Jit rasterizer, into out/ (EXR + PNG
per panel, one side-by-side PNG, and the scene as XML)."""
from __future__ import annotations

import os
import time


def add_parser(sub):
    p = sub.add_parser("demo", help="render the default scene into out/ (path tracer and rasterizer side by side)")
    p.add_argument("-o", "--outdir", default="out")
    p.add_argument("--variant", default=None)
    p.add_argument("--spp", type=int, default=None, help="path-tracing samples per pixel (default: the scene's)")
    p.set_defaults(func=run)


def _panels(scene, path_spp):
    """(file stem, label, render function) of each panel, in order: the default
    scene by both renderers, then the lecture's shadow techniques on the
    ``shadows`` scene, its planar mirror methods on the ``mirror`` scene (a
    tinted, framed mirror smaller than what it reflects, nothing behind it),
    then soft shadows, then the same displacement map as bump map and as
    displacement (``displacement`` scene)."""
    import mitsuba as mi
    import mitsuba_plugins
    import numpy as np
    import raster
    import scenes
    from raster import mirror
    from relief.cmd_render import render_with_progress
    res = scene.sensors()[0].film().crop_size()
    shadows = mi.load_dict(scenes.build("shadows", res=tuple(res)))
    soft = mi.load_dict(scenes.build("shadows", res=tuple(res), light="area"))
    relief = mi.load_dict(scenes.build("displacement", res=tuple(res)))
    framed = mi.load_dict(scenes.build("mirror", res=tuple(res)))
    for s in (shadows, soft, framed, relief):
        mitsuba_plugins.attach_scene(s)
    color = lambda frame: np.asarray(frame.color)
    return [
        ("demo_path", "Mitsuba path tracer + relief plugins",
         lambda: render_with_progress(scene, path_spp, desc="path tracing")),
        ("demo_raster", "relief raster (Dr.Jit): BSDF shading, env reflection/refraction",
         lambda: color(raster.render(scene, spp=4, shading="bsdf"))),
        ("demo_volume_zfail", "stencil shadow volumes, depth fail",
         lambda: color(raster.render(shadows, spp=4, shadows="volume-zfail"))),
        ("demo_shadow_map", "shadow map 1024^2, PCF",
         lambda: color(raster.render(shadows, spp=4, shadows="map"))),
        ("demo_mirror_naive", "naive planar mirror: the reflection leaks past the frame",
         lambda: color(mirror.render(framed, "mirror", method="naive", spp=4, shadows="map"))),
        ("demo_mirror_stencil", "stencil planar mirror: only inside the blue-tinted mirror",
         lambda: color(mirror.render(framed, "mirror", method="stencil", spp=4, shadows="map"))),
        ("demo_soft", "soft shadows: 64 accumulated hard shadows",
         lambda: color(raster.render(soft, spp=4, shadows="map"))),
        ("demo_soft_path", "Mitsuba path tracer, same area light",
         lambda: render_with_progress(soft, 64, desc="path tracing")),
        ("demo_displacement_path", "bump map (left) vs displacement (right), Mitsuba direct",
         lambda: render_with_progress(relief, 16, desc="direct")),
        ("demo_displacement_raster", "bump map vs displacement, relief raster, shadow map",
         lambda: color(raster.render(relief, spp=4, shading="bsdf", shadows="map"))),
    ]


def side_by_side(images, labels, path, columns=2):
    """One PNG of the tone-mapped panels in a grid, each with its label."""
    from PIL import Image, ImageDraw
    from mitsuba_plugins.imageio import atomic_path, to_png8
    tiles = [Image.fromarray(to_png8(img)) for img in images]
    w, h = tiles[0].size
    rows = (len(tiles) + columns - 1) // columns
    sheet = Image.new("RGB", (w * min(columns, len(tiles)), (h + 16) * rows), (20, 20, 20))
    draw = ImageDraw.Draw(sheet)
    for k, (tile, label) in enumerate(zip(tiles, labels)):
        x, y = (k % columns) * w, (k // columns) * (h + 16)
        sheet.paste(tile, (x, y + 16))
        draw.text((x + 4, y + 2), label, fill=(230, 230, 230))
    with atomic_path(path) as tmp:
        sheet.save(tmp, format="PNG")


def run(args):
    import mitsuba as mi
    import mitsuba_plugins
    import scenes
    from mitsuba_plugins.imageio import write_image
    from scenes.export import export_xml
    from .option_checks import integer
    integer(args, "spp", 1)
    mitsuba_plugins.register(args.variant)
    t0 = time.time()
    scene_dict = scenes.build("default")
    scene = mi.load_dict(scene_dict)
    mitsuba_plugins.attach_scene(scene)
    images, labels = [], []
    for stem, label, render in _panels(scene, args.spp):
        t = time.time()
        img = render()
        for p in write_image(os.path.join(args.outdir, stem + ".exr"), img):
            print(p)
        print(f"  {label}: {time.time() - t:.1f} s")
        images.append(img)
        labels.append(label)
    side_by_side(images, labels, os.path.join(args.outdir, "demo.png"))
    print(os.path.join(args.outdir, "demo.png"))
    print(export_xml(scene_dict, os.path.join(args.outdir, "default.xml"))[-1])
    print(f"demo: {time.time() - t0:.1f} s")
