"""``relief raster SCENE -o out.exr``: rasterize with raster.render, write EXR + PNG preview.

The EXR holds the colour as R, G, B and each requested AOV as its own layer
(``depth.Y``, ``normal.X/Y/Z``, ``uv.U/V``, ``shape_index.Y``); the PNG preview
beside it shows the colour.  Files are written atomically (mitsuba_plugins.imageio).
"""
from __future__ import annotations

from .scene_args import add_scene_args, load_scene

AOVS = {"depth": "Y", "normal": "XYZ", "uv": "UV", "shape_index": "Y", "stencil": "Y"}


def add_parser(sub):
    p = sub.add_parser("raster", help="rasterize a scene (Dr.Jit rasterizer) into an EXR and a PNG preview")
    add_scene_args(p)
    p.add_argument("-o", "--output", default="out/raster.exr",
                   help="output .exr (a .png preview is written beside it) or .png")
    p.add_argument("--spp", type=int, default=1, help="samples per pixel, a square: 1, 4, 9, 16, ... (default 1)")
    p.add_argument("--aov", default="", help="comma-separated extra layers: " + ", ".join(AOVS))
    p.add_argument("--shading", default="lambert", help="lambert (default), bsdf, phong, xtoon or albedo")
    p.add_argument("--sensor", type=int, default=0, help="index of the scene's sensor (default 0)")
    p.add_argument("--cull", default=None, choices=("back", "front"), help="face culling (default none)")
    p.add_argument("--transparency", default="exact", choices=("sorted", "multipass", "peel", "exact", "none"),
                   help="compositing of transparent surfaces (relief_filter, mask); none: drawn opaque, "
                        "no refraction (default exact)")
    p.add_argument("--layers", type=int, default=8, help="most transparent layers per sample (default 8)")
    p.add_argument("--reflections", default="env", choices=("none", "env", "dynamic"),
                   help="mirrors (conductor, smooth plastic): env = the environment along R (default), "
                        "dynamic = cube maps rendered from each mirror's centre, none")
    p.add_argument("--cubemap-size", type=int, default=64,
                   help="texels per face side of dynamic cube maps (default 64)")
    p.add_argument("--lighting", default="world", choices=("world", "tangent"),
                   help="space of N.L and N.H for lambert/phong: world (default) or tangent")
    _add_shadow_args(p)
    p.set_defaults(func=run)


def _add_shadow_args(p):
    # raster.shadows, raster.shadow_map, raster.mirror
    p.add_argument("--shadows", default="none",
                   choices=("none", "map", "volume-zpass", "volume-zfail", "volume-xor", "polygons", "scanline"),
                   help="shadows: shadow maps, stencil shadow volumes (depth pass, depth fail, XOR) or "
                        "object-precision shadow polygons (polygons: decals, scanline: per span); "
                        "area emitters get soft shadows (default none)")
    p.add_argument("--light-samples", type=int, default=64,
                   help="samples (hard shadows) per area/environment emitter (default 64)")
    p.add_argument("--shadow-map-size", type=int, default=1024, help="shadow map texels per side (default 1024)")
    p.add_argument("--shadow-bias", type=float, default=None,
                   help="constant shadow-map depth bias, world units (default 1e-4 x scene radius)")
    p.add_argument("--shadow-slope-bias", type=float, default=1.5,
                   help="slope-scaled shadow-map bias in texels (default 1.5)")
    p.add_argument("--shadow-back-faces", action="store_true",
                   help="draw only faces turned away from the light into shadow maps")
    p.add_argument("--pcf", type=int, default=1, help="percentage-closer filter width, odd (default 1: off)")
    p.add_argument("--mirror", default=None,
                   help="planar mirror shape (id or index): render it by raster.mirror")
    p.add_argument("--mirror-method", default="stencil", choices=("stencil", "naive"),
                   help="planar reflection: the lecture's stencil method (default) or the naive one")


def check_numbers(args):
    """The numeric options, before the scene loads (raster.render checks them only after)."""
    from raster.core.rasterize import MAX_GRID
    from .option_checks import integer, number
    integer(args, "spp", 1, square=True)
    integer(args, "sensor", 0)
    for dest in ("layers", "cubemap_size", "light_samples"):
        integer(args, dest, 1)
    integer(args, "shadow_map_size", 1, MAX_GRID)
    integer(args, "pcf", 1, odd=True)
    for dest in ("shadow_bias", "shadow_slope_bias"):
        number(args, dest, 0, strict=False)


def _render_shadowed(scene, args, **kw):
    import raster
    from raster import mirror, shadow_map
    settings = shadow_map.Settings(resolution=args.shadow_map_size, bias=args.shadow_bias,
                                   slope_bias=args.shadow_slope_bias, back_faces=args.shadow_back_faces,
                                   pcf=args.pcf)
    if args.mirror is not None:
        # raster.mirror.render draws the mirror scene opaque, unculled, without
        # reflection maps: refuse what it would silently ignore
        ignored = [flag for flag, given in (("--cull", args.cull is not None),
                                            ("--transparency", args.transparency != "exact"),
                                            ("--layers", args.layers != 8),
                                            ("--reflections", args.reflections != "env"),
                                            ("--cubemap-size", args.cubemap_size != 64),
                                            ("--lighting", args.lighting != "world")) if given]
        if ignored:
            from mitsuba_plugins import ReliefError
            raise ReliefError(f"--mirror: {', '.join(ignored)} cannot be combined with a planar mirror "
                              "(raster.mirror.render has no such option)")
        m = int(args.mirror) if args.mirror.isdigit() else args.mirror
        return mirror.render(scene, m, method=args.mirror_method, spp=args.spp, shading=args.shading,
                             shadows=args.shadows, shadow_map=settings, sensor=args.sensor,
                             light_samples=args.light_samples)
    return raster.render(scene, shadows=args.shadows, shadow_map=settings, light_samples=args.light_samples,
                         **kw)


def _parse_aovs(spec: str) -> list[str]:
    from mitsuba_plugins import ReliefError
    names = [a.strip() for a in spec.split(",") if a.strip()]
    for a in names:
        if a not in AOVS:
            raise ReliefError(f"--aov: unknown AOV {a!r}; expected a comma-separated list of {', '.join(AOVS)}")
    return list(dict.fromkeys(names))


def write_layers(path: str, color, layers: dict) -> list[str]:
    """One EXR with R, G, B and the named layers, plus a PNG preview of the colour."""
    import numpy as np

    from mitsuba_plugins.imageio import write_exr_with_preview, write_image
    if not layers:
        return write_image(path, color)
    if not path.lower().endswith(".exr"):
        from mitsuba_plugins import ReliefError
        raise ReliefError(f"{path}: AOV layers need an .exr output")
    channels = {"RGB": np.ascontiguousarray(color, dtype=np.float32)}
    for name, arr in layers.items():
        arr = np.asarray(arr, dtype=np.float32)
        arr = arr[..., None] if arr.ndim == 2 else arr
        for i, c in enumerate(AOVS[name]):
            channels[f"{name}.{c}"] = np.ascontiguousarray(arr[..., i])
    return write_exr_with_preview(path, channels, color)


def run(args):
    from mitsuba_plugins.imageio import check_image_path
    aovs = _parse_aovs(args.aov)
    check_numbers(args)
    check_image_path(args.output)
    scene = load_scene(args.scene, args.variant)
    frame = _render_shadowed(scene, args, spp=args.spp, shading=args.shading, sensor=args.sensor, cull=args.cull,
                          transparency=None if args.transparency == "none" else args.transparency,
                          layers=args.layers, reflections=args.reflections, cubemap_size=args.cubemap_size,
                          lighting=args.lighting)
    out = frame.numpy()
    layers = {a: out[a] for a in aovs}
    for path in write_layers(args.output, out["color"], layers):
        print(path)
