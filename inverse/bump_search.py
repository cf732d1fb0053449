"""A global per-texel search for a bump map's start (photometric stereo by
lookup, Woodham 1980; the lookup-table form of Hertzmann & Seitz 2005).

A bump, tilt or normal map changes the shading at a pixel only through the
shading normal there, so the fit is separable per texel up to the texture's
bilinear footprint. Each training view is rendered with K candidate slopes
applied to the whole map at once; the per-pixel squared error against the
target is splatted to the texels through the texture lookup of each pixel's
primary ray (a Mitsuba ray cast; the adjoint of the bitmap's own bilinear
lookup, so ``to_uv`` and wrap modes are the texture's), summed over the
views. Per texel a quadratic model of that error about its best candidate
gives a slope and a confidence (the model's Hessian); one sparse
least-squares solve weighs these against a neighbour-difference penalty
(for a height map the unknowns are the heights, so the slopes are
integrable: the Poisson equation of Frankot & Chellappa 1988, here in the
DCT basis with Neumann edges). ``refine`` Jacobi sweeps follow: the same
3x3 grid of offsets added to every texel of the current estimate, so each
texel is scored with its neighbours at their estimates.

Each candidate's error is (I₁ - T)(I₂ - T) of two renders with independent
seeds: (I - T)² of one render adds that render's variance, which differs
between candidates and made the lookup prefer dark ones (measured).

Measured (README, "Bump-map fitting"): on generated scenes at 48² / 16² a
constant slope cannot reproduce a pixel whose texels' slopes differ (the
true map's splatted error is ~0, the best constant candidate's 0.002 and
the flat map's 0.012 on tilt seed 22): the per-texel separability this
relies on does not hold when a pixel covers 1-2 texels of a rippled map,
and the start it gives is only a few dB better than flat.

Slopes are tangent-space: the candidate normal is ∝ (-p_x, -p_y, 1) for a
slope p = (p_x, p_y), |p| ≤ tan(``max_tilt``).
"""
from __future__ import annotations

import math

import numpy as np

from mitsuba_plugins import ReliefError

KINDS = ("height", "tilt", "normal")


def slope_grid(max_tilt_deg: float, step: float) -> np.ndarray:
    """(K, 2) slopes on a square grid of spacing ``step`` inside the disc of
    radius tan(``max_tilt_deg``)."""
    r = math.tan(math.radians(max_tilt_deg))
    n = int(math.floor(r / step))
    a = np.arange(-n, n + 1) * step
    p = np.stack(np.meshgrid(a, a, indexing="ij"), -1).reshape(-1, 2)
    return p[np.hypot(p[:, 0], p[:, 1]) <= r + 1e-9]


def poisson_heights(gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """Least-squares heights D (H, W) whose forward differences along columns
    and rows are the mean of the neighbouring texels' slopes ``gx``, ``gy``
    (texel units): Aᵀ A D = Aᵀ b, the Neumann grid Laplacian, diagonal in the
    DCT-II basis (zero mean)."""
    import scipy.fft as sfft
    H, W = gx.shape
    rhs = np.zeros((H, W))
    bx = 0.5 * (gx[:, :-1] + gx[:, 1:])
    by = 0.5 * (gy[:-1, :] + gy[1:, :])
    rhs[:, :-1] -= bx
    rhs[:, 1:] += bx
    rhs[:-1, :] -= by
    rhs[1:, :] += by
    eh = 2.0 - 2.0 * np.cos(np.pi * np.arange(H) / H)
    ew = 2.0 - 2.0 * np.cos(np.pi * np.arange(W) / W)
    eig = eh[:, None] + ew[None, :]
    c = sfft.dctn(rhs, norm="ortho")
    eig[0, 0] = 1.0
    c = c / eig
    c[0, 0] = 0.0
    return sfft.idctn(c, norm="ortho")


def map_kind(scene, param: str, tex_shape, who="fit_bump: init='search'") -> str:
    """``height``, ``tilt`` or ``normal``: what the texture at ``param`` encodes
    (from the BSDF that reads it)."""
    bsdf = _owner_bsdf(scene, param)
    name = str(bsdf)
    if tex_shape[2] == 1:
        return "height"
    if "ReliefNormalMap" in name or param.endswith("normalmap.data"):
        return "normal"
    if "mode = tilt" in name:
        return "tilt"
    raise ReliefError(f"{who}: cannot tell what the texture {param!r} encodes "
                      "(expected relief_bumpmap's height or tilt map or relief_normalmap's normal map)")


def _owner_shape(scene, param: str):
    sid = param.split(".")[0]
    for sh in scene.shapes():
        if sh.id() == sid:
            return sh
    raise ReliefError(f"fit_bump: no shape with id {sid!r} (the first part of {param!r})")


def _owner_bsdf(scene, param):
    return _owner_shape(scene, param).bsdf()


def _texture(scene, param):
    bsdf = _owner_bsdf(scene, param)
    for attr in ("normalmap", "texture"):
        tex = getattr(bsdf, attr, None)
        if tex is not None:
            return tex
    raise ReliefError(f"fit_bump: the BSDF reading {param!r} exposes no texture "
                      "(supported: relief_bumpmap, relief_normalmap)")


class PixelFootprints:
    """Primary-ray hits of one sensor on the shape that owns ``param``: splats a
    per-pixel value onto the texels through the texture's bilinear lookup."""

    def __init__(self, scene, sensor, param, params):
        import drjit as dr
        import mitsuba as mi
        self.params, self.param = params, param
        self.texture = _texture(scene, param)
        W, H = (int(x) for x in sensor.film().crop_size())
        self.size = (H, W)
        idx = dr.arange(mi.UInt32, H * W)
        pos = mi.Vector2f(mi.Float(idx % W) + 0.5, mi.Float(idx // W) + 0.5)
        ray, _ = sensor.sample_ray(0.0, 0.5, pos / mi.Vector2f(W, H), mi.Point2f(0.5, 0.5))
        si = scene.ray_intersect(ray)
        shape = _owner_shape(scene, param)
        self.si = si
        self.hit = si.is_valid() & (si.shape == mi.ShapePtr(shape))
        dr.eval(self.si, self.hit)

    def tangent_lengths(self) -> tuple[float, float]:
        """|dp/du|, |dp/dv| of the shape, the median over the hit pixels
        ((1, 1) where none hit)."""
        import drjit as dr
        hit = np.array(self.hit)
        if not hit.any():
            return (1.0, 1.0)
        return (float(np.median(np.array(dr.norm(self.si.dp_du))[hit])),
                float(np.median(np.array(dr.norm(self.si.dp_dv))[hit])))

    def splat(self, values: np.ndarray) -> np.ndarray:
        """(H_tex, W_tex) sum over the hit pixels of ``values`` (H, W) times each
        texel's bilinear weight."""
        import drjit as dr
        import mitsuba as mi
        data = mi.TensorXf(np.array(self.params[self.param]))
        dr.enable_grad(data)
        self.params[self.param] = data
        self.params.update()
        v = mi.Float(np.asarray(values, np.float32).ravel())
        if data.shape[2] == 1:
            look = self.texture.eval_1(self.si, self.hit)
        else:
            look = self.texture.eval(self.si, self.hit)[0]
        dr.backward(dr.sum(dr.select(self.hit, v * look, 0.0)))
        g = np.array(dr.grad(data))[..., 0]
        self.params[self.param] = mi.TensorXf(np.array(dr.detach(data)))
        self.params.update()
        return g


def _texels_of(kind, slopes, shape, scale, dpdu, base=None):
    """Texture (H, W, C) whose tangent-space slope is ``slopes`` (H, W, 2) per
    texel (a constant (2,) broadcast); height maps: ``base`` + a ramp of the
    given constant slope (only constant slopes; see :func:`poisson_heights`)."""
    H, W, C = shape
    s = np.broadcast_to(np.asarray(slopes, np.float64), (H, W, 2))
    if kind == "normal":
        n = np.concatenate([-s, np.ones((H, W, 1))], -1)
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        return (0.5 * n + 0.5).astype(np.float32)
    if kind == "tilt":
        # relief_bumpmap tilt: n̄ = n + scale (2r - 1) s + scale (2g - 1) t
        t = -s / (2.0 * scale) + 0.5
        return np.concatenate([t, np.full((H, W, 1), 0.5)], -1).astype(np.float32)
    # height: slope p = scale dD/du / |dp_du|; a ramp D = a j + b i in texel units
    a = -s[..., 0] * dpdu[0] / (scale * W)
    b = -s[..., 1] * dpdu[1] / (scale * H)
    i, j = np.mgrid[0:H, 0:W]
    ramp = a * j + b * i
    out = ramp if base is None else base[..., 0] + ramp
    return out[..., None].astype(np.float32)


def search_init(scene, param, targets, sensors, *, max_tilt=55.0, step=0.24, smooth=0.1, refine=4, spp=16,
                seed=0, params=None, progress=False):
    """The start of :func:`inverse.fit_bump`'s ``init="search"`` (see the module
    docstring): ``max_tilt`` and ``step`` set the candidate grid of slopes,
    ``smooth`` the neighbour penalty relative to the median confidence,
    ``refine`` the Jacobi sweeps, ``spp`` each of the two renders per
    candidate and view. Returns (texture (H, W, C), renders)."""
    import drjit as dr
    import mitsuba as mi
    params = mi.traverse(scene) if params is None else params
    tex_shape = tuple(int(s) for s in params[param].shape)
    H, W, C = tex_shape
    kind = map_kind(scene, param, tex_shape)
    prefix = param.rsplit(".", 2)[0]
    scale = 1.0
    if kind != "normal" and prefix + ".scale" in params:
        scale = float(np.asarray(params[prefix + ".scale"]).ravel()[0])
    feet = [PixelFootprints(scene, scene.sensors()[s], param, params) for s in sensors]
    # |dp_du|, |dp_dv| matter only for a height map's slopes
    dpdu = feet[0].tangent_lengths() if kind == "height" else (1.0, 1.0)
    tgts = [np.asarray(t, np.float64) for t in targets]
    integrator = scene.integrator()
    renders = 0
    original = np.array(params[param])

    def errors(texture):
        nonlocal renders
        params[param] = mi.TensorXf(texture)
        params.update()
        e = np.zeros((H, W))
        for k, s in enumerate(sensors):
            # (I₁ - T)(I₂ - T) of two independent renders: an unbiased estimate of the
            # squared bias, free of the render's variance (which would favour dark candidates)
            d = []
            for half in range(2):
                with dr.suspend_grad():
                    img = np.array(integrator.render(scene, scene.sensors()[s], seed=seed + 2 * k + half,
                                                     spp=spp))
                renders += 1
                d.append(np.where(np.isfinite(img), img - tgts[k], 0.0))
            e += feet[k].splat(np.sum(d[0] * d[1], -1))
        return e

    cands = slope_grid(max_tilt, step)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(cands) + 9 * refine, desc="search init", unit="cand")
    try:
        table = np.empty((len(cands), H, W))
        for k, c in enumerate(cands):
            table[k] = errors(_texels_of(kind, c, tex_shape, scale, dpdu))
            if bar is not None:
                bar.update(1)
        s_star, Q = quadratic_models(table, cands, step)
        B = _slope_operator(kind, H, W, scale, dpdu)
        x = regularised_solve(s_star, Q, B, smooth)
        # refinement: each texel's neighbours now at their estimates, the same
        # offset added to every texel (a Jacobi sweep by lookup, halving steps)
        offsets = np.array([[dx, dy] for dx in (-1, 0, 1) for dy in (-1, 0, 1)], np.float64)
        eye = np.broadcast_to(np.eye(2), (H, W, 2, 2))
        for r in range(refine):
            h = step / 2 ** min(r + 1, 3)
            D = x.reshape(H, W)[..., None] if kind == "height" else None
            base = _slopes_of_heights(D[..., 0], scale, dpdu) if kind == "height" else x.reshape(H, W, 2)
            table = np.empty((len(offsets), H, W))
            for k, o in enumerate(offsets * h):
                tex = (_texels_of(kind, o, tex_shape, scale, dpdu, base=D) if kind == "height"
                       else _texels_of(kind, base + o, tex_shape, scale, dpdu))
                table[k] = errors(tex)
                if bar is not None:
                    bar.update(1)
            x = regularised_solve(base + offsets[np.argmin(table, 0)] * h, eye, B, smooth)
    finally:
        if bar is not None:
            bar.close()
        params[param] = mi.TensorXf(original)
        params.update()
    if kind == "height":
        D = x.reshape(H, W)
        return (D - D.min())[..., None].astype(np.float32), renders
    return _texels_of(kind, x.reshape(H, W, 2), tex_shape, scale, dpdu), renders


def quadratic_models(table, cands, step):
    """Per texel a quadratic model of the splatted error about its best
    candidate, E(s) ≈ e + gᵀd + ½ dᵀQd (least squares over the candidates
    within two grid steps): the minimiser s* (kept within that
    neighbourhood) and Q, positive semi-definite (its eigenvalues clipped
    at 0); texels no pixel sees get Q = 0."""
    K, H, W = table.shape
    best = np.argmin(table, 0)
    s_star = np.zeros((H, W, 2))
    Q = np.zeros((H, W, 2, 2))
    near = np.linalg.norm(cands[:, None, :] - cands[None, :, :], axis=-1) <= 2.01 * step
    for i in range(H):
        for j in range(W):
            k0 = best[i, j]
            idx = np.flatnonzero(near[k0])
            d = cands[idx] - cands[k0]
            e = table[idx, i, j]
            if len(idx) < 6 or not np.isfinite(e).all():
                s_star[i, j] = cands[k0]
                continue
            A = np.stack([np.ones(len(idx)), d[:, 0], d[:, 1], 0.5 * d[:, 0] ** 2, d[:, 0] * d[:, 1],
                          0.5 * d[:, 1] ** 2], -1)
            coef = np.linalg.lstsq(A, e, rcond=None)[0]
            q = np.array([[coef[3], coef[4]], [coef[4], coef[5]]])
            w, V = np.linalg.eigh(q)
            w = np.maximum(w, 1e-3 * max(w.max(), 0.0))
            q = (V * w) @ V.T
            g = coef[1:3]
            delta = -np.linalg.solve(q, g) if w.min() > 0 else np.zeros(2)
            if np.linalg.norm(delta) > 2 * step:
                delta *= 2 * step / np.linalg.norm(delta)
            s_star[i, j] = cands[k0] + delta
            Q[i, j] = q
    return s_star, Q


def _slope_operator(kind, H, W, scale, dpdu):
    """Sparse B with slopes = B x: for a height map the central differences
    (np.gradient's, one-sided at the edges) of the heights x (H W) in
    tangent-space slopes, else the identity on the slopes x (H W 2)."""
    import scipy.sparse as sp
    if kind != "height":
        return sp.identity(2 * H * W, format="csr")

    def diff(n):
        D = sp.lil_matrix((n, n))
        for k in range(n):
            lo, hi = max(k - 1, 0), min(k + 1, n - 1)
            D[k, hi] += 1.0 / (hi - lo)
            D[k, lo] -= 1.0 / (hi - lo)
        return D.tocsr()
    Gx = sp.kron(sp.identity(H), diff(W))       # along columns (u)
    Gy = sp.kron(diff(H), sp.identity(W))       # along rows (v)
    Sx, Sy = -Gx * (scale * W / dpdu[0]), -Gy * (scale * H / dpdu[1])
    # interleave (s_x, s_y) per texel
    B = sp.vstack([Sx, Sy]).tocsr()
    perm = np.arange(2 * H * W).reshape(2, H * W).T.ravel()
    return B[perm]


def regularised_solve(s_star, Q, B, smooth):
    """x minimising Σ_t (s_t - s*_t)ᵀ Q_t (s_t - s*_t) + μ Σ |s_t - s_t'|²
    (neighbouring texels t, t'; μ = ``smooth`` times the median trace of Q)
    + 1e-9 μ |x|², with s = B x: a sparse linear least-squares solve."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    H, W = s_star.shape[:2]
    blocks = sp.block_diag([Q[i, j] for i in range(H) for j in range(W)], format="csr")
    tr = np.trace(Q, axis1=-2, axis2=-1)
    mu = smooth * float(np.median(tr[tr > 0])) if np.any(tr > 0) else 1.0

    def diff(m):
        return sp.diags([-np.ones(m - 1), np.ones(m - 1)], [0, 1], shape=(m - 1, m))
    Dx = sp.kron(sp.identity(H), diff(W))
    Dy = sp.kron(diff(H), sp.identity(W))
    Dn = sp.vstack([Dx, Dy])
    R = sp.kron(Dn, sp.identity(2)).tocsr()      # differences of both slope components
    A = B.T @ (blocks + mu * (R.T @ R)) @ B + 1e-9 * mu * sp.identity(B.shape[1])
    b = B.T @ (blocks @ s_star.reshape(-1))
    return spla.spsolve(A.tocsc(), b)


def _texel_slopes(slope, scale, dpdu, H, W):
    """Tangent-space slopes (H, W, 2) -> height differences per texel along
    columns and rows (the inverse of :func:`_texels_of`'s ramp)."""
    return (-slope[..., 0] * dpdu[0] / (scale * W), -slope[..., 1] * dpdu[1] / (scale * H))


def _slopes_of_heights(D, scale, dpdu):
    """Tangent-space slopes (H, W, 2) of the height map ``D`` (central
    differences in texel units)."""
    H, W = D.shape
    gy, gx = np.gradient(D)
    return np.stack([-gx * scale * W / dpdu[0], -gy * scale * H / dpdu[1]], -1)
