"""Lighting in tangent space, the lecture's option for normal-mapped surfaces:
"lighting can be performed in tangent space, if we also convert light and view
direction vectors".

Instead of taking the normal-map normal n_ts out of tangent space
(N' = M n_ts with M = [T B N], :func:`raster.surface.tangent.from_tangent`) and
lighting in world space, the light and view directions go *into* tangent
space (L_ts = M^T L, V_ts = M^T V, :func:`raster.surface.tangent.to_tangent`) and
N.L, N.H are taken there with H_ts = normalize(L_ts + V_ts).  M is
orthonormal, so both give the same numbers up to rounding; the lecture's
motivation is cost on a GPU (L and V converted per vertex and interpolated,
the map's normal used as it is), here it is a per-sample option of
:func:`raster.surface.shading.shade` (``lighting='tangent'``).

Frames per sample: Mitsuba's shading frame ``si.sh_frame`` (s along dp/du,
t = n x s, n), the frame Mitsuba's ``normalmap`` reads its map in, with
n_ts = normalize(2 rgb - 1) on normal-mapped parts and (0, 0, 1) elsewhere.
(The lecture's per-vertex frame, :mod:`raster.surface.tangent`, with its
handedness sign, flips t wherever uv is left-handed: Mitsuba's sphere.)
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi

from mitsuba_plugins import ReliefError

from .tangent import to_tangent

SPACES = ("world", "tangent")


def check(lighting):
    if lighting not in SPACES:
        raise ReliefError(f"raster: lighting: expected one of {', '.join(SPACES)}, got {lighting!r}")


def mapped_tangent_normals(gb, data):
    """Unit n = normalize(2 rgb - 1) per sample in the shading frame (Mitsuba's
    ``normalmap`` convention); (0, 0, 1) where a part has no normal map (or the
    texel decodes to 0)."""
    n_ts = dr.zeros(mi.Vector3f, dr.width(gb.valid)) + mi.Vector3f(0.0, 0.0, 1.0)
    for k, part in enumerate(data.parts):
        m = part.material
        if m is None or m.normal_map is None:
            continue
        active = gb.valid & (gb.part == k)
        rgb = m.texture("normal_map").sample(gb.uv, active=active)
        c = mi.Vector3f(*[2.0 * rgb[i] - 1.0 for i in range(3)])
        n2 = dr.squared_norm(c)
        ok = active & (n2 > 0) & dr.isfinite(n2)    # rgb = 0.5 decodes to 0: keep N
        n_ts = dr.select(ok, c * dr.rsqrt(dr.select(ok, n2, 1.0)), n_ts)
    return n_ts


class TangentSpace:
    """Per-sample frame (T, B, N) and the tangent-space shading normal ``n``.

    ``gb``: G-buffer; ``data``: SceneData; ``sh_frame``: Mitsuba's shading
    frame at the samples (:func:`raster.surface.shading.surface_interaction`)."""

    def __init__(self, gb, data, sh_frame):
        # the normal maps' frame is Mitsuba's shading frame, here the tangent space itself
        self.T, self.B, self.N = mi.Vector3f(sh_frame.s), mi.Vector3f(sh_frame.t), mi.Vector3f(sh_frame.n)
        self.n = mapped_tangent_normals(gb, data)

    def __call__(self, v):
        """A world-space direction in tangent space: M^T v."""
        return to_tangent(v, self.T, self.B, self.N)
