"""Stencil shadow volumes (the lecture's "Shadows with Shadow Volumes" and
"Stenciled Shadow Volumes": depth pass, depth fail, exclusive or).

Construction, per light (a point ``L`` or a direction towards the light):

* **Topology** (:mod:`raster.core.topology`, once per geometry): vertices
  welded by exact position within each part, an edge table with every
  half-edge ``(edge, face, sign)`` (sign +1 when the face runs along the edge
  from its lower to its higher vertex id); the one definition of a *closed*
  part (every edge with exactly two half-edges of opposite sign).
* **Caps**: each face gets a cap coefficient ``sigma``.  Closed parts: 1 for
  faces turned towards the light, 0 otherwise (turned by their outward side:
  a part wound inwards, :func:`raster.core.topology.orientation`, gets -1 on them), minus 1 for every face when the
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

Counting the volumes into the stencil buffer: :mod:`raster.shadows.volume_mask`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError

from ..core import homogeneous as _h
from ..core import rasterize
from ..core.scene import part_mask
from ..core.topology import derived, orientation, topology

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
            raise ReliefError(f"raster.shadows.volume: directional light: zero direction {d.tolist()}")
        return cls("directional", direction=d / n)


# -- volume geometry ----------------------------------------------------------------

def _lights(lights):
    """(kind, mi.Point3f with one entry per light: positions or directions
    towards the light).  A single light goes in as opaque scalars: moving it
    does not recompile."""
    if isinstance(lights, HardLight):
        lights = [lights]
    kinds = {l.kind for l in lights}
    if len(kinds) != 1:
        raise ReliefError("raster.shadows.volume: a batch of lights must be all point or all directional lights")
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
    # A closed part wound inwards (Mitsuba's normals then point inwards) has
    # its caps on the faces whose outward side faces the light, turned round:
    # capping the far faces instead left the part's inside out of its own
    # volume, so its inner sides were lit with the eye inside it.
    o = mi.Int32(1)
    if any(topo.part_closed):
        orient = orientation(data)
        if (orient < 0).any():
            o = dr.gather(mi.Int32, mi.Int32(np.where(orient < 0, -1, 1).astype(np.int32)), part)
    sigma_closed = dr.select(side * mi.Float(o) > 0, 1, 0)
    if kind == "point" and any(topo.part_closed):
        # winding number of each closed part around each light
        nparts = len(data.parts)
        om = _solid_angle(v0 - Lp, v1 - Lp, v2 - Lp)
        slot = (idx // F) * nparts + part if N > 1 else part
        wsum = dr.zeros(mi.Float, nparts * N)
        dr.scatter_reduce(dr.ReduceOp.Add, wsum, om, slot, closed)
        inside = dr.gather(mi.Float, wsum, slot) * mi.Float(o) > 2.0 * math.pi
        sigma_closed -= mi.Int32(inside)
    sigma = dr.select(closed, o * sigma_closed, mi.Int32(sigma_open))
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
    geometry (Doom 3), it is kept in the geometry's cache
    (:func:`raster.core.topology.derived`: new positions or faces, also
    assigned in place, start a fresh one) for the same light positions,
    ``caps`` and ``exclude_parts``."""
    key = _volume_key(lights, caps, exclude_parts)
    cache = derived(data).setdefault("volumes", {})
    hit = cache.pop(key, None)
    if hit is not None:
        cache[key] = hit                     # most recent last
        return hit
    vol = _build(data, lights, caps=caps, exclude_parts=exclude_parts)
    if len(vol) <= VOLUME_CACHE_MAX_TRIANGLES:
        cache[key] = vol
        while len(cache) > VOLUME_CACHE_ENTRIES:
            cache.pop(next(iter(cache)))
    return vol


def _volume_key(lights, caps, exclude_parts):
    lights = [lights] if isinstance(lights, HardLight) else list(lights)
    values = tuple((l.kind, *np.asarray(l.position if l.kind == "point" else l.direction, np.float64).tolist())
                   for l in lights)
    return values, bool(caps), tuple(sorted(set(int(k) for k in exclude_parts)))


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
    ei = rasterize.expand(mi.UInt32(dr.abs(c)))[0]      # edge ids, each |c| times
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



# -- rasterization ----------------------------------------------------------------------

def rasterize_volume(vol: Volume, camera, target, c=None, face_offsets=None):
    """Fragments of the volume triangles (ids index ``vol``; depth from their
    true planes, +inf for back caps).  ``face_offsets``: UInt32 per scene face,
    the depth offsets (ULPs) of the depth pass, applied to the front caps so
    that they stay bit-identical to their faces."""
    c = c or camera.opaque()
    if len(vol) == 0:
        return rasterize.empty_fragments()
    h, planes, offsets = volume_inputs(vol, camera, target, c, face_offsets)
    return _h.rasterize_homogeneous(h, planes, camera, target, c, offsets)


def volume_inputs(vol, camera, target, c, face_offsets=None):
    """Homogeneous camera-space corners, depth planes and depth offsets of ``vol``."""
    h = [list(_h.to_camera_h(camera, p, w, c)) for p, w in ((vol.p0, vol.w0), (vol.p1, vol.w1), (vol.p2, vol.w2))]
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
