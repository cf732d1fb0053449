"""Environment light for the rasterizer: the unshadowed integral exactly, the
shadows from a few directions that carry equal power.

Light from an environment emitter reaching a point x with BSDF f is

    L(x) = ∫ Le(ω) f(x, ω) cos θ V(x, ω) dω
         = U(x) − ∫ Le(ω) f(x, ω) cos θ (1 − V(x, ω)) dω

U, the unshadowed integral, needs no visibility; only the occluded part does.
This module splits it that way (a control variate whose expectation is known):

* U for diffuse surfaces is the albedo over π times the irradiance
  E(n) = ∫ Le(ω) max(n·ω, 0) dω, read from a table over normals that sums the
  whole environment (:func:`irradiance_table`: every texel of the emitter
  evaluated on a latitude-longitude grid, the clamped cosine exact per texel
  direction);  other BSDFs estimate U with per-pixel importance samples of the
  emitter's own ``sample_direction`` (unbiased, Monte Carlo noise);
* the occluded part by the median-cut directions of Debevec (2005, "A median
  cut algorithm for light probe sampling"): the sphere is split into K regions
  of equal power, each stands for a directional light through its power-weighted
  centroid carrying the region's power P_k = ∫_R Le dω, and each such light casts
  one hard shadow S_k (a shadow map or a shadow volume, :mod:`raster.shadows`):

      L(x) ≈ U(x) + Σ_k f(x, ω_k) cos θ_k P_k (S_k − 1).

Where nothing is occluded the estimate is U itself (exact, at any K); the
occluded part converges as K grows (the regions shrink onto single texels).
The same K directions serve every pixel, so the shadow passes handle them like
any directional light.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError

GRID_MIN = (256, 128)          # latitude-longitude radiance grid, at least (width, height)
GRID_MAX = (1024, 512)         # ... and at most (a finer envmap is resampled by its own eval)
TABLE = (96, 49)               # irradiance table over normals: columns (phi), rows (theta, poles included)
TABLE_SOURCE = (128, 64)       # the radiance grid the table sums, at most (2x2 blocks merged above)
LUMINANCE = (0.2126, 0.7152, 0.0722)   # Rec. 709 luminance, Mitsuba's mi.luminance


@dataclass
class EnvironmentLight:
    """An environment emitter prepared for the rasterizer (see the module docstring).

    ============== ==============================================================
    ``directions`` (K, 3) unit world directions towards the median-cut lights
    ``power``      (K, C) their powers P_k = ∫_R Le dω (C spectrum channels)
    ``table``      mi.Float, the irradiance table, TABLE[1] x TABLE[0] x C
    ``channels``   C
    ============== ==============================================================
    """
    directions: np.ndarray
    power: np.ndarray
    table: object
    channels: int

    def irradiance(self, n) -> mi.Spectrum:
        """E(n) = ∫ Le(ω) max(n·ω, 0) dω for unit world normals ``n``: bilinear in
        the table (columns wrap in phi; the pole rows are single normals)."""
        W, H = TABLE
        C = self.channels
        theta = dr.acos(dr.clip(n[1], -1.0, 1.0))
        phi = dr.atan2(n[2], n[0])
        phi = dr.select(phi < 0, phi + 2 * math.pi, phi)
        fy = theta * ((H - 1) / math.pi)
        fx = phi * (W / (2 * math.pi))
        y0 = dr.minimum(mi.UInt32(dr.floor(fy)), H - 2)
        x0 = mi.UInt32(dr.floor(fx)) % W
        ty = fy - mi.Float(y0)
        tx = fx - dr.floor(fx)
        x1 = (x0 + 1) % W
        out = []
        for c in range(C):
            g = lambda y, x: dr.gather(mi.Float, self.table, (y * W + x) * C + c)
            top = dr.lerp(g(y0, x0), g(y0, x1), tx)
            bot = dr.lerp(g(y0 + 1, x0), g(y0 + 1, x1), tx)
            out.append(dr.lerp(top, bot, ty))
        return mi.Spectrum(*out) if C > 1 else mi.Spectrum(out[0])


def grid_directions(width: int, height: int, vertex_rows: bool = False) -> np.ndarray:
    """(height, width, 3) unit directions of a latitude-longitude grid, +y the
    pole (theta = 0), phi from +x towards +z; texel centres, or with
    ``vertex_rows`` rows from pole to pole (theta = i pi / (height - 1))."""
    i = np.arange(height, dtype=np.float64)
    theta = i * math.pi / (height - 1) if vertex_rows else (i + 0.5) * math.pi / height
    phi = (np.arange(width, dtype=np.float64) + (0.0 if vertex_rows else 0.5)) * 2 * math.pi / width
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    return np.stack([st * np.cos(phi)[None], ct + 0 * phi[None], st * np.sin(phi)[None]], -1)


def _grid_size(emitter):
    params = mi.traverse(emitter)
    w, h = GRID_MIN
    for k in params.keys():
        v = params[k]
        if k.endswith("data") and dr.is_tensor_v(v) and len(v.shape) >= 2:
            h, w = max(h, int(v.shape[0])), max(w, 2 * int(v.shape[0]))
    w, h = min(w, GRID_MAX[0]), min(h, GRID_MAX[1])
    return w + (w % 2), h


def radiance_grid(emitter, width: int, height: int, with_attached: bool = False):
    """(Le (H, W, C) float64, directions (H, W, 3), solid angles (H, W)): the
    emitter's radiance at the texel centres of a latitude-longitude grid, by its
    own ``eval`` (to_world and filtering included); ``with_attached``: also
    the radiance as a flat Dr.Jit array on the AD graph (None without
    derivatives), which :func:`attached_irradiance_table` differentiates."""
    d = grid_directions(width, height).reshape(-1, 3)
    n = len(d)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(*[mi.Float(-d[:, j].astype(np.float32)) for j in range(3)])
    si.t = dr.inf
    Le = emitter.eval(si, True)
    attached = _attached_grid(Le, n)
    Le = np.array(dr.detach(Le), dtype=np.float64).reshape(len(Le), -1)
    Le = np.broadcast_to(Le, (Le.shape[0], n)).T     # a constant emitter evaluates to one value
    if not np.all(np.isfinite(Le)) or (Le < 0).any():
        raise ReliefError(f"raster: emitter {emitter.id()!r} ({emitter.class_name()}): radiance is "
                          "negative or not finite somewhere; cannot light the scene with it")
    theta = (np.arange(height) + 0.5) * math.pi / height
    domega = np.repeat((np.sin(theta) * (math.pi / height) * (2 * math.pi / width))[:, None], width, 1)
    grid = (Le.reshape(height, width, -1), d.reshape(height, width, 3), domega)
    return grid + (attached,) if with_attached else grid


def _attached_grid(Le, n):
    """The grid's radiance as one flat Dr.Jit array (texel-major, channels
    last) when it carries derivatives of the emitter's parameters, else None."""
    channels = [Le[c] for c in range(dr.size_v(Le))]
    if not any(dr.grad_enabled(c) for c in channels):
        return None
    C = len(channels)
    flat = dr.zeros(mi.Float, n * C)
    index = dr.arange(mi.UInt32, n)
    for c, v in enumerate(channels):
        dr.scatter(flat, v + dr.zeros(mi.Float, n), index * C + c)    # a constant emitter: one value
    return flat


def _luminance(Le):
    return Le @ np.array(LUMINANCE) if Le.shape[-1] == 3 else Le[..., 0]


def median_cut(Le, dirs, domega, count: int):
    """(directions (count, 3), power (count, C)): Debevec's median cut on the
    power Le dω of a latitude-longitude grid.  A region holding n lights is cut
    across its longer side (in angle: width sin(theta) against height) where its
    luminance power reaches floor(n/2)/n, and each side takes lights in proportion to the
    power it got, until each holds one; a single texel that must hold n lights
    gives n copies of its direction with power/n each."""
    P = _luminance(Le) * domega
    H, W = P.shape
    theta = (np.arange(H) + 0.5) * math.pi / H
    out_d, out_p = [], []
    stack = [(0, H, 0, W, int(count))]
    while stack:
        r0, r1, c0, c1, n = stack.pop()
        if n == 1 or (r1 - r0 == 1 and c1 - c0 == 1):
            w = P[r0:r1, c0:c1]
            total = w.sum()
            if total > 0:
                d = (dirs[r0:r1, c0:c1] * w[..., None]).sum((0, 1))
            else:
                d = dirs[r0:r1, c0:c1].sum((0, 1))
            d = d / max(np.linalg.norm(d), 1e-300)
            p = (Le[r0:r1, c0:c1] * domega[r0:r1, c0:c1, None]).sum((0, 1))
            for _ in range(n):
                out_d.append(d)
                out_p.append(p / n)
            continue
        mid = np.sin(theta[(r0 + r1) // 2])
        across = (c1 - c0) * (2 * math.pi / W) * mid >= (r1 - r0) * (math.pi / H)
        if c1 - c0 == 1:
            across = False
        if r1 - r0 == 1:
            across = True
        block = P[r0:r1, c0:c1]
        marg = block.sum(0) if across else block.sum(1)
        cum = np.cumsum(marg)
        if cum[-1] > 0:
            # the cut nearest half the power; each side then takes lights in
            # proportion to the power it got (a texel may hold many lights)
            goal = cum[-1] * (n // 2) / n
            s = int(np.searchsorted(cum, goal)) + 1
            s = min(max(s, 1), len(marg) - 1)
            if s > 1 and abs(cum[s - 2] - goal) < abs(cum[s - 1] - goal):
                s -= 1
            nl = int(round(n * cum[s - 1] / cum[-1]))
        else:
            s, nl = len(marg) // 2, n // 2
        s = min(max(s, 1), len(marg) - 1)
        nl = min(max(nl, 1), n - 1)
        if across:
            stack += [(r0, r1, c0, c0 + s, nl), (r0, r1, c0 + s, c1, n - nl)]
        else:
            stack += [(r0, r0 + s, c0, c1, nl), (r0 + s, r1, c0, c1, n - nl)]
    return np.array(out_d), np.array(out_p)


def _coarsening(shape) -> int:
    """How many 2x2 merges :func:`irradiance_table` makes of an (H, W) grid."""
    H, W = shape
    k = 0
    while W > TABLE_SOURCE[0] and H > TABLE_SOURCE[1] and H % 2 == 0 and W % 2 == 0:
        H, W, k = H // 2, W // 2, k + 1
    return k


def irradiance_table(Le, dirs, domega) -> np.ndarray:
    """(TABLE[1], TABLE[0], C) irradiance E(n) = Σ_t Le_t max(n·ω_t, 0) dω_t at the
    normals of a vertex-row latitude-longitude grid (:func:`grid_directions`)."""
    for _ in range(_coarsening(domega.shape)):
        Le, dirs, domega = _coarsen(Le, dirs, domega)
    W, H = TABLE
    normals = grid_directions(W, H, vertex_rows=True).reshape(-1, 3)
    D = dirs.reshape(-1, 3).astype(np.float32)
    Lw = (Le.reshape(len(D), -1) * domega.reshape(-1, 1)).astype(np.float32)
    normals = normals.astype(np.float32)
    E = np.zeros((len(normals), Lw.shape[1]))
    step = 1024
    for i in range(0, len(D), step):       # chunks: the cosine block stays small
        cosb = normals @ D[i:i + step].T
        np.maximum(cosb, 0.0, out=cosb)
        E += cosb @ Lw[i:i + step]
    return E.reshape(H, W, -1)


def irradiance_table_adjoint(gE, dirs, domega) -> np.ndarray:
    """(H, W, C) derivative of Σ gE · E with respect to the grid's radiance Le:
    E is linear in Le (E = cos · blocksum(Le dω)), so it is dω times the
    block sums' transpose (each block's value spread over its texels) of
    cos^T gE."""
    k = _coarsening(domega.shape)
    D, w = dirs, domega
    for _ in range(k):
        _, D, w = _coarsen(np.zeros(w.shape + (1,)), D, w)
    W, H = TABLE
    normals = grid_directions(W, H, vertex_rows=True).reshape(-1, 3).astype(np.float64)
    D = D.reshape(-1, 3)
    g = gE.reshape(len(normals), -1).astype(np.float64)
    gLw = np.zeros((len(D), g.shape[1]))
    step = 1024
    for i in range(0, len(D), step):
        gLw[i:i + step] = np.maximum(D[i:i + step] @ normals.T, 0.0) @ g
    h, wd = w.shape
    gLw = gLw.reshape(h, wd, -1)
    if k:
        gLw = np.repeat(np.repeat(gLw, 1 << k, 0), 1 << k, 1)
    return gLw * domega[..., None]


class _IrradianceTable(dr.CustomOp):
    """The irradiance table as a function of the grid's radiance on the AD
    graph (its numpy sums forward and their transpose backward)."""

    def eval(self, Le, grid):
        self.grid = grid            # (Le, dirs, domega) of the numpy grid
        _, dirs, domega = grid
        E = irradiance_table(grid[0], dirs, domega)
        return mi.Float(np.ascontiguousarray(E.ravel(), dtype=np.float32))

    def forward(self):
        _, dirs, domega = self.grid
        g = np.array(self.grad_in("Le"), np.float64).reshape(self.grid[0].shape)
        self.set_grad_out(mi.Float(np.ascontiguousarray(irradiance_table(g, dirs, domega).ravel(), np.float32)))

    def backward(self):
        _, dirs, domega = self.grid
        g = irradiance_table_adjoint(np.array(self.grad_out(), np.float64), dirs, domega)
        self.set_grad_in("Le", mi.Float(np.ascontiguousarray(g.ravel(), np.float32)))

    def name(self):
        return "irradiance_table"


def _coarsen(Le, dirs, domega):
    """Merge 2x2 texel blocks: the block's power at its solid-angle centroid
    (the clamped cosine varies to second order across a block)."""
    H, W = domega.shape
    blk = lambda a: a.reshape(H // 2, 2, W // 2, 2, *a.shape[2:]).sum((1, 3))
    w = blk(domega)
    L = blk(Le * domega[..., None]) / w[..., None]
    d = blk(dirs * domega[..., None])
    return L, d / np.linalg.norm(d, axis=-1, keepdims=True), w


_CACHE: dict = {}


def _emitter_key(emitter):
    """(the parameters' values, whether any carries derivatives)."""
    params = mi.traverse(emitter)
    key, grad = [], False
    for k in params.keys():
        v = params[k]
        if hasattr(v, "matrix"):
            grad |= dr.grad_enabled(v.matrix)
            key.append((k, np.asarray(v.matrix, np.float64).tobytes()))
        elif dr.is_array_v(v) or dr.is_tensor_v(v):
            grad |= dr.grad_enabled(v)
            key.append((k, np.asarray(dr.detach(v)).tobytes()))
        else:
            key.append((k, repr(v)))
    return tuple(key), grad


def prepare(emitter, count: int) -> EnvironmentLight:
    """The :class:`EnvironmentLight` of an infinite ``emitter`` with ``count``
    median-cut directions; kept while the emitter's parameter values, the
    variant and ``count`` are the same."""
    values, grad = _emitter_key(emitter)
    key = (mi.variant(), id(emitter), int(count), values)
    hit = _CACHE.get(key[:3])
    if hit is not None and hit[0] == key and not grad:
        return hit[1]
    Le, dirs, domega, attached = radiance_grid(emitter, *_grid_size(emitter), with_attached=True)
    d, p = median_cut(Le, dirs, domega, int(count))
    C = Le.shape[-1]
    if attached is not None:
        # the unshadowed diffuse light follows the emitter's parameters (scale,
        # data, radiance); the median-cut powers of the shadowed part do not
        table = dr.custom(_IrradianceTable, attached, (Le, dirs, domega))
        return EnvironmentLight(directions=d, power=p, table=table, channels=C)
    E = irradiance_table(Le, dirs, domega)
    table = mi.Float(np.ascontiguousarray(E.ravel(), dtype=np.float32))
    dr.make_opaque(table)
    env = EnvironmentLight(directions=d, power=p, table=table, channels=C)
    _CACHE[key[:3]] = (key, env, emitter)     # the emitter pinned: its id is not reused
    return env



def is_diffuse(bsdf) -> bool:
    """Whether ``bsdf`` is Mitsuba's ``diffuse``, alone or in ``twosided``
    (f = albedo / π: its unshadowed integral is albedo E(n) / π)."""
    if bsdf is None:
        return False
    name = bsdf.class_name()
    if name == "SmoothDiffuse":
        return True
    if name == "TwoSidedBRDF":
        kids = []

        class Collect(mi.TraversalCallback):
            def put(self, n, value, *rest):
                if isinstance(value, mi.BSDF):
                    kids.append(value)

        bsdf.traverse(Collect())
        return bool(kids) and all(k.class_name() == "SmoothDiffuse" for k in kids)
    return False


def direction_sample(d, n: int) -> mi.DirectionSample3f:
    """A DirectionSample3f towards world direction ``d`` (the same in all ``n``
    lanes, opaque: no recompiles), at infinite distance."""
    ds = dr.zeros(mi.DirectionSample3f, n)
    ds.d = mi.Vector3f(*[dr.opaque(mi.Float, float(x)) for x in d]) + dr.zeros(mi.Vector3f, n)
    ds.pdf = mi.Float(1.0) + dr.zeros(mi.Float, n)
    ds.dist = dr.inf
    ds.delta = True
    return ds


def spectrum(power_row) -> mi.Spectrum:
    """An opaque mi.Spectrum of one row of :attr:`EnvironmentLight.power`."""
    v = [dr.opaque(mi.Float, float(x)) for x in power_row]
    return mi.Spectrum(*v) if len(v) > 1 else mi.Spectrum(v[0])
