"""Scene arguments shared by the subcommands: an XML file or a builder in ``scenes``."""
from __future__ import annotations

import os

from mitsuba_plugins import ReliefError, attach_scene

from .load_errors import one_line


def add_scene_args(p, variant=True):
    p.add_argument("scene", help="Mitsuba scene XML file, or the name of a builder in scenes/ (e.g. 'default')")
    if variant:
        p.add_argument("--variant", default=None,
                       help="Mitsuba variant (default: $RELIEF_VARIANT or llvm_ad_rgb)")


def load_scene(spec: str, variant: str | None = None, **params):
    """Activate the variant, register relief's plugins (and inverse's
    relief_specular, which scenes such as ``glass`` name) and load the scene,
    with Mitsuba's shape merging off (``optimize=False``): merging shapes of one
    BSDF drops their ids and puts the merged mesh at a place in
    ``scene.shapes()`` that changes from run to run (measured: 4 orders in 8
    loads of one file), and shape indices, ids and the order of area lights
    follow that list."""
    import mitsuba as mi
    import inverse
    inverse.register(variant)
    if spec.lower().endswith(".xml") or os.path.sep in spec:
        if not os.path.isfile(spec):
            raise ReliefError(f"{spec}: no such scene file")
        try:
            scene = mi.load_file(spec, optimize=False, **params)
        except Exception as e:
            raise ReliefError(one_line(e, spec)) from None
    else:
        import scenes
        scene = mi.load_dict(scenes.build(spec, **params), optimize=False)
    attach_scene(scene)
    return scene
