"""Transparency without refraction (the lecture's "Transparency" part): the
per-surface compositing formulas, the transparent fragments of a frame, and
the methods that order them.

A transparent surface in front of whatever lies behind it (I2) shows

=============== ==================================================================
interpolated    I = (1 - kt) I1 + kt I2         (kt: transmission coefficient)
filtered        I = I1 + kt Ot I2               (Ot: the surface's transparency colour)
=============== ==================================================================

with I1 the surface's own shading; with more surfaces in front the formula is
applied recursively, back to front.  Both are ``I = c + T I2`` per surface
(:func:`over`): ``T`` is what Mitsuba calls the BSDF's null transmission
(``bsdf.eval_null_transmission``: kt for ``relief_filter`` in interpolated
mode and for ``mask`` (1 - opacity), kt Ot in filtered mode, 1 for ``null``)
and ``c = w1 I1`` with w1 = 1 - kt (interpolated, mask) or 1 (filtered).  A
surface is transparent when its BSDF has a null (straight-through) lobe.

How the layers of a sample are ordered is the method's business:

=============== ==================================================================
``sorted``      objects sorted by camera depth, drawn back to front, each object's
                back faces before its front faces, fragments of one draw in
                primitive order (what blending in GL does): right whenever an
                object order exists (this module)
``multipass``   the lecture's algorithm with four extra buffers, one back-to-front
                layer per pass (:mod:`raster.transparency.multipass`)
``peel``        depth peeling, front to back (:mod:`raster.transparency.peel`)
``exact``       per-sample sorted A-buffer (:mod:`raster.transparency.abuffer`)
=============== ==================================================================

The last three are exact per sample, whatever the object order (polygons may
intersect).  Layers are told apart by the depth test's UInt64 key (depth bits
<< 32 | triangle id), so coplanar surfaces are distinct layers, ordered by
triangle id, in every method.  ``layers`` bounds the transparent layers
composited per sample: the nearest ones for ``peel``/``exact``, and the
*farthest* ones for ``multipass``/``sorted``, which stop after that many passes
(the nearer surfaces are then missing: raise ``layers``).

Rasterization happens once per frame: the passes iterate over the fragment
stream (GL rasterizes again in every pass; the per-pass test is the same).
Every method is differentiable (gradients reach kt, Ot, opacity, the nested
BSDF's parameters).  Use ``raster.render(scene, transparency=method,
layers=8)``, or :func:`layers_of` + :func:`composite` to run several methods
on one opaque pass; dielectrics are handled by :mod:`raster.transparency.refraction` in
the opaque pass.
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi

from mitsuba_plugins import ReliefError
from mitsuba_plugins.values import is_integer

from ..core import rasterize
from ..core.passes import gbuffer_pass
from ..core.rasterize import Target
from ..surface import shading as _shading
from . import refraction
from .abuffer import composite_exact
from .layers import Layers, Result, materials, transparent_fragments
from .multipass import composite_multipass
from .peel import composite_peel
from .sorted import composite_sorted

METHODS = ("sorted", "multipass", "peel", "exact")


# -- the frame -------------------------------------------------------------------------

def check(method, layers):
    if method is not None and method not in METHODS:
        raise ReliefError(f"raster: transparency: expected None or one of "
                          f"{', '.join(repr(m) for m in METHODS)}, got {method!r}")
    if not is_integer(layers) or layers < 1:
        raise ReliefError(f"raster: layers: expected an integer >= 1, got {layers!r}")


def layers_of(data, target: Target, frags, *, mode="lambert", c=None, refract=True,
              zbuf=None, gb=None, color=None, **options) -> Layers:
    """The opaque pass (z-buffer of the surfaces without a null lobe, shading
    with ``mode``/``options`` as :func:`raster.surface.shading.shade`, refraction of the
    environment by dielectrics) and the transparent fragments in front of it.
    ``zbuf``, ``gb``, ``color``: the frame's depth test, G-buffer and shading of
    all surfaces, reused as the opaque pass when nothing is transparent."""
    c = c or data.camera.opaque()
    mats = materials(data)
    if mats.count or zbuf is None or gb is None or color is None:
        zbuf = rasterize.clear_depth(target)
        if frags is not None and len(frags) > 0:
            part = dr.gather(mi.UInt32, data.face_part, frags.tri)
            zbuf = rasterize.depth_test(frags, zbuf, active=~dr.gather(mi.Bool, mats.transparent, part))
        gb = gbuffer_pass(data, target, zbuf, c=c, differentials=options.get("texture_filter") == "trilinear")
        vis = options.get("visibility")
        # the opaque surfaces' own shadows (raster.shadows.passes.PassVisibility), not the frame's
        opaque_options = dict(options, visibility=vis.for_buffers(zbuf, gb)) \
            if hasattr(vis, "for_buffers") else options
        color = _shading.shade(gb, data, mode, **opaque_options)
    if refract:
        color = refraction.apply(data, target, gb, zbuf, frags, color, c=c)
    sample, key, front = transparent_fragments(frags, data, mats, zbuf)
    if hasattr(options.get("visibility"), "for_layers"):
        options = dict(options, visibility=options["visibility"].for_layers())
    return Layers(data, target, c, sample, key, front, zbuf, color, mats, mode, options)


def composite(L: Layers, method: str = "exact", layers: int = 8) -> Result:
    """Composite the transparent layers of ``L`` over its opaque colour."""
    check(method, layers)
    if method == "sorted":
        return composite_sorted(L, layers)
    if method == "multipass":
        return composite_multipass(L, layers)
    if method == "peel":
        return composite_peel(L, layers)
    return composite_exact(L, layers)


def needed(data) -> bool:
    """Whether a frame of ``data`` has transparent or refractive surfaces."""
    for p in data.parts:
        b = p.shape.bsdf()
        if b is not None and (mi.has_flag(b.flags(), mi.BSDFFlags.Null) or refraction.is_refractive(b)):
            return True
    return False


def render_color(data, target: Target, frags, *, method="exact", layers=8, mode="lambert",
                 c=None, zbuf=None, gb=None, color=None, **options) -> Result:
    """Colour per sample of a whole frame: the opaque pass, then ``method``
    (arguments as :func:`layers_of` and :func:`composite`)."""
    check(method, layers)
    L = layers_of(data, target, frags, mode=mode, c=c, zbuf=zbuf, gb=gb, color=color, **options)
    return composite(L, method, layers)
