"""Analytic antialiasing of discontinuity edges: visibility gradients for
coverage and occlusion (Laine et al. 2020, "Modular Primitives for
High-Performance Differentiable Rendering", nvdiffrast's ``antialias``).

A rasterized image is piecewise constant in the vertex positions: a sample
is covered or not, and the derivative of that is zero.  For every pair of
neighbouring samples (horizontal and vertical) whose visible triangles
differ, the nearer of the two triangles is tested for an edge across which
the image jumps (a silhouette: a mesh boundary or an edge between a face
turned towards the view and one turned away; or a crease of the shading)
that crosses the segment between the two sample centres.  With the crossing
at fraction ``t`` from the inside sample A to the outside sample B and each
sample standing for a unit interval around its centre, the occluder covers
``t + 1/2`` of the pair: A takes ``(1/2 - t)`` of B's colour where
``t < 1/2``, else B takes ``(t - 1/2)`` of A's colour.  The blend is linear
in the edge position, so the colour difference across the edge times the
edge's screen-space motion flows to the edge's vertices (through the view's
projection, which may itself depend on differentiable parameters: a light's
position in a shadow map).

Edges more vertical than horizontal are handled by the horizontal pairs
only, the others by the vertical pairs, so every edge crossing is counted
once (Laine et al., Sec. 4.3).  Edges inside smooth shading are left alone:
there the colour is continuous, and blending across them would count the
motion of the shading under the samples a second time.

Topology: vertices welded per part within 1e-6 of its size (tessellations
repeat seam and pole vertices and Mitsuba's cube splits its corners per
face), each edge paired with the face on its other side
(:func:`smooth_neighbours`).  Facing is the sign of the determinant of a
face's view-space corners (the projected area's sign where they are in
front), and edges are clipped to the near plane, so faces that reach behind
the eye keep their silhouettes.

``mode`` of :func:`apply` (``raster.render(..., antialias=...)``):

============= =================================================================
``gradient``  the image is today's (box-filtered samples), its gradient that
              of the blended image: silhouettes are differentiable, the
              forward render is unchanged (default)
``image``     the blended image itself (forward and gradient)
``none``      no blending (no visibility gradients)
============= =================================================================
"""
from __future__ import annotations

import hashlib

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError

from . import rasterize

MODES = ("gradient", "image", "none")


def check(mode):
    if mode not in MODES:
        raise ReliefError(f"raster: antialias: expected one of {', '.join(MODES)}, got {mode!r}")


# -- topology --------------------------------------------------------------------------

_NEIGHBOURS: dict = {}


def _weld(P, part_of_vertex):
    """Welded vertex ids: positions rounded to a grid of 1e-6 of each part's
    size, per part (no edge is shared across parts)."""
    ids = np.zeros(len(P), np.int64)
    finite = np.isfinite(P).all(1)
    key = np.zeros((len(P), 4), np.int64)
    for k in np.unique(part_of_vertex):
        m = (part_of_vertex == k) & finite
        if not m.any():
            continue
        size = max(float(np.ptp(P[m], 0).max()), 1e-30)
        key[m, :3] = np.floor(P[m] / (1e-6 * size) + 0.5).astype(np.int64)
        key[m, 3] = k
    key[~finite, :3] = -1
    key[~finite, 3] = -1 - np.flatnonzero(~finite)       # never welded
    _, ids = np.unique(key, axis=0, return_inverse=True)
    return ids.ravel()


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-30)


def _creases(F, P, N, smooth, W, e0, e1):
    """Bool per edge pair (directed edges e0, e1): the shading jumps across
    it (vertex normals that differ at a welded corner, or flat faces at an
    angle)."""
    t0, k0, t1, k1 = e0 // 3, e0 % 3, e1 // 3, e1 % 3
    a0, b0 = F[t0, k0], F[t0, (k0 + 1) % 3]
    a1, b1 = F[t1, k1], F[t1, (k1 + 1) % 3]
    same = W[t0, k0] == W[t1, k1]
    m_a, m_b = np.where(same, a1, b1), np.where(same, b1, a1)
    cos = lambda u, v: (_unit(N[u]) * _unit(N[v])).sum(-1)
    vertex_jump = (cos(a0, m_a) < 1 - 1e-4) | (cos(b0, m_b) < 1 - 1e-4)
    fn = lambda t: _unit(np.cross(P[F[t, 1]] - P[F[t, 0]], P[F[t, 2]] - P[F[t, 0]]))
    face_jump = np.abs((fn(t0) * fn(t1)).sum(-1)) < 1 - 1e-4
    return np.where(smooth, vertex_jump, face_jump)


def smooth_neighbours(data, creases: bool = True) -> mi.Int32:
    """Int32 per (triangle, edge k from corner k to corner k+1): the triangle
    across that edge where the shading is continuous over it, else -1 (a
    boundary, an edge of more than two faces, a crease where ``creases``).
    An edge is a discontinuity of the image where this is -1 or the two
    faces are turned different ways in the view.  ``creases`` False: for
    images continuous over creases (a depth map).  Cached on the faces,
    parts and positions."""
    F = np.stack([np.asarray(f, dtype=np.int64) for f in data.faces], -1)
    P = np.stack([np.asarray(dr.detach(data.positions[i]), dtype=np.float64) for i in range(3)], -1)
    N = np.stack([np.asarray(dr.detach(data.normals[i]), dtype=np.float64) for i in range(3)], -1)
    part = np.asarray(data.face_part, dtype=np.int64)
    smooth_part = np.asarray(data.part_smooth, dtype=bool)
    key = (mi.variant(), creases, hashlib.sha1(b"".join(x.tobytes() for x in (
        F, part, smooth_part, P.astype(np.float32), N.astype(np.float32)))).hexdigest())
    hit = _NEIGHBOURS.get(key)
    if hit is not None:
        return hit
    T = len(F)
    vpart = np.full(len(P), -1, np.int64)
    vpart[F.ravel()] = np.repeat(part, 3)
    W = _weld(P, vpart)[F]                                  # (T, 3) welded corners
    a, b = W.ravel(), W[:, [1, 2, 0]].ravel()               # edge k: corner k -> k+1
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    ekey = lo * (int(W.max()) + 1 if T else 1) + hi
    _, inv, counts = np.unique(ekey, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    order = np.argsort(inv, kind="stable")
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    nb = np.full(3 * T, -1, np.int64)
    two = np.flatnonzero(counts == 2)
    e0, e1 = order[start[two]], order[start[two] + 1]
    if creases:
        keep = ~_creases(F, P, N, smooth_part[part[e0 // 3]], W, e0, e1)
        e0, e1 = e0[keep], e1[keep]
    nb[e0], nb[e1] = e1 // 3, e0 // 3
    nb[lo == hi] = -1                                        # degenerate edge
    out = mi.Int32(nb.astype(np.int32))
    if len(_NEIGHBOURS) > 64:
        _NEIGHBOURS.clear()
    _NEIGHBOURS[key] = out
    return out


# -- the blend ---------------------------------------------------------------------------

def _corners(data, tri, view, active):
    """View-space corners of triangles ``tri`` (differentiable)."""
    return [view.to_view(dr.gather(mi.Point3f, data.positions, dr.gather(mi.UInt32, f, tri, active), active))
            for f in data.faces]


def _facing(q):
    """Which way a triangle is turned in the view: the sign of the determinant
    of its view-space corners (the eye at the origin; the orthographic warp
    keeps it the sign of the projected area), right where corners lie behind
    the eye, unlike the projected area."""
    q0, q1, q2 = [mi.Vector3f(dr.detach(c)) for c in q]
    return dr.dot(q0, dr.cross(q1, q2)) > 0


def _screen_edge(view, qa, qb):
    """Projected ends (X, Y) of the part of edge qa -> qb in front of the
    view's near plane (differentiable), and whether there is such a part."""
    za, zb = dr.detach(qa[2]), dr.detach(qb[2])
    fa, fb = za > view.near, zb > view.near
    # where the edge meets the near plane (between the two: one end behind)
    s = (view.near - qa[2]) * dr.rcp(dr.select(fa == fb, 1.0, qb[2] - qa[2]))
    clipped = view.screen(qa + s * (qb - qa))
    sa, sb = view.screen(qa), view.screen(qb)
    end = lambda front, e: (dr.select(front, e[0], clipped[0]), dr.select(front, e[1], clipped[1]))
    return end(fa, sa), end(fb, sb), fa | fb


def _screen_edges(view, q):
    return [_screen_edge(view, q[k], q[(k + 1) % 3]) for k in range(3)]


# Faces walked across smooth edges from the occluder's sample towards the
# other one: near a silhouette, faces foreshortened to slivers cover no
# sample, and the edge that jumps lies on one of them.
WALK = 12


class _Segment:
    """The segment between the centres of a pair of samples, from the
    occluder's sample (``a_occ``: sample A, left or top) to the other."""

    def __init__(self, horizontal, gx, gy, a_occ):
        self.horizontal = horizontal
        self.c_across = mi.Float(gy if horizontal else gx) + 0.5
        self.c_a = mi.Float(gx if horizontal else gy) + 0.5      # centre of A along the segment
        self.a_occ = a_occ

    def crossing(self, e0, e1, valid=True):
        """(t from the occluder's sample, differentiable; whether the edge
        e0 -> e1 (if ``valid``) crosses the segment's line; whether it runs
        more across the segment than along it, so that this pass counts it)."""
        h = self.horizontal
        p0, p1 = (e0[0], e1[0]) if h else (e0[1], e1[1])
        q0, q1 = (e0[1], e1[1]) if h else (e0[0], e1[0])
        dq = q1 - q0
        dq_d, dp_d = dr.detach(dq), dr.detach(p1 - p0)
        crosses = valid & ((dr.detach(q0) - self.c_across) * (dr.detach(q1) - self.c_across) < 0)
        steep = dr.abs(dq_d) >= dr.abs(dp_d) if h else dr.abs(dq_d) > dr.abs(dp_d)
        x = p0 + (self.c_across - q0) * (p1 - p0) * dr.rcp(dr.select(crosses, dq, 1.0))
        t = dr.select(self.a_occ, x - self.c_a, (self.c_a + 1.0) - x)
        return t, crosses, steep


def _edge_crossing(data, occ, seg, view, nb_table):
    """(t, found): where the segment leaves the occluder ``occ`` through an
    edge the image jumps across (boundary, crease, or the silhouette between
    a face turned towards the view and one turned away), walking across
    smooth edges into the neighbouring faces up to WALK times.  The walk
    runs off the AD graph; only ``t`` of the edge found is differentiated
    (a small graph: the backward pass of the walk's selects and gathers
    compiled for tens of seconds).  Edges are clipped to the view's near
    plane: a face that reaches behind the eye keeps the silhouettes of its
    part in front (without the clipping a face with a corner behind the eye
    had none: measured 41 % of a box's gradient missing)."""
    n = dr.width(occ)
    with dr.suspend_grad():
        cur = mi.UInt32(occ)
        alive = occ != rasterize.NO_TRIANGLE
        q = _corners(data, cur, view, alive)
        E, face = _screen_edges(view, q), _facing(q)
        t_prev = dr.full(mi.Float, -1.0, n)
        found = dr.zeros(mi.Bool, n)
        hit_tri, hit_k = dr.zeros(mi.UInt32, n), dr.zeros(mi.UInt32, n)
        for _ in range(WALK):
            # the exit: the crossing farthest along the segment
            t_exit, k_exit = dr.full(mi.Float, -1.0, n), dr.zeros(mi.UInt32, n)
            steep_exit = dr.zeros(mi.Bool, n)
            for k in range(3):
                tk, crosses, steep = seg.crossing(*E[k])
                better = alive & crosses & (tk > t_prev) & (tk > t_exit)
                t_exit = dr.select(better, tk, t_exit)
                k_exit = dr.select(better, k, k_exit)
                steep_exit = dr.select(better, steep, steep_exit)
            alive &= steep_exit & (t_exit >= 0) & (t_exit <= 1)
            nb = dr.gather(mi.Int32, nb_table, cur * 3 + k_exit, alive)
            has_nb = alive & (nb >= 0)
            nxt = mi.UInt32(dr.select(has_nb, nb, 0))
            qn = _corners(data, nxt, view, has_nb)
            jump = alive & (~has_nb | (_facing(qn) != face))
            hit_tri = dr.select(jump, cur, hit_tri)
            hit_k = dr.select(jump, k_exit, hit_k)
            found |= jump
            alive &= ~jump
            cur, t_prev = nxt, t_exit
            E = _screen_edges(view, qn)
            dr.eval(cur, alive, t_prev, found, hit_tri, hit_k,
                    *[c for e in E for end in e[:2] for c in end], *[e[2] for e in E])
    # the crossing of the edge found, on the AD graph
    q = _corners(data, hit_tri, view, found)
    qk = lambda j: [dr.select(hit_k == 0, q[j][i], dr.select(hit_k == 1, q[(j + 1) % 3][i], q[(j + 2) % 3][i]))
                    for i in range(3)]
    e0, e1, _ = _screen_edge(view, mi.Point3f(*qk(0)), mi.Point3f(*qk(1)))
    t, _, _ = seg.crossing(e0, e1)
    return dr.select(found, t, 0.0), found


def blend(values, data, target, tri, depth, view, neighbours=None):
    """Edge-blending deltas of per-sample ``values`` (mi.Color3f, or a tuple
    of mi.Float channels) of a view: ``tri`` UInt32 triangle per sample
    (``rasterize.NO_TRIANGLE`` where empty), ``depth`` Float (inf where
    empty), ``view`` the view: ``view.to_view(p)`` world points to view space
    (differentiable; z along the axis, the eye at the origin),
    ``view.screen(q)`` view space to (X, Y) on the sample grid,
    ``view.near`` its near plane's z.  Returns the values to add
    (same type as ``values``)."""
    single = not isinstance(values, tuple)
    chans = [values[i] for i in range(len(values))] if single else list(values)
    out = [dr.zeros(mi.Float, target.size) for _ in chans]
    if data.triangle_count == 0:
        return type(values)(*out) if single else tuple(out)
    nb_table = smooth_neighbours(data) if neighbours is None else neighbours
    Gw, Gh = target.grid_w, target.grid_h
    for horizontal in (True, False):
        n = (Gw - 1) * Gh if horizontal else Gw * (Gh - 1)
        if n <= 0:
            continue
        idx = dr.arange(mi.UInt32, n)
        row_w = Gw - 1 if horizontal else Gw
        gy = idx // row_w
        gx = idx - gy * row_w
        sa = target.sample_index(gx, gy)
        sb = target.sample_index(gx + 1, gy) if horizontal else target.sample_index(gx, gy + 1)
        ta, tb = dr.gather(mi.UInt32, tri, sa), dr.gather(mi.UInt32, tri, sb)
        pick = dr.compress(ta != tb)
        if dr.width(pick) == 0:
            continue
        gx, gy = dr.gather(mi.UInt32, gx, pick), dr.gather(mi.UInt32, gy, pick)
        sa, sb = dr.gather(mi.UInt32, sa, pick), dr.gather(mi.UInt32, sb, pick)
        ta, tb = dr.gather(mi.UInt32, ta, pick), dr.gather(mi.UInt32, tb, pick)
        za, zb = dr.gather(mi.Float, depth, sa), dr.gather(mi.Float, depth, sb)
        a_occ = za < zb                                      # the nearer side holds the occluder
        occ = dr.select(a_occ, ta, tb)
        s_occ, s_oth = dr.select(a_occ, sa, sb), dr.select(a_occ, sb, sa)
        # the pair's segment: along x (horizontal) at the row's centre, or along y
        seg = _Segment(horizontal, gx, gy, a_occ)
        t, found = _edge_crossing(data, occ, seg, view, nb_table)
        for ch, acc in zip(chans, out):
            c_occ, c_oth = dr.gather(mi.Float, ch, s_occ, found), dr.gather(mi.Float, ch, s_oth, found)
            # each sample covers a unit interval: the occluder covers t + 1/2 of the pair
            w_occ = dr.maximum(0.5 - t, 0.0)
            w_oth = dr.maximum(t - 0.5, 0.0)
            dr.scatter_reduce(dr.ReduceOp.Add, acc, (c_oth - c_occ) * w_occ, s_occ, found)
            dr.scatter_reduce(dr.ReduceOp.Add, acc, (c_occ - c_oth) * w_oth, s_oth, found)
    return type(values)(*out) if single else tuple(out)


class CameraView:
    """The frame's own camera as a ``view`` for :func:`blend` (the sample grid
    of ``target``)."""

    def __init__(self, data, target, c):
        self.camera, self.c, self.n = data.camera, c, target.n
        self.near = dr.opaque(mi.Float, data.camera.near)      # a literal would recompile per frame

    def to_view(self, p):
        return self.camera.to_camera(p, self.c)

    def screen(self, q):
        return self.camera.project(q, self.c, scale=self.n)


def apply(data, target, zbuf, color, mode: str = "gradient", c=None):
    """Per-sample ``color`` of the frame with its silhouettes blended
    (see the module docstring for ``mode``)."""
    check(mode)
    if mode == "none" or data.triangle_count == 0:
        return color
    if mode == "gradient" and not dr.grad_enabled(data.positions):
        return color            # nothing to differentiate through the edges
    c = c or data.camera.opaque()
    _, tri, z = rasterize.resolve(zbuf)
    delta = blend(color, data, target, tri, z, CameraView(data, target, c))
    blended = color + delta
    if mode == "image":
        return blended
    return dr.replace_grad(color, blended)
