"""``relief_normalmap``: tangent-space normal mapping around a nested BSDF
(the lecture's "store n's, n't, n'z directly in RGB"; Mitsuba's ``normalmap``)."""
from __future__ import annotations

import drjit as dr
import mitsuba as mi

from . import _props, _texprops
from ._registry import plugin
from .tangent_frame import flip_invalid, frame_around, perturbed_bsdf_base, safe_normalize

NAME = "relief_normalmap"


@plugin("bsdf", NAME)
def _build():
    Base = perturbed_bsdf_base()

    class ReliefNormalMap(Base):
        """Normal map BSDF (:monosp:`relief_normalmap`)

        .. pluginparameters::

         * - normalmap
           - |texture| or |string|
           - RGB texture (use a ``bitmap`` with ``raw=true``) whose colour
             encodes the perturbed normal in the local shading frame,
             n = 2 rgb - 1, so (0.5, 0.5, 1) is the unperturbed normal; or an
             image file name (read raw). Must have 3 channels (RGBA files:
             alpha ignored).
           - |exposed|, |differentiable|, |discontinuous|
         * - (Nested plugin)
           - |bsdf|
           - The BSDF evaluated in the perturbed frame (any name).
           - |exposed|, |differentiable|
         * - flip_invalid_normals
           - |bool|
           - Mirror the tangential part of the normal where the incident
             direction lies below it (Schüssler et al. 2017) (Default: true)
         * - use_shadowing_function
           - |bool|
           - Multiply by Estevez et al.'s (2019) shadowing term, which softens
             the shadow terminator (Default: true)

        The perturbed frame is n, s = normalize(x - n n_x), t = n x s (x the
        local tangent), as in Mitsuba's ``normalmap``; ``mi.traverse`` keys
        are the built-in's: ``nested_bsdf.*`` and ``normalmap.*``. Where
        the map decodes to the zero vector (rgb = 0.5, 0.5, 0.5) the surface
        is left unperturbed (the built-in gives NaN there).
        """

        def __init__(self, props):
            super().__init__(props)
            self.init_nested(_props.nested_bsdf(props, NAME))
            self.normalmap = _texprops.named_texture(props, "normalmap", NAME, (3,),
                                                     "an RGB normal map")
            self.flip_normals = _props.boolean(props, "flip_invalid_normals", True, NAME)
            self.use_shadowing = _props.boolean(props, "use_shadowing_function", True, NAME)

        def local_frame(self, si, active):
            # Mitsuba's tangent-space convention: n = 2 rgb - 1 in si.sh_frame.
            rgb = self.normalmap.eval_3(si, active)
            n = mi.Vector3f(dr.fma(rgb.x, 2.0, -1.0), dr.fma(rgb.y, 2.0, -1.0),
                            dr.fma(rgb.z, 2.0, -1.0))
            if self.flip_normals:
                n = flip_invalid(n, si.wi)
            n = safe_normalize(n, mi.Vector3f(0.0, 0.0, 1.0))
            return frame_around(n, mi.Vector3f(1.0, 0.0, 0.0))

        def traverse(self, callback):
            callback.put("nested_bsdf", self.nested, mi.ParamFlags.Differentiable)
            callback.put("normalmap", self.normalmap,
                         mi.ParamFlags.Differentiable | mi.ParamFlags.Discontinuous)

        def to_string(self):
            return (f"ReliefNormalMap[\n  nested_bsdf = {_props.indent(self.nested)},\n"
                    f"  normalmap = {_props.indent(self.normalmap)},\n"
                    f"  flip_invalid_normals = {self.flip_normals},\n"
                    f"  use_shadowing_function = {self.use_shadowing}\n]")

    return ReliefNormalMap
