"""``relief_bumpmap``: bump mapping around a nested BSDF, from a height map
(Mitsuba's ``bumpmap``, Blinn 1978) or from the lecture's tilt map
n̄ = n + r s + g t."""
from __future__ import annotations

import drjit as dr
import mitsuba as mi

from . import _props, _texprops
from ._any_variant import float_param, float_value
from ._registry import plugin
from .tangent_frame import (flip_invalid, frame_around, perturbed_bsdf_base, safe_normalize,
                            surface_tangents)

NAME = "relief_bumpmap"
MODES = ("height", "tilt")


@plugin("bsdf", NAME)
def _build():
    Base = perturbed_bsdf_base()

    class ReliefBumpMap(Base):
        """Bump map BSDF (:monosp:`relief_bumpmap`)

        .. pluginparameters::

         * - mode
           - |string|
           - ``height`` (default): the texture is a height field h = scale * D(u, v),
             as Mitsuba's ``bumpmap``. ``tilt``: the lecture's tilt map, the
             normal is n' = normalize(n + r s + g t) with r, g the texture's R
             and G channels mapped from [0, 1] to [-1, 1] and multiplied by
             ``scale``; s, t are dp_du, dp_dv orthonormalized against n.
         * - (Nested texture)
           - |texture|
           - The height map (1 channel, or RGB: luminance) or the tilt map (3
             channels, B ignored), under any name (``height`` and ``tilt``
             read best); exactly one. A bitmap should have ``raw=true``.
           - |exposed|, |differentiable|, |discontinuous|
         * - filename
           - |string|
           - Instead of a nested texture: an image file, read raw (linear) with
             bilinear filtering.
         * - scale
           - |float|
           - Height-map mode: world height per unit of the map; tilt mode:
             tilt per unit of the mapped channel (Default: 1.0)
           - |exposed|
         * - (Nested plugin)
           - |bsdf|
           - The BSDF evaluated in the perturbed frame (any name).
           - |exposed|, |differentiable|, |discontinuous|
         * - flip_invalid_normals
           - |bool|
           - As ``relief_normalmap`` (Default: true)
         * - use_shadowing_function
           - |bool|
           - As ``relief_normalmap`` (Default: true)

        Height mode (Mitsuba's convention): with g = scale * (dD/du, dD/dv)
        (the bitmap's ``eval_1_grad``: bilinear cell differences times the
        resolution; zero with nearest filtering), dp_du' = dp_du + n (g_u - n.dp_du),
        dp_dv' likewise, n' = normalize(dp_du' x dp_dv') on the side of the
        geometric normal. The perturbed tangent is the built-in's everywhere,
        flat cells included (it projects the world-space dp_du, taken as a
        local vector, against the local normal, which rotates the frame about
        n on curved surfaces); where that projection vanishes (dp_du parallel
        to the world z axis under a flat map: NaN pixels in the built-in) the
        local x axis is used, so such a surface renders as the nested BSDF
        alone. Textures must provide ``eval_1_grad`` (bitmaps and ``uniform``
        do); a spatially constant one without it renders the unperturbed
        surface.

        ``mi.traverse`` keys are the built-in's: ``nested_bsdf.*``,
        ``nested_texture.*``, ``scale``.
        """

        def __init__(self, props):
            super().__init__(props)
            self.mode = _props.choice(props, "mode", MODES, "height", NAME)
            self.init_nested(_props.nested_bsdf(props, NAME))
            if self.mode == "height":
                tex, self.texture_param = _texprops.nested_texture(
                    props, NAME, "height", (1, 3), "a height map")
            else:
                tex, self.texture_param = _texprops.nested_texture(
                    props, NAME, "tilt", (3,), "an RGB tilt map")
            self.texture = tex
            self.scale = float_param(_props.number(props, "scale", 1.0, NAME), opaque=False)
            self.flip_normals = _props.boolean(props, "flip_invalid_normals", True, NAME)
            self.use_shadowing = _props.boolean(props, "use_shadowing_function", True, NAME)
            self.has_gradient = True
            if self.mode == "height":
                self.has_gradient = self._check_gradient()

        def _check_gradient(self) -> bool:
            try:
                self.texture.eval_1_grad(dr.zeros(mi.SurfaceInteraction3f, 1))
                return True
            except Exception as e:
                if not self.texture.is_spatially_varying():
                    return False   # constant: zero gradient, the unperturbed surface
                raise _props.fail(NAME, self.texture_param,
                                  "a height texture that provides eval_1_grad (e.g. a bitmap)",
                                  self.texture.class_name()) from e

        def local_frame(self, si, active):
            if self.mode == "height":
                n = self._height_normal(si, active)
                # The built-in's tangent: the world-space dp_du taken as a
                # local vector (sic), also where the height gradient is zero
                # (flat cells of 8-bit maps), so the image is the built-in's.
                # Where its projection on n vanishes (the built-in's NaN),
                # frame_around takes the local x axis. A texture without a
                # gradient is the unperturbed surface.
                tangent = si.dp_du if self.has_gradient else mi.Vector3f(1.0, 0.0, 0.0)
            else:
                n, s = self._tilt_normal(si, active)
                tangent = si.to_local(s)
            if self.flip_normals:
                n = flip_invalid(n, si.wi)
            return frame_around(n, tangent)

        def _height_normal(self, si, active):
            n0 = si.sh_frame.n
            if not self.has_gradient:
                return mi.Vector3f(0.0, 0.0, 1.0)
            g = float_value(self.scale) * self.texture.eval_1_grad(si, active)
            # Blinn 1978: displace p along n by h; tangents gain n dh/du.
            dp_du = dr.fma(n0, g.x - dr.dot(n0, si.dp_du), si.dp_du)
            dp_dv = dr.fma(n0, g.y - dr.dot(n0, si.dp_dv), si.dp_dv)
            n = safe_normalize(dr.cross(dp_du, dp_dv), n0)
            n = dr.select(dr.dot(si.n, n) < 0.0, -n, n)
            return si.to_local(n)

        def _tilt_normal(self, si, active):
            rgb = self.texture.eval_3(si, active)
            # Lecture: n̄ = n + r s + g t, r and g mapped from [0, 1] to [-1, 1].
            scale = float_value(self.scale)
            r = scale * dr.fma(rgb.x, 2.0, -1.0)
            g = scale * dr.fma(rgb.y, 2.0, -1.0)
            s, t = surface_tangents(si)
            n_bar = si.sh_frame.n + r * s + g * t
            return si.to_local(dr.normalize(n_bar)), s

        def traverse(self, callback):
            callback.put("nested_bsdf", self.nested,
                         mi.ParamFlags.Differentiable | mi.ParamFlags.Discontinuous)
            callback.put("nested_texture", self.texture,
                         mi.ParamFlags.Differentiable | mi.ParamFlags.Discontinuous)
            callback.put("scale", self.scale, mi.ParamFlags.NonDifferentiable)

        def to_string(self):
            return (f"ReliefBumpMap[\n  mode = {self.mode},\n"
                    f"  nested_bsdf = {_props.indent(self.nested)},\n"
                    f"  nested_texture = {_props.indent(self.texture)},\n"
                    f"  scale = {self.scale[0] if dr.width(self.scale) == 1 else self.scale},\n"
                    f"  flip_invalid_normals = {self.flip_normals},\n"
                    f"  use_shadowing_function = {self.use_shadowing}\n]")

    return ReliefBumpMap
