"""A tilt or normal map parametrised by a height field: the integrability
constraint of shape from shading (Horn & Brooks 1986; Frankot & Chellappa
1988), so a fit solves for one number per texel instead of two.

A tilt map (``relief_bumpmap`` ``mode="tilt"``) or a normal map
(``relief_normalmap``) stores a slope per texel, p = (p_x, p_y); the normal is
∝ (-p_x, -p_y, 1).  The slopes of a real surface are the gradient of its
height, which leaves half the unknowns and rules out the fields that no
surface has (a non-zero curl).  Here the heights D are the height map that
shades the same (``relief_bumpmap`` height mode, ``scale`` 1, on the same
shape: 61-81 dB against Mitsuba's ``bumpmap`` on 44 smooth 128² fields away
from the map's border, tests/inverse/test_integrable_map.py), its slopes
taken by central differences (``np.gradient``'s, one-sided at the edges) over
|dp/du|, |dp/dv|.

Measured on the bump fit's generated scenes (README, "Bump-map fitting").
"""
from __future__ import annotations

import numpy as np

from .bump_search import _slope_operator


class IntegrableMap:
    """Texels (H, W, 3) of ``kind`` ("tilt" or "normal") from heights D
    (H, W, 1), and the adjoint of that map at D.  ``scale``: the tilt map's
    ``scale``; ``dpdu``: |dp/du|, |dp/dv| of the shape; ``base``: a texture
    whose third channel a tilt map keeps (relief_bumpmap reads r and g)."""

    def __init__(self, kind, shape, scale=1.0, dpdu=(1.0, 1.0), base=None):
        if kind not in ("tilt", "normal"):
            raise ValueError(f"IntegrableMap: kind {kind!r}: expected 'tilt' or 'normal'")
        self.kind, self.shape = kind, tuple(shape)
        self.scale, self.dpdu = float(scale), tuple(float(x) for x in dpdu)
        H, W, _ = self.shape
        # slopes = G D, interleaved (p_x, p_y); the search's operator has the
        # opposite sign (its p = -∇D), so that D is the equivalent height map
        self.G = -_slope_operator("height", H, W, 1.0, self.dpdu)
        self.base = None if base is None else np.asarray(base, np.float64)

    def slopes(self, D) -> np.ndarray:
        H, W, _ = self.shape
        return (self.G @ np.asarray(D, np.float64).reshape(-1)).reshape(H, W, 2)

    def forward(self, D) -> np.ndarray:
        p = self.slopes(D)
        if self.kind == "tilt":
            # relief_bumpmap tilt: n̄ = n + scale (2r - 1) s + scale (2g - 1) t
            third = np.full(p.shape[:2] + (1,), 0.5) if self.base is None else self.base[..., 2:3]
            return np.concatenate([0.5 - p / (2.0 * self.scale), third], -1)
        n = np.concatenate([-p, np.ones(p.shape[:2] + (1,))], -1)
        return 0.5 * n / np.linalg.norm(n, axis=-1, keepdims=True) + 0.5

    def adjoint(self, D, g) -> np.ndarray:
        """Gradient w.r.t. D (H, W, 1) of a loss whose gradient w.r.t. the
        texels at ``forward(D)`` is ``g`` (H, W, 3)."""
        H, W, _ = self.shape
        g = np.asarray(g, np.float64)
        if self.kind == "tilt":
            # r, g = 0.5 - p / (2 scale)
            gp = -g[..., :2] / (2.0 * self.scale)
        else:
            # texel = (n + 1) / 2, n = v / |v|, v = (-p_x, -p_y, 1): dn/dv = (I - n nᵀ) / |v|
            p = self.slopes(D)
            v = np.concatenate([-p, np.ones((H, W, 1))], -1)
            norm = np.linalg.norm(v, axis=-1, keepdims=True)
            n = v / norm
            gn = 0.5 * g
            gv = (gn - n * np.sum(n * gn, -1, keepdims=True)) / norm
            gp = -gv[..., :2]
        return (self.G.T @ gp.reshape(-1)).reshape(H, W, 1)

    def heights_of(self, texture) -> np.ndarray:
        """D (H, W, 1) whose slopes are closest (least squares) to ``texture``'s."""
        t = np.asarray(texture, np.float64)
        if self.kind == "tilt":
            p = (0.5 - t[..., :2]) * 2.0 * self.scale
        else:
            n = 2.0 * t - 1.0
            z = np.where(np.abs(n[..., 2:3]) > 1e-6, n[..., 2:3], 1e-6)
            p = -n[..., :2] / z
        import scipy.sparse.linalg as spla
        H, W, _ = self.shape
        # least squares on the same central differences (a Poisson solve on
        # forward differences would not reproduce a field that is exactly G D)
        D = spla.lsqr(self.G, p.reshape(-1), atol=1e-12, btol=1e-12, iter_lim=20 * H * W)[0]
        return (D - D.mean()).reshape(H, W, 1)


def integrable_surface(scene, param, params, tex_shape, sensors, init, required):
    """An :class:`IntegrableMap` for a tilt or normal map (None for a height
    map, which is a height field already, and, unless ``required``, for a
    texture that is neither): the tilt map's ``scale`` and the shape's
    |dp/du|, |dp/dv| (median over the first view's hits)."""
    from mitsuba_plugins import ReliefError
    from .bump_search import PixelFootprints, map_kind
    try:
        kind = map_kind(scene, param, tex_shape, "fit_bump: integrable")
    except ReliefError:
        if required:
            raise
        return None
    if kind == "height":
        return None
    prefix = param.rsplit(".", 2)[0]
    scale = 1.0
    if kind == "tilt" and prefix + ".scale" in params:
        scale = float(np.asarray(params[prefix + ".scale"]).ravel()[0])
    dpdu = PixelFootprints(scene, scene.sensors()[sensors[0]], param, params).tangent_lengths()
    return IntegrableMap(kind, tex_shape, scale, dpdu, base=init)
