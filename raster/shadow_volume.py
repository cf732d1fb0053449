"""Stencil shadow volumes (the lecture's "Shadows with Shadow Volumes" and
"Stenciled Shadow Volumes": depth pass, depth fail, exclusive or).

Construction, per light (a point ``L`` or a direction towards the light):

* **Topology** (host, once per scene import, :func:`topology`): vertices welded
  by exact position within each part (Mitsuba duplicates vertices along uv /
  normal seams), an edge table with every half-edge ``(edge, face, sign)``
  (sign +1 when the face runs along the edge from its lower to its higher
  vertex id); a part is *closed* when every edge has exactly two half-edges
  of opposite sign.
* **Caps**: each face gets a cap coefficient ``sigma``.  Closed parts: 1 for
  faces turned towards the light, 0 otherwise, minus 1 for every face when the
  light is inside the part (winding number from the faces' solid angles, Van
  Oosterom & Strackee): then the caps are the far faces, turned round.  Open
  or non-manifold parts: +1 towards the light, -1 away from it (every face is
  an occluder, turned to face the light).  A cap with ``sigma = -1`` is the
  face with reversed winding.
* **Silhouette edges**: edge coefficient ``c_e = sum over half-edges of sign *
  sigma(face)``: 0 between two caps of the same orientation, +-1 on the
  lecture's silhouette edges (one face towards the light, one away) and on
  boundary edges, other values on non-manifold edges.  Each edge with
  ``c_e != 0`` is extruded ``|c_e|`` times into a quad ``(b, a, a_inf, b_inf)``
  wound outwards (``a -> b`` the edge as the caps run along it).
* **Extrusion to infinity**: ``a_inf`` is the homogeneous point ``(a - L, 0)``
  (``(-direction, 0)`` for directional lights).  Volume polygons are clipped
  in homogeneous camera coordinates against the near plane and the
  rasterizer's guard band (there is no far plane: GL's infinite projection /
  depth clamp); every clipped or infinite vertex is then replaced by a finite
  point on the same eye ray, which projects identically, and each triangle's
  depth is taken from its true plane: the plane through ``L, a, b`` for side
  quads, the face's own plane for front caps (bit-identical to the scene's
  depth pass), depth +inf for back caps (the face projected to infinity).
  Vertices that are not clipped keep the exact camera coordinates of the depth
  pass, so caps cover exactly the samples their faces cover.
* **Front cap** (the caps) and **back cap** (the caps projected to infinity,
  reversed) close the volume for depth-fail; directional lights need no back
  cap (all infinite vertices coincide).

Counting (one two-sided stencil draw each, :mod:`raster.stencil`; the
lecture's two culled passes give the same counts, see the tests):

========== ==============================================================
``zpass``  front faces INCR_WRAP, back faces DECR_WRAP where the depth test
           (less) passes; side quads only.  Wrong where the camera's near
           plane cuts a volume (the count would have to start at 1).
``zfail``  back faces INCR_WRAP, front faces DECR_WRAP where the depth test
           fails (Carmack's reverse); side quads + front and back caps.
``xor``    INVERT with write mask 1 where the depth test passes (parity);
           side quads only.  Right only where volumes do not overlap.
========== ==============================================================

A visible sample is in shadow where the stencil is not 0.  Counters wrap
modulo 2^bits like GL's 8-bit stencil (``bits``, default 8).

Batches: :func:`build` and :func:`mask` take a list of lights (all point or
all directional) and give every light its own stencil buffer in one pass
(soft shadows accumulate hundreds of light points this way).  Culling: a
planar open part (a floor, a wall) whose volume holds no visible sample, all
of them on the lights' side of its plane, is not drawn; the counts do not
change.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError

from . import clip as _clip
from . import hiz as _hiz
from . import rasterize
from . import stencil as _stencil
from .rasterize import Target
from .scene import part_mask

METHODS = ("zpass", "zfail", "xor")
# Side quads, front caps and back caps in the volume triangle list.
SIDE, FRONT_CAP, BACK_CAP = 0, 1, 2


@dataclass
class HardLight:
    """A point light at ``position`` or a directional light shining along
    ``-direction`` (``direction`` points towards the light); numpy float64 (3,)."""
    kind: str
    position: np.ndarray | None = None
    direction: np.ndarray | None = None

    @classmethod
    def point(cls, p) -> "HardLight":
        return cls("point", position=np.asarray(p, np.float64).reshape(3))

    @classmethod
    def directional(cls, towards_light) -> "HardLight":
        d = np.asarray(towards_light, np.float64).reshape(3)
        n = np.linalg.norm(d)
        if not n > 0:
            raise ReliefError(f"raster.shadow_volume: directional light: zero direction {d.tolist()}")
        return cls("directional", direction=d / n)


# -- topology ---------------------------------------------------------------------

@dataclass
class Topology:
    """Static connectivity of a SceneData's triangles (see the module docstring).

    ============== ================================================================
    ``edge_a/b``   UInt32 vertex ids (welded representatives) of each edge, a < b
    ``he_edge``    UInt32 edge of each half-edge; ``he_face``: its face;
                   ``he_sign``: Int32 +1 if the face runs a -> b, else -1
    ``face_closed`` Bool per face: its part is closed
    ``part_closed`` list of bool per part
    ``part_plane`` per part: (unit normal, offset) numpy when the part is planar
                   (an open sheet: its volume lies behind its plane), else None
    ``edge_count`` number of edges
    ============== ================================================================
    """
    edge_a: mi.UInt32
    edge_b: mi.UInt32
    he_edge: mi.UInt32
    he_face: mi.UInt32
    he_sign: mi.Int32
    face_closed: mi.Bool
    part_closed: list
    edge_count: int
    part_plane: list = None


def topology(data) -> Topology:
    """Edge table of ``data`` (a raster.scene.SceneData), cached on it."""
    cached = data.__dict__.get("_relief_topology")
    if cached is not None:
        return cached
    T = data.triangle_count
    if T == 0:
        z = dr.zeros(mi.UInt32, 0)
        topo = Topology(z, z, z, z, dr.zeros(mi.Int32, 0), dr.zeros(mi.Bool, 0), [], 0)
        data.__dict__["_relief_topology"] = topo
        return topo
    # Static topology: numpy on the host, once.
    P = np.ascontiguousarray(np.stack([np.array(data.positions[i], dtype=np.float32) for i in range(3)], -1))
    faces = np.stack([np.array(f, dtype=np.int64) for f in data.faces], -1)
    fpart = np.array(data.face_part, dtype=np.int64)
    vpart = np.zeros(len(P), np.int64)
    vpart[faces.ravel()] = np.repeat(fpart, 3)
    key = np.concatenate([vpart[:, None].astype(np.uint32), P.view(np.uint32)], 1)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    rep = first[inv.ravel()]
    W = rep[faces]                                              # welded corners (F, 3)
    a = W[:, [0, 1, 2]].ravel()
    b = W[:, [1, 2, 0]].ravel()
    hf = np.repeat(np.arange(T), 3)
    ok = a != b                                                 # drop collapsed edges
    a, b, hf = a[ok], b[ok], hf[ok]
    ekeys, he_edge, sign, edge_ok = edge_table(a, b)
    E = len(ekeys)
    nparts = len(data.parts)
    epart = fpart[hf]
    part_bad = np.zeros(nparts, bool)
    np.logical_or.at(part_bad, epart, ~edge_ok[he_edge])
    part_closed = [(not part_bad[i]) and data.parts[i].triangle_count > 0 for i in range(nparts)]
    part_plane = [_plane_of(P, faces[fpart == i]) if not part_closed[i] else None for i in range(nparts)]
    topo = Topology(
        edge_a=mi.UInt32(ekeys[:, 0].astype(np.uint32)), edge_b=mi.UInt32(ekeys[:, 1].astype(np.uint32)),
        he_edge=mi.UInt32(he_edge.astype(np.uint32)), he_face=mi.UInt32(hf.astype(np.uint32)),
        he_sign=mi.Int32(sign.astype(np.int32)),
        face_closed=mi.Bool(np.array(part_closed, bool)[fpart]),
        part_closed=part_closed, edge_count=E, part_plane=part_plane)
    data.__dict__["_relief_topology"] = topo
    return topo


def edge_table(a, b):
    """Half-edges ``a -> b`` (welded vertex ids, numpy) -> (edge keys (E, 2) with
    lower id first, edge of each half-edge, sign +1 where it runs lower to
    higher, per edge: manifold, i.e. two half-edges of opposite sign)."""
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    sign = np.where(a < b, 1, -1)
    ekeys, he_edge = np.unique(np.stack([lo, hi], 1), axis=0, return_inverse=True)
    he_edge = he_edge.ravel()
    count = np.bincount(he_edge, minlength=len(ekeys))
    ssum = np.bincount(he_edge, weights=sign, minlength=len(ekeys))
    return ekeys, he_edge, sign, (count == 2) & (ssum == 0)


def _plane_of(P, F):
    """(n, d) with n.x = d for every vertex of faces F (relative tolerance 1e-6), or None."""
    if len(F) == 0:
        return None
    V = P[np.unique(F.ravel())].astype(np.float64)
    tri = V[np.searchsorted(np.unique(F.ravel()), F)]
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = cr[np.argmax(np.linalg.norm(cr, axis=1))]
    if not np.linalg.norm(n) > 0:
        return None
    n = n / np.linalg.norm(n)
    d = float(np.dot(V[0], n))
    size = max(float(np.ptp(V, 0).max()), 1e-30)
    if np.abs(V @ n - d).max() > 1e-6 * size:
        return None
    return n, d


# -- volume geometry ----------------------------------------------------------------

def _lights(lights):
    """(kind, mi.Point3f with one entry per light: positions or directions
    towards the light).  A single light goes in as opaque scalars: moving it
    does not recompile."""
    if isinstance(lights, HardLight):
        lights = [lights]
    kinds = {l.kind for l in lights}
    if len(kinds) != 1:
        raise ReliefError("raster.shadow_volume: a batch of lights must be all point or all directional lights")
    kind = kinds.pop()
    V = np.array([l.position if kind == "point" else l.direction for l in lights], np.float64).reshape(-1, 3)
    if len(V) == 1:
        return kind, mi.Point3f(*[dr.opaque(mi.Float, float(x)) for x in V[0]]), 1
    return kind, mi.Point3f(*[mi.Float(V[:, i].astype(np.float32)) for i in range(3)]), len(V)


def _face_corners(data, f=None):
    P = data.positions
    if f is None:
        return tuple(dr.gather(mi.Point3f, P, data.faces[k]) for k in range(3))
    return tuple(dr.gather(mi.Point3f, P, dr.gather(mi.UInt32, data.faces[k], f)) for k in range(3))


def _solid_angle(a, b, c):
    # Van Oosterom & Strackee (1983): tan(omega / 2) = det / (|a||b||c| + (a.b)|c| + (a.c)|b| + (b.c)|a|)
    la, lb, lc = dr.norm(a), dr.norm(b), dr.norm(c)
    det = dr.dot(a, dr.cross(b, c))
    den = la * lb * lc + dr.dot(a, b) * lc + dr.dot(a, c) * lb + dr.dot(b, c) * la
    return 2.0 * dr.atan2(det, den)


def cap_coefficients(data, lights, *, exclude_parts=()):
    """Int32 ``sigma`` per (light, face), index ``light * F + face`` (see the
    module docstring); ``lights``: a HardLight or a list of them."""
    topo = topology(data)
    kind, Lv, N = _lights(lights)
    F = data.triangle_count
    idx = dr.arange(mi.UInt32, F * N)
    f = idx % F if N > 1 else idx
    Lp = dr.gather(mi.Point3f, Lv, idx // F) if N > 1 else Lv
    v0, v1, v2 = _face_corners(data, f if N > 1 else None)
    part = dr.gather(mi.UInt32, data.face_part, f)
    closed = dr.gather(mi.Bool, topo.face_closed, f)
    n = dr.cross(v1 - v0, v2 - v0)
    side = dr.dot(n, Lp - v0) if kind == "point" else dr.dot(n, mi.Vector3f(Lp))
    toward = side > 0
    away = side < 0
    sigma_open = dr.select(toward, 1, dr.select(away, -1, 0))
    sigma_closed = mi.Int32(dr.select(toward, 1, 0))
    if kind == "point" and any(topo.part_closed):
        # winding number of each closed part around each light
        nparts = len(data.parts)
        om = _solid_angle(v0 - Lp, v1 - Lp, v2 - Lp)
        slot = (idx // F) * nparts + part if N > 1 else part
        wsum = dr.zeros(mi.Float, nparts * N)
        dr.scatter_reduce(dr.ReduceOp.Add, wsum, om, slot, closed)
        inside = dr.gather(mi.Float, wsum, slot) > 2.0 * math.pi
        sigma_closed -= mi.Int32(inside)
    sigma = dr.select(closed, sigma_closed, mi.Int32(sigma_open))
    if exclude_parts:
        sigma = dr.select(dr.gather(mi.Bool, part_mask(data, exclude_parts), part), 0, sigma)
    # degenerate faces occlude nothing
    sigma = dr.select(dr.squared_norm(n) > 0, sigma, 0)
    return mi.Int32(sigma)


@dataclass
class Volume:
    """Shadow-volume triangles of one or more lights in world space, homogeneous.

    ``p0, p1, p2``: mi.Point3f corners (a point, or a direction where ``w`` is 0);
    ``w0, w1, w2``: Float 1 (finite) or 0 (at infinity); ``kind``: UInt32
    SIDE / FRONT_CAP / BACK_CAP; ``face``: UInt32 the scene face of a cap
    (the edge's index for side quads); ``plane``: three finite world points
    spanning the triangle's plane (for depth), unused for back caps;
    ``light``: UInt32 index of the triangle's light in the batch.
    """
    p0: mi.Point3f
    p1: mi.Point3f
    p2: mi.Point3f
    w0: mi.Float
    w1: mi.Float
    w2: mi.Float
    kind: mi.UInt32
    face: mi.UInt32
    plane: tuple
    light: mi.UInt32

    def __len__(self):
        return dr.width(self.kind)


def _empty_volume():
    z3, zf, zu = dr.zeros(mi.Point3f, 0), dr.zeros(mi.Float, 0), dr.zeros(mi.UInt32, 0)
    return Volume(z3, z3, z3, zf, zf, zf, zu, zu, (z3, z3, z3), zu)


# Volumes kept per SceneData (least recently used first out), and the largest one kept.
VOLUME_CACHE_ENTRIES = 4
VOLUME_CACHE_MAX_TRIANGLES = 1 << 19


def build(data, lights, *, caps: bool = True, exclude_parts=()) -> Volume:
    """The shadow volumes of every occluder of ``data`` for ``lights`` (a
    HardLight or a list of them, all point or all directional): side quads (two
    triangles each) and, with ``caps``, front and back caps.

    A volume depends on the geometry and the lights only, not on the camera:
    like a game engine's precomputed volumes of static lights and static
    geometry (Doom 3), it is kept on ``data`` for the same light positions,
    ``caps`` and ``exclude_parts``, as long as ``data.positions`` and
    ``data.faces`` are the same Dr.Jit variables (assigning new ones, also in
    place, builds anew)."""
    key, pins = _volume_key(data, lights, caps, exclude_parts)
    cache = data.__dict__.setdefault("_relief_volumes", {})
    hit = cache.pop(key, None)
    if hit is not None:
        cache[key] = hit                     # most recent last
        return hit[1]
    vol = _build(data, lights, caps=caps, exclude_parts=exclude_parts)
    if len(vol) <= VOLUME_CACHE_MAX_TRIANGLES:
        # the pinned arrays keep their variable ids from being reused
        cache[key] = (pins, vol)
        while len(cache) > VOLUME_CACHE_ENTRIES:
            cache.pop(next(iter(cache)))
    return vol


def _volume_key(data, lights, caps, exclude_parts):
    lights = [lights] if isinstance(lights, HardLight) else list(lights)
    values = tuple((l.kind, *np.asarray(l.position if l.kind == "point" else l.direction, np.float64).tolist())
                   for l in lights)
    arrays = (*[data.positions[i] for i in range(3)], *data.faces)
    ids = tuple(a.index for a in arrays)
    pins = tuple(type(a)(a) for a in arrays)
    return (values, bool(caps), tuple(sorted(set(int(k) for k in exclude_parts))), ids), pins


def _build(data, lights, *, caps: bool = True, exclude_parts=()) -> Volume:
    topo = topology(data)
    if data.triangle_count == 0 or topo.edge_count == 0:
        return _empty_volume()
    P = data.positions
    kind, Lv, N = _lights(lights)
    point = kind == "point"
    F, E, Hn = data.triangle_count, topo.edge_count, dr.width(topo.he_edge)
    sigma = cap_coefficients(data, lights, exclude_parts=exclude_parts)
    # silhouette: edge coefficients per (light, edge)
    c = dr.zeros(mi.Int32, E * N)
    if N > 1:
        hi = dr.arange(mi.UInt32, Hn * N)
        h, hl = hi % Hn, hi // Hn
        contrib = dr.gather(mi.Int32, topo.he_sign, h) * \
            dr.gather(mi.Int32, sigma, hl * F + dr.gather(mi.UInt32, topo.he_face, h))
        dr.scatter_reduce(dr.ReduceOp.Add, c, contrib, hl * E + dr.gather(mi.UInt32, topo.he_edge, h), contrib != 0)
    else:
        contrib = topo.he_sign * dr.gather(mi.Int32, sigma, topo.he_face)
        dr.scatter_reduce(dr.ReduceOp.Add, c, contrib, topo.he_edge, contrib != 0)
    dr.eval(c)
    ei = rasterize._expand(mi.UInt32(dr.abs(c)))[0]      # edge ids, each |c| times
    parts = []
    if dr.width(ei):
        e, el = (ei % E, ei // E) if N > 1 else (ei, dr.zeros(mi.UInt32, dr.width(ei)))
        Le = dr.gather(mi.Point3f, Lv, el) if N > 1 else Lv
        ce = dr.gather(mi.Int32, c, ei)
        ea = dr.gather(mi.Point3f, P, dr.gather(mi.UInt32, topo.edge_a, e))
        eb = dr.gather(mi.Point3f, P, dr.gather(mi.UInt32, topo.edge_b, e))
        pos = ce > 0
        a = dr.select(pos, ea, eb)
        b = dr.select(pos, eb, ea)
        if point:
            a_inf, b_inf = mi.Point3f(a - Le), mi.Point3f(b - Le)
            third = mi.Point3f(Le) + dr.zeros(mi.Point3f, dr.width(e))
        else:
            a_inf = b_inf = mi.Point3f(-mi.Vector3f(Le)) + dr.zeros(mi.Point3f, dr.width(e))
            third = mi.Point3f(a + mi.Vector3f(Le) * dr.maximum(dr.norm(b - a), 1e-3))
        one = dr.full(mi.Float, 1.0, dr.width(e))
        zero = dr.zeros(mi.Float, dr.width(e))
        # (b, a, a_inf) and (b, a_inf, b_inf): outward for a -> b along the caps
        parts.append(dict(p0=b, p1=a, p2=a_inf, w0=one, w1=one, w2=zero, kind=SIDE, face=e,
                          plane=(b, a, third), light=el))
        if point:
            parts.append(dict(p0=b, p1=a_inf, p2=b_inf, w0=one, w1=zero, w2=zero, kind=SIDE, face=e,
                              plane=(b, a, third), light=el))
    if caps:
        fi = dr.compress(sigma != 0)
        if dr.width(fi):
            f, fl = (fi % F, fi // F) if N > 1 else (fi, dr.zeros(mi.UInt32, dr.width(fi)))
            Lf = dr.gather(mi.Point3f, Lv, fl) if N > 1 else Lv
            sg = dr.gather(mi.Int32, sigma, fi)
            v = _face_corners(data, f)
            fwd = sg > 0
            q1 = dr.select(fwd, v[1], v[2])
            q2 = dr.select(fwd, v[2], v[1])
            nf = dr.width(f)
            onef, zerof = dr.full(mi.Float, 1.0, nf), dr.zeros(mi.Float, nf)
            # the face's own plane, corners in the depth pass's order: identical depths
            parts.append(dict(p0=v[0], p1=q1, p2=q2, w0=onef, w1=onef, w2=onef, kind=FRONT_CAP, face=f,
                              plane=(v[0], v[1], v[2]), light=fl))
            if point:
                inf = [mi.Point3f(x - Lf) for x in (v[0], q2, q1)]
                parts.append(dict(p0=inf[0], p1=inf[1], p2=inf[2], w0=zerof, w1=zerof, w2=zerof,
                                  kind=BACK_CAP, face=f, plane=(v[0], v[1], v[2]), light=fl))
    if not parts:
        return _empty_volume()
    cat1 = lambda xs: xs[0] if len(xs) == 1 else dr.concat(xs)
    pt = lambda k: mi.Point3f(*[cat1([p[k][i] for p in parts]) for i in range(3)])
    vol = Volume(p0=pt("p0"), p1=pt("p1"), p2=pt("p2"),
                 w0=cat1([p["w0"] for p in parts]), w1=cat1([p["w1"] for p in parts]),
                 w2=cat1([p["w2"] for p in parts]),
                 kind=cat1([dr.full(mi.UInt32, p["kind"], dr.width(p["w0"])) for p in parts]),
                 face=cat1([mi.UInt32(p["face"]) for p in parts]),
                 plane=tuple(mi.Point3f(*[cat1([p["plane"][j][i] for p in parts]) for i in range(3)])
                             for j in range(3)),
                 light=cat1([mi.UInt32(p["light"]) for p in parts]))
    dr.eval(vol.p0, vol.p1, vol.p2, vol.w0, vol.w1, vol.w2, vol.kind, vol.face, *vol.plane, vol.light)
    return vol


# -- homogeneous clipping and rasterization -------------------------------------------

def _to_camera_h(camera, p, w, c):
    """World (p, w) -> camera-space (x, y, z, w): points translate, directions don't."""
    R, o = c["R"], c["o"]
    d = [p[i] - o[i] * w for i in range(3)]
    cam = [R[0][j] * d[0] + R[1][j] * d[1] + R[2][j] * d[2] for j in range(3)]
    return cam[0], cam[1], cam[2], w


def _clip_planes(camera, target, c):
    """Near plane and guard band as (a, b, c, d) on homogeneous camera (x, y, z, w),
    a little inside the rasterizer's own (raster.clip.planes), so that every
    clipped triangle passes its clipper untouched; no far plane: volumes reach
    infinity."""
    near = camera.near * (1.0 + 1e-4) + 1e-7
    return [(0.0, 0.0, 1.0, -near)] + _clip.border_planes(target.grid_w, target.grid_h, _clip.GUARD - 64, c)


def _finite(h):
    """Bool per triangle: every homogeneous coordinate of its corners ``h`` is finite."""
    ok = mi.Bool(True)
    for v in h:
        for x in v:
            ok &= dr.isfinite(x)
    return ok


def _hdist(pl, v):
    a, b, cz, d = pl
    out = v[2] * cz
    if not (isinstance(d, float) and d == 0.0):
        out = out + v[3] * d
    if not (isinstance(a, float) and a == 0.0):
        out = out + v[0] * a
    if not (isinstance(b, float) and b == 0.0):
        out = out + v[1] * b
    return out


def _hclip_plane(v0, v1, v2, tri, pl, keep=None):
    """Triangles (homogeneous corners) clipped to the half space ``pl`` >= 0:
    0, 1 or 2 triangles each (``keep`` False: none), ids carried in ``tri``
    (:func:`raster.clip.clip_to_plane`)."""
    return _clip.clip_to_plane(v0, v1, v2, tri, [_hdist(pl, v) for v in (v0, v1, v2)], keep)


def _cuts_near_rectangle(h, camera, target, c, near, finite):
    """Does some triangle's intersection with the near plane cross the part of
    it the sample grid sees (one sample of margin)?  Liang-Barsky on the
    segment where each triangle meets the plane, in sample coordinates."""
    d = [_hdist(near, v) for v in h]
    pts, got = [], []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        cross = ((d[i] < 0) != (d[j] < 0)) & finite
        t = d[i] / (d[i] - d[j])
        q = [dr.fma(h[j][k] - h[i][k], t, h[i][k]) for k in range(4)]
        # on the near plane z = near w: x / z = x / (near w)
        inv = dr.rcp(q[2])
        X = target.grid_w * (c["ax"] * q[0] * inv + c["cx"])
        Y = target.grid_h * (c["ay"] * q[1] * inv + c["cy"])
        pts.append((X, Y))
        got.append(cross)
    # the two crossing edges' points (a triangle crosses on two edges or none)
    first = [dr.select(got[0], pts[0][k], pts[1][k]) for k in range(2)]
    second = [dr.select(got[2], pts[2][k], pts[1][k]) for k in range(2)]
    any_cross = got[0] | got[1] | got[2]
    x0, y0 = first
    dx, dy = second[0] - x0, second[1] - y0
    lo_t, hi_t = mi.Float(0.0), mi.Float(1.0)
    ok = any_cross & dr.isfinite(x0) & dr.isfinite(y0) & dr.isfinite(dx) & dr.isfinite(dy)
    for pk, qk in ((-dx, x0 + 1.0), (dx, target.grid_w + 1.0 - x0),
                   (-dy, y0 + 1.0), (dy, target.grid_h + 1.0 - y0)):
        r = qk / pk
        ok &= ~((pk == 0) & (qk < 0))
        lo_t = dr.select(pk < 0, dr.maximum(lo_t, r), lo_t)
        hi_t = dr.select(pk > 0, dr.minimum(hi_t, r), hi_t)
    ok &= lo_t <= hi_t
    # a non-finite intersection (a vertex exactly on the plane at infinity): be safe
    unsure = any_cross & ~(dr.isfinite(x0) & dr.isfinite(y0) & dr.isfinite(dx) & dr.isfinite(dy))
    return bool(dr.any(ok | unsure)[0])


def _proxy(v, zq):
    """A finite camera-space point on the eye ray of homogeneous v (z > 0)."""
    s = zq / v[2]
    return mi.Point3f(v[0] * s, v[1] * s, dr.full(mi.Float, zq, dr.width(s)))


def rasterize_volume(vol: Volume, camera, target, c=None, face_offsets=None):
    """Fragments of the volume triangles (ids index ``vol``; depth from their
    true planes, +inf for back caps).  ``face_offsets``: UInt32 per scene face,
    the depth offsets (ULPs) of the depth pass, applied to the front caps so
    that they stay bit-identical to their faces."""
    c = c or camera.opaque()
    if len(vol) == 0:
        return rasterize._empty()
    h, planes, offsets = _volume_inputs(vol, camera, target, c, face_offsets)
    return rasterize_homogeneous(h, planes, camera, target, c, offsets)


def _volume_inputs(vol, camera, target, c, face_offsets=None):
    """Homogeneous camera-space corners, depth planes and depth offsets of ``vol``."""
    h = [list(_to_camera_h(camera, p, w, c)) for p, w in ((vol.p0, vol.w0), (vol.p1, vol.w1), (vol.p2, vol.w2))]
    # depth planes from the true (finite) planes; back caps at infinity
    pc = [camera.to_camera(q, c) for q in vol.plane]
    pa, pb, pe = rasterize.depth_planes(pc[0], pc[1], pc[2], camera, target, c)
    at_inf = vol.kind == BACK_CAP
    planes = (dr.select(at_inf, 0.0, pa), dr.select(at_inf, 0.0, pb), dr.select(at_inf, 0.0, pe))
    offsets = None
    if face_offsets is not None:
        cap = vol.kind == FRONT_CAP
        offsets = dr.select(cap, dr.gather(mi.UInt32, face_offsets, vol.face, cap), 0)
    return h, planes, offsets


def rasterize_homogeneous(h, planes, camera, target, c=None, depth_offset=None, extra_planes=(),
                          hiz=None, materialize: bool = True, drop_facing=None, chunk: int = 1):
    """Fragments of triangles with homogeneous camera-space corners ``h`` (three
    lists [x, y, z, w], w = 1 for points, 0 for directions), each with its depth
    plane ``planes`` (:func:`raster.rasterize.depth_planes`) and optional
    ``depth_offset`` (UInt32 ULPs); fragment ids index the input triangles.
    Clipped here against the near plane and the guard band (no far plane), so
    the rasterizer's own clipper finds every triangle inside.
    ``extra_planes``: more (a, b, c, d) half spaces to clip against;
    ``hiz``: see :func:`raster.rasterize.fragments` (for passes that count
    depth-passing fragments only); ``materialize``, ``drop_facing`` (per
    input triangle), ``chunk``: see :func:`raster.rasterize.fragments_clipped`."""
    c = c or camera.opaque()
    n = dr.width(h[0][0])
    if n == 0:
        return rasterize._empty()
    pa, pb, pe = planes
    pls = _clip_planes(camera, target, c) + list(extra_planes)
    finite = _finite(h)
    # Per triangle: dropped (outside some plane, or not finite); per plane, does
    # it straddle it; two more counters: a kept finite corner beyond the
    # rasterizer's far plane (1e30, see _identity_camera), which would need its
    # clipper, and the dropped triangles.  One kernel and one read-back for all.
    drop = ~finite
    hits = dr.zeros(mi.UInt32, len(pls) + 2)
    for j, pl in enumerate(pls):
        d = [_hdist(pl, v) for v in h]
        inside = (d[0] >= 0) & (d[1] >= 0) & (d[2] >= 0)
        outside = (d[0] < 0) & (d[1] < 0) & (d[2] < 0)
        drop |= outside
        dr.scatter_reduce(dr.ReduceOp.Add, hits, mi.UInt32(1), j, ~inside & ~outside & finite)
    far = mi.Bool(False)
    for v in h:
        far |= (v[3] > 0) & ~(v[2] <= _FAR * (1.0 - 1e-6))
    dr.scatter_reduce(dr.ReduceOp.Add, hits, mi.UInt32(1), len(pls), far & ~drop)
    dr.scatter_reduce(dr.ReduceOp.Add, hits, mi.UInt32(1), len(pls) + 1, drop)
    dr.eval(drop, pa, pb, pe)
    counts = hits.numpy()
    counts, n_drop = counts[:-1], int(counts[-1])
    crossed = [pl for pl, k in zip(pls, counts[:-1]) if k > 0]
    tri = dr.arange(mi.UInt32, n)
    if crossed:
        # every triangle through the first crossed plane (the dropped ones yield
        # nothing), the survivors through the next ones
        v = h
        for pl in crossed:
            v0, v1, v2, tri = _hclip_plane(v[0], v[1], v[2], tri, pl, keep=~drop if v is h else None)
            v = [v0, v1, v2]
            if dr.width(tri) == 0:
                return rasterize._empty()
    elif n_drop == 0:
        v = h                                    # every triangle kept whole
    else:
        tri = dr.compress(~drop)
        if dr.width(tri) == 0:
            return rasterize._empty()
        v = [[dr.gather(mi.Float, x, tri) for x in vk] for vk in h]
    zq = max(2.0 * camera.near, 1.0)
    # unclipped finite corners keep the depth pass's exact camera coordinates
    Q = [dr.select(vk[3] == 1.0, mi.Point3f(vk[0], vk[1], vk[2]), _proxy(vk, zq)) for vk in v]
    cam_id = _identity_camera(camera)
    # planes and offsets go by position in the rasterizer's input; fragments report our ids
    planes = tuple(dr.gather(mi.Float, x, tri) for x in (pa, pb, pe))
    offsets = None if depth_offset is None else dr.gather(mi.UInt32, depth_offset, tri)
    facing = None if drop_facing is None else dr.gather(mi.Int32, drop_facing, tri)
    if counts[-1] == 0:
        # every corner is inside the rasterizer's planes (ours lie inside them)
        return rasterize.fragments_clipped(Q[0], Q[1], Q[2], cam_id, target, tri=tri, planes=planes,
                                           depth_offset=offsets, c=cam_id.opaque(), hiz=hiz,
                                           materialize=materialize, drop_facing=facing, chunk=chunk)
    return rasterize.fragments(Q[0], Q[1], Q[2], cam_id, target, tri=tri, planes=planes,
                               depth_offset=offsets, c=cam_id.opaque(), hiz=hiz, drop_facing=facing)


_FAR = 1e30


def _identity_camera(camera):
    # camera space in, no far plane: volumes reach infinity (GL's infinite projection)
    return replace(camera, to_world=np.eye(4), far=_FAR)


# -- the stencil passes ---------------------------------------------------------------

def states(method: str, bits: int = 8):
    """The lecture's stencil configuration(s) of ``method`` as
    :class:`raster.stencil.State` (two-sided: one draw)."""
    common = dict(stencil_test=True, depth_test=True, depth_func="less", depth_write=False,
                  color_write=False, bits=bits)
    if method == "zpass":
        return _stencil.State(front=_stencil.Face(dppass="incr_wrap"),
                              back=_stencil.Face(dppass="decr_wrap"), **common)
    if method == "zfail":
        return _stencil.State(front=_stencil.Face(dpfail="decr_wrap"),
                              back=_stencil.Face(dpfail="incr_wrap"), **common)
    if method == "xor":
        return _stencil.State.both(_stencil.Face(dppass="invert", write_mask=1), **common)
    raise ReliefError(f"raster.shadow_volume: method: expected one of {', '.join(METHODS)}, got {method!r}")


@dataclass
class Mask:
    """Result of :func:`mask`: ``stencil`` UInt32 per sample (light-major for a
    batch: ``light * target.size + sample``), ``shadowed`` Bool (stencil != 0),
    :attr:`fragments` the volumes' fragment count."""
    stencil: mi.UInt32
    shadowed: mi.Bool
    count: object = 0             # the fragment count, or a callable giving it

    @property
    def fragments(self) -> int:
        return self.count() if callable(self.count) else self.count


def mask(data, target, zbuf, lights, method: str = "zfail", *, c=None, exclude_parts=(),
         bits: int = 8, face_offsets=None, shortcut: bool = True) -> Mask:
    """Step 2 of the lecture's three-pass frame: the stencil mask of each light
    (a HardLight or a list of them, one stencil buffer each) over the depth
    buffer ``zbuf`` (UInt64, from the depth pass on ``target``).
    ``exclude_parts``: parts that cast no shadow (an area light's own shape);
    ``face_offsets``: see :func:`rasterize_volume`.

    The stencil equals GL's at every visible sample (where nothing is visible
    it is left unspecified).  With ``shortcut`` (default) the work is cut
    without changing those values: depth fail counts the depth-passing
    fragments instead of the failing ones (:func:`_zfail_by_complement`)
    unless a volume cuts the visible part of the near plane, and where only
    depth-passing fragments count, row spans behind every visible sample they
    cover are not generated (:mod:`raster.hiz`) and volumes behind idle sheets
    are clipped away; ``shortcut=False`` draws the lecture's passes literally."""
    state = states(method, bits)
    c = c or data.camera.opaque()
    cam = data.camera
    N = 1 if isinstance(lights, HardLight) else len(lights)
    size = target.size
    zmax, idle, behind, hz = _depth_bound_and_idle(data, target, zbuf, lights, c)
    if not zmax > 0:
        st = _stencil.clear(size * N)
        return Mask(st, st != 0, 0)
    exclude_parts = tuple(exclude_parts) + tuple(idle)
    vol = build(data, lights, caps=(method == "zfail"), exclude_parts=exclude_parts)
    if len(vol) == 0:
        st = _stencil.clear(size * N)
        return Mask(st, st != 0, 0)
    h, planes, offsets = _volume_inputs(vol, cam, target, c, face_offsets)
    complement = False
    if shortcut and method == "zfail":
        complement = not _cuts_near_rectangle(h, cam, target, c, _clip_planes(cam, target, c)[0], _finite(h))
    # Only depth-passing fragments count (unless depth fail is drawn literally):
    # the row spans behind the visible samples are dropped (raster.hiz, blocks
    # of background only included: the stencil there is unspecified), and the
    # volumes behind idle sheets are clipped away.  (Clipping at the farthest
    # visible depth as well made more, smaller triangles than it saved.)
    counting_passes = shortcut and (method != "zfail" or complement)
    if counting_passes:
        # the counts are sums over depth-passing fragments, straight from a
        # symbolic stream in chunks (raster.rasterize.FragmentChunks)
        hiz = hz or _hiz.build(zbuf, target, background=False)
        frags = rasterize_homogeneous(h, planes, cam, target, c, offsets, extra_planes=behind, hiz=hiz,
                                      materialize=False, chunk=rasterize.CHUNK)
        count = frags.fragment_count if isinstance(frags, rasterize.FragmentChunks) else len(frags)
        wrap = mi.UInt32((1 << bits) - 1 if bits < 32 else 0xFFFFFFFF)
        if complement:
            total = _near_plane_containment(vol, lights, cam, target)
            if total is None:
                total = _corner_crossings(vol, cam, target, N, face_offsets)
            st = _zfail_by_complement(frags, vol, zbuf, total, size, N, wrap)
        elif method == "zpass":
            # front faces INCR_WRAP, back faces DECR_WRAP where the depth test passes
            st = _passing_count(frags, vol, zbuf, size, N, +1, -1) & wrap
        else:
            # INVERT with write mask 1 on either face: the parity of the passing ones
            st = _passing_count(frags, vol, zbuf, size, N, 1, 1) & 1
        dr.eval(st)
        return Mask(st, st != 0, count)
    frags = rasterize_homogeneous(h, planes, cam, target, c, offsets)
    if N > 1 and len(frags):
        # one stencil (and a copy of the depth buffer) per light
        light = dr.gather(mi.UInt32, vol.light, frags.tri)
        frags = rasterize.Fragments(frags.sample + light * size, frags.tri, frags.depth, frags.front)
        zbuf = dr.gather(mi.UInt64, zbuf, dr.arange(mi.UInt32, size * N) % size)
    res = _stencil.draw(frags, state, zbuf, _stencil.clear(size * N))
    return Mask(res.stencil, res.stencil != 0, len(frags))


def _passing_count(frags, vol, zbuf, size, N, front, back):
    """UInt32 per (light, sample): the sum of ``front`` / ``back`` (wrapping)
    over the fragments of ``frags`` (Fragments or FragmentChunks) that pass the
    depth test ``less`` against ``zbuf`` (one buffer for every light)."""
    count = dr.zeros(mi.UInt32, size * N)
    d_front, d_back = mi.UInt32(front & 0xFFFFFFFF), mi.UInt32(back & 0xFFFFFFFF)
    for f, ok in rasterize.stream_parts(frags):
        passing = ok & (f.depth < rasterize.depth_of(zbuf, f.sample))
        slot = f.sample if N == 1 else f.sample + dr.gather(mi.UInt32, vol.light, f.tri) * size
        dr.scatter_reduce(dr.ReduceOp.Add, count, dr.select(f.front, d_front, d_back), slot, passing,
                          mode=rasterize.buffer_reduce_mode(dr.ReduceOp.Add))
    return count


def _corner_crossings(vol, camera, target, N, face_offsets=None):
    """Per light, the signed count (back +1, front -1) of *all* volume polygons
    covering sample 0 of ``target``: one more rasterization, on a 1 x 1 grid
    that is exactly that sample (same camera, scaled)."""
    Wg, Hg = target.grid_w, target.grid_h
    one = replace(camera, width=1, height=1, ax=camera.ax * Wg, cx=camera.cx * Wg,
                  ay=camera.ay * Hg, cy=camera.cy * Hg)
    t1 = Target(1, 1, 1)
    f = rasterize_volume(vol, one, t1, one.opaque(), face_offsets)
    total = dr.zeros(mi.UInt32, N)
    if len(f):
        delta = dr.select(f.front, mi.UInt32(0xFFFFFFFF), mi.UInt32(1))
        dr.scatter_reduce(dr.ReduceOp.Add, total, delta, dr.gather(mi.UInt32, vol.light, f.tri))
    return total


# Grid positions (fractions of the grid) where the near plane's containment is evaluated.
_PROBES = ((0.5, 0.5), (0.13, 0.81), (0.87, 0.19))
_UNSURE = 1e-9


def _near_plane_containment(vol, lights, camera, target):
    """Per light (UInt32), the number of shadow volumes containing the visible
    part of the near plane, analytically, or None where that is not certain.

    The volume of a cap is the set of points whose segment to the light
    crosses it, counted with the cap's orientation towards the light; their
    sum is the closed volume's winding number, which the rasterizer's signed
    crossing count along any eye ray (:func:`_corner_crossings`) equals when no
    volume polygon cuts the visible near plane: the snapped, watertight
    projections of a closed surface cover every sample with the same signed
    count.  Segment / triangle tests (Moller & Trumbore 1997) in float64 at
    the near-plane points of three samples; if they disagree or one is within
    ``_UNSURE`` of an edge, None (the caller rasterizes instead)."""
    if len(vol) == 0:
        return None
    kind, Lv, N = _lights(lights)
    M = np.asarray(camera.to_world, np.float64)
    zn = camera.near * (1.0 + 1e-4) + 1e-7          # the volumes' near clip plane (_clip_planes)
    probes = []
    for fx, fy in _PROBES:
        sx = (np.floor(fx * target.grid_w) + 0.5) / target.grid_w
        sy = (np.floor(fy * target.grid_h) + 0.5) / target.grid_h
        d = np.array([(sx - camera.cx) / camera.ax, (sy - camera.cy) / camera.ay, 1.0]) * zn
        probes.append(M[:3, :3] @ d + M[:3, 3])
    probes = np.array(probes)
    K, n = len(probes), len(vol)
    idx = dr.arange(mi.UInt32, n * K)
    tri, k = idx // K, idx % K
    cap = dr.gather(mi.UInt32, vol.kind, tri) == FRONT_CAP
    g = lambda P: mi.Point3d(dr.gather(mi.Point3f, P, tri, cap))
    a, b, cc = g(vol.p0), g(vol.p1), g(vol.p2)
    p = mi.Point3d(*[dr.gather(mi.Float64, mi.Float64(probes[:, i]), k) for i in range(3)])
    light = dr.gather(mi.UInt32, vol.light, tri, cap)
    L = mi.Vector3d(dr.gather(mi.Point3f, Lv, light) if N > 1 else Lv)
    # point light: the segment p -> L (t in (0, 1)); directional: the ray p + t d (t > 0)
    D = mi.Vector3d(L - p) if kind == "point" else L
    e1, e2 = b - a, cc - a
    q = dr.cross(D, e2)
    det = dr.dot(e1, q)
    inv = dr.rcp(det)
    s_ = p - a
    u = dr.dot(s_, q) * inv
    r = dr.cross(s_, e1)
    v = dr.dot(D, r) * inv
    t = dr.dot(e2, r) * inv
    w = 1.0 - u - v
    t_hi = 1.0 if kind == "point" else dr.inf
    hit = cap & (det != 0) & (u > 0) & (v > 0) & (w > 0) & (t > 0) & (t < t_hi)
    # orientation of the cap towards the light: its normal e1 x e2 against D
    o = dr.select(dr.dot(dr.cross(e1, e2), D) > 0, 1, -1)
    near_edge = lambda x: dr.abs(x) < _UNSURE
    in_span = (u > -_UNSURE) & (v > -_UNSURE) & (w > -_UNSURE) & (t > -_UNSURE) & (t < t_hi + _UNSURE)
    unsure = cap & (det != 0) & in_span & (near_edge(u) | near_edge(v) | near_edge(w) | near_edge(t) |
                                          (near_edge(t - 1.0) if kind == "point" else False))
    unsure |= cap & (det == 0)
    count = dr.zeros(mi.Int32, N * K + 1)
    dr.scatter_reduce(dr.ReduceOp.Add, count, mi.Int32(o), light * K + k, hit)
    dr.scatter_reduce(dr.ReduceOp.Add, count, mi.Int32(1), N * K, unsure)
    c = np.asarray(count)
    if c[-1] != 0:
        return None
    per = c[:-1].reshape(N, K)
    if not (per == per[:, :1]).all():
        return None
    return mi.UInt32(per[:, 0].astype(np.int64).astype(np.uint32))


def _zfail_by_complement(frags, vol, zbuf, total, size, N, wrap):
    """Depth-fail counts from the depth-passing fragments.

    With no volume polygon cutting the visible part of the near plane, every
    sample's ray from the near plane to infinity crosses each closed volume
    surface a whole number of times, and the signed sum over *all* its
    crossings (back +1, front -1) is the number of volumes containing the near
    plane there, the same for every sample (``total``, per light, from
    :func:`_near_plane_containment`, :func:`_corner_crossings`).  Hence sum
    over failing = total - sum over passing, exactly (in wrapping UInt32, then
    masked by ``wrap``, as GL's INCR_WRAP / DECR_WRAP give), and fragments
    that fail need not be drawn."""
    count = _passing_count(frags, vol, zbuf, size, N, -1, +1)
    base = dr.gather(mi.UInt32, total, dr.arange(mi.UInt32, size * N) // size)
    return (base - count) & wrap


def _depth_bound_and_idle(data, target, zbuf, lights, c=None):
    """(farthest visible camera-space z, or 0 when nothing is visible; the idle
    sheets; the :class:`raster.hiz.HiZ` of the buffer; the clip planes behind
    idle sheets) from one kernel over the depth buffer and one reduction each
    (one host sync).

    Idle sheets: planar open parts whose shadow volume holds no visible
    sample, every visible point being on the lights' side of the sheet's
    plane (or on it), so the volume behind it changes no count and is not
    drawn (a floor under its lights).  The HiZ is built without background
    (None where :func:`raster.hiz.from_sample_bits` cannot make it).  The clip
    planes (homogeneous camera space) are those of the idle sheets the eye is
    on the lights' side of: every visible point is on that side too (up to
    ``eps``), so along an eye ray the volume behind the sheet (by more than
    ``2 eps``) lies beyond the visible point and fails the depth test (the
    signed distance is affine along the ray), like the far depth bound."""
    valid, _, z = rasterize.resolve(zbuf)
    # valid depths are positive and finite: their bits order as the floats do,
    # and an integer max reduces faster than a float one
    zbits = dr.select(valid, mi.UInt32(zbuf >> 32), 0)
    topo = topology(data)
    sheets = [k for k, pl in enumerate(topo.part_plane or []) if pl is not None]
    lights = [lights] if isinstance(lights, HardLight) else list(lights)
    cand, flags = [], []
    if sheets:
        from .shadow_map import scene_bounds
        lo, hi = scene_bounds(data)
        eps = 1e-5 * max(float(np.linalg.norm(hi - lo)), 1e-30)
        p = None
        for k in sheets:
            n, off = topo.part_plane[k]
            sides = [np.sign(np.dot(n, l.position) - off) if l.kind == "point" else np.sign(np.dot(n, l.direction))
                     for l in lights]
            if any(sd == 0 for sd in sides) or len(set(sides)) != 1:
                continue
            if p is None:
                X, Y = target.sample_position(dr.arange(mi.UInt32, target.size))
                zv = dr.select(valid, z, 0.0)
                p = True
            sd = float(sides[0])
            # the visible point is o + z R D, D = ((sx - cx) / ax, (sy - cy) / ay, 1) the
            # camera direction through (X, Y) (camera.camera_direction), so its signed
            # distance is k0 + z (alpha X + beta Y + gamma): host constants, opaque
            cam = data.camera
            M = np.asarray(cam.to_world, np.float64)
            m = M[:3, :3].T @ np.asarray(n, np.float64)
            sw, sh = 1.0 / (cam.width * target.n), 1.0 / (cam.height * target.n)
            coef = [sd * m[0] * sw / cam.ax, sd * m[1] * sh / cam.ay,
                    sd * (m[2] - m[0] * cam.cx / cam.ax - m[1] * cam.cy / cam.ay),
                    sd * (float(np.dot(n, M[:3, 3])) - off)]
            al, be, ga, k0 = [dr.opaque(mi.Float, float(x)) for x in coef]
            dist = dr.fma(zv, dr.fma(al, X, dr.fma(be, Y, ga)), k0)
            cand.append((k, n, off, sd))
            flags.append(valid & (dist < -eps))
    # the block maxima of raster.hiz come from the same bits (a pass over the
    # buffer saved), and the farthest depth from them
    hz = _hiz.from_sample_bits(zbits, target)
    dr.eval(zbits if hz is None else hz.zmax, *flags)
    zmax_bits = dr.max(zbits if hz is None else hz.zmax)
    below = [dr.any(f) for f in flags]
    dr.eval(zmax_bits, *below)
    zmax = float(dr.reinterpret_array(mi.Float, zmax_bits)[0])
    idle = [k for (k, *_), b in zip(cand, below) if not bool(b[0])]
    behind = []
    M = data.camera.to_world
    Rn, eye = np.asarray(M[:3, :3], np.float64), np.asarray(M[:3, 3], np.float64)
    for (k, n, off, sd), b in zip(cand, below):
        if bool(b[0]) or not (np.dot(n, eye) - off) * sd > 4 * eps:
            continue
        # sd (n . p - off) + 2 eps >= 0 with p = R x + o w (x camera space)
        a = sd * (Rn.T @ np.asarray(n, np.float64))
        dd = sd * (float(np.dot(n, eye)) - off) + 2 * eps
        behind.append(tuple(dr.opaque(mi.Float, float(x)) for x in (a[0], a[1], a[2], dd)))
    return zmax, idle, behind, hz
