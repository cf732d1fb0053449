"""Fragments from triangles: watertight, exact, vectorized; the depth test.

Pipeline (every step one vectorized Dr.Jit pass, no loop over triangles,
rows or pixels):

1. corners to camera space, :func:`raster.core.clip.clip` (near/far planes, guard band);
2. setup per triangle: project to the sample grid, snap to fixed point
   (1/``SUBPIXEL`` of a sample), signed area, facing, culling, row range;
3. rows: per-triangle row counts -> ``dr.cumsum`` offsets -> each row finds its
   triangle by scattering triangle ids at the offsets and a running maximum
   (``dr.prefix_reduce(Max)``); each row computes its exact span of covered
   sample columns from the three edge functions;
4. fragments: the same expansion from row spans to samples.

Coverage is exact: snapped coordinates are integers, edge functions are
evaluated in float64 where every product and sum of them is an exact integer
(coordinates are bounded by the guard band: |x| < 2^23 subpixel units).  A
sample on an edge belongs to the triangle only if the edge is a *top-left*
edge (the tie rule of D3D/OpenGL: equivalent to nudging every sample by
(-e, -e^2)), so of two triangles sharing an edge exactly one covers a sample
on it, and a closed mesh covers every sample it projects onto exactly once
per layer.

Samples: a pixel holds ``n x n`` samples (``spp = n^2``) of a stratified grid
at ((i + 0.5)/n, (j + 0.5)/n) inside the pixel; ``spp = 1`` is the pixel centre.
Sample indices are pixel-major: ``sample = pixel * spp + j * n + i`` with
``pixel = y * width + x``.

Depth test: ``dr.scatter_reduce(Min)`` of UInt64 keys ``(float bits of camera
z) << 32 | triangle id`` per sample (positive floats order like their bits),
a float scatter-min being unreliable in Dr.Jit 1.5.  Depth is the camera-space
z of the original triangle's plane at the sample, so the pieces of a clipped
triangle agree with it exactly.
"""
from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from mitsuba_plugins import ReliefError
from mitsuba_plugins.values import square_root

from . import clip as _clip
from . import hiz as _hiz
from . import reconstruction as _reconstruction
from . import streams as _streams
from .depth import EMPTY, NO_TRIANGLE, plane_inv_z, row_inv_z  # noqa: F401 (shared with hiz)

SUBPIXEL = 256                # fixed-point steps per sample (8 bits, like GPUs)
MAX_GRID = 16384              # largest sample-grid side (with clip.GUARD: |x| < 2^15 samples)


@dataclass
class Target:
    """The sample grid of a render: ``width x height`` pixels, ``n x n`` samples each."""
    width: int
    height: int
    n: int = 1
    rfilter: object = None     # the film's reconstruction filter (None: box), raster.core.reconstruction

    @classmethod
    def for_spp(cls, width: int, height: int, spp: int, rfilter=None) -> "Target":
        n = square_root(spp)
        if n < 1:
            raise ReliefError(f"raster: spp: expected a square number (1, 4, 9, 16, ...: an n x n "
                              f"stratified grid per pixel), got {spp!r}")
        t = cls(int(width), int(height), n, rfilter)
        if max(t.grid_w, t.grid_h) > MAX_GRID:
            raise ReliefError(f"raster: {width}x{height} pixels at spp={spp} is a {t.grid_w}x{t.grid_h} "
                              f"sample grid; at most {MAX_GRID} samples per side")
        return t

    @property
    def spp(self) -> int:
        return self.n * self.n

    @property
    def grid_w(self) -> int:
        return self.width * self.n

    @property
    def grid_h(self) -> int:
        return self.height * self.n

    @property
    def size(self) -> int:
        return self.width * self.height * self.n * self.n

    def sample_index(self, gx, gy):
        """Pixel-major sample index of grid column ``gx``, row ``gy`` (UInt32)."""
        n = self.n
        if n == 1:
            return gy * self.width + gx
        px, py = gx // n, gy // n
        return ((py * self.width + px) * n + (gy - py * n)) * n + (gx - px * n)

    def representative_samples(self):
        """UInt32 per pixel: the sample nearest its centre (the AOVs' sample)."""
        n = self.n
        return dr.arange(mi.UInt32, self.width * self.height) * self.spp + (n // 2) * n + n // 2

    @property
    def resolve_gathers(self) -> bool:
        """Whether :meth:`resolve` reads other pixels' samples (any filter but
        box): a gather, whose source is best evaluated first, with whatever
        else the same kernel computes."""
        return not _reconstruction.is_box(self.rfilter)

    def resolve(self, values):
        """The film's reconstruction filter over the samples (pixel-major order):
        box, the mean over the n x n samples of each pixel; tent, gaussian, ...
        as Mitsuba weights samples (:mod:`raster.core.reconstruction`)."""
        if self.resolve_gathers:
            return _reconstruction.resolve(self, values, self.rfilter)
        if self.spp == 1:
            return values
        if dr.depth_v(values) > 1:
            return type(values)(*[dr.block_sum(values[i], self.spp) * (1.0 / self.spp)
                                  for i in range(len(values))])
        return dr.block_sum(values, self.spp) * (1.0 / self.spp)

    def sample_position(self, s):
        """Grid position (centre of the sample, in samples) of sample index ``s``."""
        n, spp = self.n, self.n * self.n
        pixel = s // spp
        k = s - pixel * spp
        py = pixel // self.width
        px = pixel - py * self.width
        ky = k // n
        kx = k - ky * n
        return mi.Float(px * n + kx) + 0.5, mi.Float(py * n + ky) + 0.5


@dataclass
class Fragments:
    """A fragment stream: one entry per (sample, triangle) covering it.

    ============ ===================================================================
    ``sample``   UInt32 sample index (see :class:`Target`)
    ``tri``      UInt32 id of the triangle (as passed to :func:`fragments`)
    ``depth``    Float camera-space z of the triangle at the sample
    ``front``    Bool: the triangle faces the camera (its geometric normal, as
                 wound, points towards the eye; ``flip`` inverts it per triangle)
    ============ ===================================================================
    """
    sample: mi.UInt32
    tri: mi.UInt32
    depth: mi.Float
    front: mi.Bool

    def __len__(self):
        return dr.width(self.sample)

    def subset(self, keep) -> "Fragments":
        """The fragments where ``keep`` (Bool per fragment) holds, compacted."""
        idx = dr.compress(keep)
        g = lambda a: dr.gather(type(a), a, idx)
        return Fragments(g(self.sample), g(self.tri), g(self.depth), g(self.front))


# Fragments per lane of a FragmentChunks stream: 4 measured best (1024^2 shadow
# map, 2k triangles: 5.8 -> 4.3 ms on 1 thread; 512^2 depth pass: 3.3 -> 2.7 ms
# on 1 thread, 2.2 -> 2.0 ms on 2; chunks of 8 and 16 waste lanes at the end of
# each row span).
CHUNK = 4


@dataclass
class FragmentChunks:
    """A fragment stream for a single scattering consumer, one lane per chunk
    of up to ``len(parts)`` consecutive samples of a row span: ``parts[k]``
    (:class:`Fragments`, one entry per chunk) holds the k-th fragment of every
    chunk, where ``active[k]`` (Bool) says the chunk has one.  Row data,
    depth planes and ids are read once per chunk instead of per fragment.
    ``len()``: the number of chunks."""
    parts: list
    active: list
    chunks: int
    spans: mi.UInt32 = None       # samples per row span, for fragment_count()

    def __len__(self):
        return self.chunks

    def fragment_count(self) -> int:
        return int(dr.sum(self.spans)[0]) if self.chunks else 0


def stream_parts(frags):
    """[(Fragments, active)] of a :class:`Fragments` stream (one part, all
    active) or of :class:`FragmentChunks`, for a consumer that scatters."""
    if isinstance(frags, FragmentChunks):
        return list(zip(frags.parts, frags.active))
    return [(frags, True)] if len(frags) else []


def expand(counts: mi.UInt32):
    """For ``counts[i]`` items per owner i: (owner of each item, its rank, total).

    Offsets by an exclusive prefix sum; each owner with items writes its id at
    its offset and a running maximum fills the gaps (ids grow with offsets)."""
    n = dr.width(counts)
    if n == 0:
        return dr.zeros(mi.UInt32, 0), dr.zeros(mi.UInt32, 0), 0
    off = dr.prefix_reduce(dr.ReduceOp.Add, counts)
    dr.eval(off)
    total = int(dr.gather(mi.UInt32, off, n - 1)[0] + dr.gather(mi.UInt32, counts, n - 1)[0])
    if total == 0:
        return dr.zeros(mi.UInt32, 0), dr.zeros(mi.UInt32, 0), 0
    owner = dr.zeros(mi.UInt32, total)
    dr.scatter(owner, dr.arange(mi.UInt32, n), off, counts > 0)
    owner = dr.prefix_reduce(dr.ReduceOp.Max, owner, exclusive=False)
    # rank stays symbolic: computed inside the consumer's kernel (one gather)
    # instead of a kernel of its own that writes and rereads it.
    rank = dr.arange(mi.UInt32, total) - dr.gather(mi.UInt32, off, owner)
    dr.eval(owner)
    return owner, rank, total


def depth_planes(c0, c1, c2, camera, target: Target, c=None):
    """Per triangle, 1/z = a * X + b * Y + e at grid position (X, Y) (samples),
    from the camera-space corners of the (unclipped) triangle."""
    c = c or camera.opaque()
    # Direction through grid position (X, Y): D = (pX + q, rY + s, 1)  (camera.camera_direction)
    sw = 1.0 / (camera.width * target.n)
    sh = 1.0 / (camera.height * target.n)
    p, q = sw / c["ax"], -c["cx"] / c["ax"]
    r, s = sh / c["ay"], -c["cy"] / c["ay"]
    nrm = dr.cross(c1 - c0, c2 - c0)
    inv = dr.rcp(dr.dot(nrm, c0))
    # Plane n.P = n.c0 with P = z D  =>  1/z = n.D / n.c0
    return nrm[0] * p * inv, nrm[1] * r * inv, (nrm[0] * q + nrm[1] * s + nrm[2]) * inv


def fragments(v0, v1, v2, camera, target: Target, *, tri=None, flip=None, cull=None,
              planes=None, depth_offset=None, c=None, hiz=None, drop_facing=None, chunk: int = 1):
    """Rasterize world-space triangles (corners ``v0, v1, v2``: mi.Point3f) for
    ``camera`` on ``target``; returns every fragment (no depth test).

    ============ ====================================================================
    ``tri``      UInt32 id per triangle reported in the fragments (default: 0..T-1)
    ``flip``     Bool per triangle: invert its facing (Mitsuba's flip_normals)
    ``cull``     None, 'back' or 'front': drop triangles facing away from / towards
                 the camera
    ``planes``   precomputed :func:`depth_planes` (optional)
    ``depth_offset`` UInt32 per triangle: units in the last place subtracted from
                 its fragments' depth (like glPolygonOffset's units): coplanar
                 surface-detail polygons (decals) win the depth test over their base
    ``hiz``      :class:`raster.core.hiz.HiZ` of the depth buffer the fragments will be
                 tested against: drop row spans whose every fragment fails the
                 depth test ``less`` there (for consumers that count only passing
                 fragments; ignored with ``depth_offset``)
    ``chunk``    > 1: a symbolic :class:`FragmentChunks` of that many fragments
                 per lane instead (for one scattering consumer: :func:`depth_test`)
    ``drop_facing`` Int32 per triangle: 1 drops it where wound away from the eye,
                 -1 where wound towards it (before ``flip``), 0 keeps it
                 (:mod:`raster.core.backface`)
    ============ ====================================================================
    """
    if cull not in (None, "back", "front"):
        raise ReliefError(f"raster: cull: expected None, 'back' or 'front', got {cull!r}")
    c = c or camera.opaque()
    T = dr.width(v0[0])
    c0, c1, c2 = camera.to_camera(v0, c), camera.to_camera(v1, c), camera.to_camera(v2, c)
    if planes is None:
        planes = depth_planes(c0, c1, c2, camera, target, c)
    pa, pb, pe = planes
    _streams.evaluate(c0, c1, c2, pa, pb, pe)
    # Clip with internal ids 0..T-1 (they index planes, flip, offsets); report `tri`.
    k0, k1, k2, ktri = _clip.clip(c0, c1, c2, dr.arange(mi.UInt32, T), camera, target.grid_w,
                                  target.grid_h, c)
    return _rasterize_clipped(k0, k1, k2, ktri, camera, target, flip, cull, (pa, pb, pe), c,
                              tri, depth_offset, hiz=hiz,
                              drop_facing=drop_facing, materialize=chunk <= 1, chunk=chunk)


def fragments_clipped(c0, c1, c2, camera, target: Target, *, tri=None, planes, depth_offset=None,
                      c=None, hiz=None, materialize: bool = True, drop_facing=None, chunk: int = 1):
    """:func:`fragments` of camera-space triangles already inside the clip
    planes of ``camera`` (:func:`raster.core.clip.planes`, finite corners): no
    world-to-camera copy and no clipper pass.  ``hiz`` (:class:`raster.core.hiz.HiZ`
    of the depth buffer the fragments will be tested against, optional): drop
    the row spans whose every fragment fails the depth test ``less`` there
    (for consumers that count depth-passing fragments only; ignored with
    ``depth_offset``); ``materialize`` False: the stream is left symbolic, for
    a single consumer that scatters from it with atomics (a depth map);
    ``drop_facing``: see :func:`fragments` (per input triangle); ``chunk`` > 1
    (with ``materialize`` False): a symbolic :class:`FragmentChunks` of that
    many fragments per lane."""
    c = c or camera.opaque()
    T = dr.width(c0[0])
    _streams.evaluate(c0, c1, c2, *planes)
    return _rasterize_clipped(c0, c1, c2, dr.arange(mi.UInt32, T), camera, target, None, None, tuple(planes),
                              c, tri, depth_offset, lazy_tri=True,
                              hiz=hiz, materialize=materialize,
                              drop_facing=drop_facing, chunk=chunk)


def _rasterize_clipped(k0, k1, k2, ktri, camera, target, flip, cull, planes, c,
                       user_tri=None, depth_offset=None, lazy_tri=False, hiz=None, materialize=True,
                       drop_facing=None, chunk=1):
    S = float(SUBPIXEL)
    half = S / 2
    W, H = target.grid_w, target.grid_h
    if dr.width(ktri) == 0:
        return empty_fragments()
    # -- setup: project, snap, area, facing, rows -------------------------------
    snap = lambda v: dr.round(mi.Float64(v) * S)
    xs, ys = [], []
    for k in (k0, k1, k2):
        X, Y = camera.project(k, c, scale=target.n)
        xs.append(snap(X)); ys.append(snap(Y))
    x0, x1, x2 = xs
    y0, y1, y2 = ys
    area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    # (x/z, y/z) -> (X, Y) preserves orientation iff ax*ay > 0, world -> camera
    # iff to_world is not a mirror; a triangle whose normal faces the eye has
    # negative area in (x/z, y/z) (camera looks along +z).
    facing_sign = (1.0 if camera.ax * camera.ay > 0 else -1.0) * camera.handedness
    front = (area * facing_sign) < 0
    ok = dr.isfinite(area) & (area != 0)
    if drop_facing is not None:
        d = dr.gather(mi.Int32, drop_facing, ktri)
        ok &= ~(((d == 1) & ~front) | ((d == -1) & front))
    if flip is not None:
        front ^= dr.gather(mi.Bool, flip, ktri)
    if cull == "back":
        ok &= front
    elif cull == "front":
        ok &= ~front
    neg = area < 0
    # Counter-clockwise (positive area) order for the edge functions.
    x1, x2 = dr.select(neg, x2, x1), dr.select(neg, x1, x2)
    y1, y2 = dr.select(neg, y2, y1), dr.select(neg, y1, y2)
    ymin = dr.minimum(dr.minimum(y0, y1), y2)
    ymax = dr.maximum(dr.maximum(y0, y1), y2)
    xmin = dr.minimum(dr.minimum(x0, x1), x2)
    xmax = dr.maximum(dr.maximum(x0, x1), x2)
    row_lo = dr.maximum(dr.ceil((ymin - half) / S), 0.0)
    row_hi = dr.minimum(dr.floor((ymax - half) / S), float(H - 1))
    col_lo = dr.maximum(dr.ceil((xmin - half) / S), 0.0)
    col_hi = dr.minimum(dr.floor((xmax - half) / S), float(W - 1))
    ok &= (row_hi >= row_lo) & (col_hi >= col_lo)
    nrows = mi.UInt32(dr.select(ok, mi.Int32(row_hi - row_lo) + 1, 0))
    tri_data = [x0, y0, x1, y1, x2, y2]
    dr.eval(nrows, row_lo, col_lo, col_hi, front, *tri_data)

    # -- rows: exact span of each row --------------------------------------------
    t, rank, nrow_total = expand(nrows)
    if nrow_total == 0:
        return empty_fragments()
    g64 = lambda a: dr.gather(mi.Float64, a, t)
    X0, Y0, X1, Y1, X2, Y2 = [g64(a) for a in tri_data]
    gy = mi.Int32(dr.gather(mi.Float64, row_lo, t)) + mi.Int32(rank)
    py = mi.Float64(gy) * S + half
    lo = g64(col_lo)
    hi = g64(col_hi)
    for (ax_, ay_, bx_, by_) in ((X0, Y0, X1, Y1), (X1, Y1, X2, Y2), (X2, Y2, X0, Y0)):
        dx, dy = bx_ - ax_, by_ - ay_
        # E(k) = dx (py - ay) - dy (k S + half - ax) >= bias, bias 0 on top-left edges
        owns = (dy > 0) | ((dy == 0) & (dx < 0))
        bias = dr.select(owns, 0.0, 1.0)
        C = dx * (py - ay_) - dy * (half - ax_)
        A = -dy * S
        bound = (bias - C) / A
        lo = dr.select(A > 0, dr.maximum(lo, dr.ceil(bound)), lo)
        hi = dr.select(A < 0, dr.minimum(hi, dr.floor(bound)), hi)
        empty = (A == 0) & (C < bias)
        hi = dr.select(empty, lo - 1, hi)
    if hiz is not None and depth_offset is None:     # offset depths are not the planes' own
        tid_row = dr.gather(mi.UInt32, ktri, t)
        pa, pb, pe = (dr.gather(mi.Float, x, tid_row) for x in planes)
        # clamped into Int32 range; an empty span stays empty
        lo_i, hi_i = mi.Int32(dr.minimum(lo, float(W))), mi.Int32(dr.maximum(hi, -1.0))
        hi = dr.select(_hiz.span_fails(hiz, gy, lo_i, hi_i, pa, pb, pe), lo - 1, hi)
    ncols = mi.UInt32(dr.select(hi >= lo, mi.Int32(hi - lo) + 1, 0))
    row_col0 = mi.Int32(lo)
    dr.eval(ncols, row_col0, gy)
    row_tri = t
    if chunk > 1 and not materialize:
        return _chunks(ncols, row_col0, gy, row_tri, ktri, front, planes, depth_offset, user_tri, target, chunk)

    # -- fragments -----------------------------------------------------------------
    r, rank2, nfrag = expand(ncols)
    if nfrag == 0:
        return empty_fragments()
    tri_local = dr.gather(mi.UInt32, row_tri, r)
    gx = mi.UInt32(dr.gather(mi.Int32, row_col0, r) + mi.Int32(rank2))
    gyf = mi.UInt32(dr.gather(mi.Int32, gy, r))
    tid = dr.gather(mi.UInt32, ktri, tri_local)
    pa, pb, pe = (dr.gather(mi.Float, x, tid) for x in planes)
    depth = dr.rcp(plane_inv_z(pa, gx, row_inv_z(pb, pe, gyf)))
    if depth_offset is not None:
        depth = _offset_depth(depth, dr.gather(mi.UInt32, depth_offset, tid))
    if user_tri is not None:
        tid = dr.gather(mi.UInt32, user_tri, tid)
    frags = Fragments(sample=target.sample_index(gx, gyf), tri=tid, depth=depth,
                      front=dr.gather(mi.Bool, front, tri_local))
    # Materialize the stream: consumers (depth test, stencil counts) scatter
    # from it, several of them may read it, and a per-thread-copy scatter
    # fused into this kernel runs slower (an atomic one fused runs faster).
    if not materialize:
        return frags
    if lazy_tri:
        # ids left symbolic (gathers from evaluated arrays): computed only by
        # a consumer that reads them (the stencil counts do not)
        dr.eval(frags.sample, frags.depth, frags.front)
    else:
        dr.eval(frags.sample, frags.tri, frags.depth, frags.front)
    return frags


def _chunks(ncols, row_col0, gy, row_tri, ktri, front, planes, depth_offset, user_tri, target, K):
    """:class:`FragmentChunks` of the row spans (``ncols`` samples from column
    ``row_col0`` on row ``gy``): depths as the per-fragment stream computes
    them, bit for bit."""
    nch = (ncols + (K - 1)) // K
    r, rank, n = expand(nch)
    if n == 0:
        return FragmentChunks([], [], 0)
    tri_local = dr.gather(mi.UInt32, row_tri, r)
    first = rank * K                                   # the chunk's first sample in its span
    col0 = dr.gather(mi.Int32, row_col0, r) + mi.Int32(first)
    left = dr.gather(mi.UInt32, ncols, r) - first
    gyf = mi.UInt32(dr.gather(mi.Int32, gy, r))
    tid = dr.gather(mi.UInt32, ktri, tri_local)
    pa, pb, pe = (dr.gather(mi.Float, x, tid) for x in planes)
    row_term = row_inv_z(pb, pe, gyf)
    off = None if depth_offset is None else dr.gather(mi.UInt32, depth_offset, tid)
    out_tid = tid if user_tri is None else dr.gather(mi.UInt32, user_tri, tid)
    fr = dr.gather(mi.Bool, front, tri_local)
    parts, active = [], []
    for k in range(K):
        gx = mi.UInt32(col0 + k)
        depth = dr.rcp(plane_inv_z(pa, gx, row_term))
        if off is not None:
            depth = _offset_depth(depth, off)
        parts.append(Fragments(sample=target.sample_index(gx, gyf), tri=out_tid, depth=depth, front=fr))
        active.append(left > k)
    return FragmentChunks(parts, active, n, ncols)


def _offset_depth(depth, off):
    """``depth`` less ``off`` units in the last place (positive depths only)."""
    bits = dr.reinterpret_array(mi.UInt32, depth)
    return dr.select(depth > 0, dr.reinterpret_array(mi.Float, bits - dr.minimum(off, bits)), depth)


def empty_fragments() -> Fragments:
    return Fragments(dr.zeros(mi.UInt32, 0), dr.zeros(mi.UInt32, 0), dr.zeros(mi.Float, 0),
                     dr.zeros(mi.Bool, 0))


# -- depth buffer -------------------------------------------------------------------

def clear_depth(target: Target) -> mi.UInt64:
    """An empty visibility/depth buffer: one UInt64 key per sample."""
    return dr.full(mi.UInt64, EMPTY, target.size)


# How scatter-reductions of fragments into per-sample buffers are compiled
# (few fragments per sample: little contention): atomics, on any thread count.
# Measured on the LLVM backend against Dr.Jit's default (a copy of the buffer
# per thread, reduced afterwards): atomic adds win at 1 and 2 threads (512^2
# and 1024^2 buffers, 90k to 1.1M fragments), and so does the atomic min now
# that the fragment streams are fused into their scatter (the depth pass; the
# 1024^2 shadow-map pass of 2k triangles on one thread: 2.7-2.9 ms against
# 4.1-4.4 ms).
BUFFER_REDUCE = dr.ReduceMode.Direct


def depth_keys(frags: Fragments) -> mi.UInt64:
    bits = dr.reinterpret_array(mi.UInt32, frags.depth)
    return (mi.UInt64(bits) << 32) | mi.UInt64(frags.tri)


def depth_test(frags: Fragments, zbuf: mi.UInt64, active=None) -> mi.UInt64:
    """The nearest fragment per sample: atomic min of packed keys into ``zbuf``
    (a new buffer is returned; ``zbuf`` is not modified).  ``frags``:
    :class:`Fragments` or :class:`FragmentChunks`; ``active`` masks the
    fragments of a :class:`Fragments` stream (e.g. by front/back facing)."""
    out = mi.UInt64(zbuf)
    if len(frags) == 0:
        return out
    if isinstance(frags, FragmentChunks):
        if active is not None:
            raise ReliefError("raster.core.rasterize.depth_test: active: a per-fragment mask needs a Fragments "
                              "stream, got FragmentChunks")
        parts = frags.parts
        valid = [a & (f.depth > 0) & dr.isfinite(f.depth) for f, a in zip(frags.parts, frags.active)]
    else:
        parts, valid = [frags], [(frags.depth > 0) & dr.isfinite(frags.depth)]
    if active is not None:
        valid = [v & active for v in valid]
    # Scatters are copy-on-write in Dr.Jit: the caller's zbuf stays as it was.
    scatter_min(out, [depth_keys(f) for f in parts], [f.sample for f in parts], valid)
    return out


def scatter_min(buffer, value, index, active=True):
    """``dr.scatter_reduce(Min, buffer, value, index, active)`` in place, for
    streams where few values meet at an index (fragments at low overdraw);
    ``value``, ``index``, ``active`` may be lists (the parts of
    :class:`FragmentChunks`), reduced together.

    An atomic minimum (``ReduceMode.Direct``, a compare-and-swap loop per
    value) on any thread count: it keeps what the buffer already holds and
    fuses with a symbolic stream.  Measured against Dr.Jit's default (a copy
    per thread) and against a plain scatter followed by the atomic minimum
    of the values below the one stored (which loses a nearer value already
    in the buffer): fastest of the three on 1 and 2 threads, 2k to 200k
    triangles at 512^2 (chunked depth pass, 2 threads, 20k triangles:
    3.5 ms against 9.3 and 7.5 ms)."""
    if not isinstance(value, list):
        value, index, active = [value], [index], [active]
    for v, i, a in zip(value, index, active):
        dr.scatter_reduce(dr.ReduceOp.Min, buffer, v, i, a, mode=BUFFER_REDUCE)
    dr.eval(buffer)


def resolve(zbuf: mi.UInt64):
    """Visibility buffer -> (valid Bool, triangle id UInt32, camera-space z Float) per sample."""
    valid = zbuf != mi.UInt64(EMPTY)
    tri = mi.UInt32(zbuf & mi.UInt64(0xFFFFFFFF))
    z = dr.reinterpret_array(mi.Float, mi.UInt32(zbuf >> 32))
    return valid, dr.select(valid, tri, NO_TRIANGLE), dr.select(valid, z, dr.inf)


def depth_of(zbuf: mi.UInt64, samples, active=True) -> mi.Float:
    """Camera-space z stored in ``zbuf`` at ``samples`` (inf where empty): for
    depth-tested passes over fragment streams (stencil, shadow volumes).
    ``active``: the lanes that are fragments (a chunk's unused tail lanes point
    past the buffer's end)."""
    key = dr.gather(mi.UInt64, zbuf, samples, active)
    z = dr.reinterpret_array(mi.Float, mi.UInt32(key >> 32))
    return dr.select(key != mi.UInt64(EMPTY), z, dr.inf)
