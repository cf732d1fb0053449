"""Object-precision shadows: every face split into lit and shadowed polygons
(Atherton, Weiler & Greenberg 1978, "Polygon shadow generation": shadows by
transformations and clipping; the lit parts are surface-detail polygons of a
view-independent model, from which "illuminated/shadowed areas can be
computed (CAD)").

    model = raster.shadows.shadow_polygons.build(scene, light=k)
    model.lit_area()          # {shape id: (area, lit area)}

Per light (point, spot or directional emitter ``k`` of ``scene.emitters()``):

1. candidate pairs by a grid over the triangles' bounds in the light's view
   (:func:`raster.shadows._polygon_clip.overlapping_boxes`), not all pairs;
2. each caster clipped to each receiver's light volume and projected onto the
   receiver's plane (Dr.Jit and numpy, all pairs at once): its shadow polygon;
3. per receiver, the face minus the union of its shadow polygons (pyclipper:
   Clipper's exact int64 booleans on snap-rounded coordinates): the face's
   unblocked region.  There is no figure cap: any number of shadows overlap.

What counts as lit (:meth:`Model.lit_area`): the part of a face whose front
side (where its normal points, Mitsuba's ``flip_normals`` applied) faces the
light, inside a spot light's cone (``cutoff_angle``, as an equal-area
polygon of ``CONE_SIDES`` sides) and not blocked.  A shape with a
``twosided`` BSDF has two sides, each a surface of its own: its area counts
twice and each side's lit part counts (only one side of a point can face a
light).  Spheres and disks are their tessellation (:mod:`raster.core.scene`).

Tolerances (:mod:`raster.shadows._polygon_clip`): receiver coordinates are integers,
``INT_RANGE`` = 2^29 units over the receiver's size; caster points within
1e-7 of the receiver's size of its plane count as on it (coplanar and
touching faces cast nothing onto each other); pieces below 1e-10 of the
receiver's area are dropped.  Lit areas are exact to about 1e-9 of each
face's area.
"""
from __future__ import annotations

import contextlib
import gc
import math
from dataclasses import dataclass, field

import mitsuba as mi
import numpy as np
import pyclipper

from mitsuba_plugins import ReliefError
from mitsuba_plugins.values import is_integer

from ..core import scene as _scene
from . import _polygon_clip as pc
from ._polygon_booleans import boolean as _boolean, grown as _grown, regions as _regions, ring_area as _ring_area, \
    rings as _rings, union_in_groups as _union_in_groups
from .polygon_mesh import atomic_write, triangulate, write_ply  # noqa: F401 (atomic_write: relief shadows)

CONE_SIDES = 1024          # sides of the polygon standing in for a spot light's cone
UNION_GROUP = 32          # shadows of a receiver with over 4 x this many are unioned in groups first
PAIR_CHUNK = 1 << 18       # receiver/caster pairs clipped per pass (memory bound)


# -- the light -----------------------------------------------------------------------

@dataclass
class LightGeometry:
    """A delta light as the clipper needs it: ``kind`` 'point' (``L`` its
    position) or 'directional' (``L`` the unit direction towards the light);
    a spot's cone as (frame columns x, y, axis; cutoff radians) or None."""
    kind: str
    L: np.ndarray
    cone: tuple | None = None


def light_geometry(emitter, where: str) -> LightGeometry:
    """The :class:`LightGeometry` of a Mitsuba point, spot or directional emitter."""
    name = emitter.class_name()
    params = mi.traverse(emitter)
    if name == "PointLight" and "position" in params:
        return LightGeometry("point", np.array(params["position"], np.float64).reshape(3))
    if name in ("SpotLight", "DirectionalEmitter") and "to_world" in params:
        M = np.array(params["to_world"].matrix, np.float64).reshape(4, 4)
        if name == "DirectionalEmitter":
            d = M[:3, :3] @ np.array([0.0, 0.0, 1.0])       # the direction the light travels
            return LightGeometry("directional", -d / np.linalg.norm(d))
        frame = M[:3, :3] / np.linalg.norm(M[:3, :3], axis=0, keepdims=True)
        cutoff = math.radians(float(np.array(params["cutoff_angle"]).ravel()[0]))
        return LightGeometry("point", M[:3, 3].copy(), (frame, cutoff))
    raise ReliefError(f"raster.shadows.shadow_polygons: {where}: emitter {emitter.id()!r} ({name}) is not a point, "
                      "spot or directional light; object-precision shadows need a delta light")


# -- the scene's faces -----------------------------------------------------------------

@dataclass
class Faces:
    """Every triangle of a scene in float64 world space, with its shape."""
    tri: np.ndarray            # (F, 3, 3)
    shape: np.ndarray          # (F,) index into shape_ids
    flip: np.ndarray           # (F,) bool: its front (where Mitsuba's shading normal points) is against its winding
    two_sided: np.ndarray      # (F,) bool
    shape_ids: list            # per scene shape: its id
    frames: tuple = None       # pc.triangle_frames(tri)
    part: np.ndarray = None    # (F,) raster part
    surface: np.ndarray = None   # (F,) connected surface of the face
    outward: np.ndarray = None   # (F,) +1/-1: orientation of its closed surface, 0: not closed

    @property
    def rings(self) -> np.ndarray:
        """(F, 3, 2) int64 corners of every face in its own integer frame."""
        if "_rings" not in self.__dict__:
            o, u, v = self.frames[:3]
            d = self.tri - o[:, None, :]
            xy = np.stack([np.einsum("fkc,fc->fk", d, u), np.einsum("fkc,fc->fk", d, v)], -1)
            self.__dict__["_rings"] = np.rint(xy * pc.int_scale(self.frames[5])[:, None, None]).astype(np.int64)
        return self.__dict__["_rings"]

    @classmethod
    def from_scene(cls, scene) -> "Faces":
        if isinstance(scene, mi.Scene):
            # the camera plays no part: any sensor will do when the scene has none
            sensor = 0 if scene.sensors() else mi.load_dict({"type": "perspective"})
            data = _scene.load(scene, sensor=sensor)
            ids = [s.id() or f"shape_{k}" for k, s in enumerate(scene.shapes())]
        elif isinstance(scene, _scene.SceneData):
            data = scene
            ids = {}
            for p in data.parts:
                ids.setdefault(p.scene_index, p.shape.id() or f"shape_{p.scene_index}")
            ids = [ids.get(k, f"shape_{k}") for k in range(max(ids, default=-1) + 1)]
        else:
            raise ReliefError(f"raster.shadows.shadow_polygons: expected an mi.Scene or raster SceneData, "
                              f"got {type(scene).__name__}")
        return cls.from_data(data, ids)

    @classmethod
    def from_data(cls, data, ids) -> "Faces":
        if not data.parts:
            z = np.zeros(0, bool)
            e = np.zeros(0, np.int64)
            return cls(np.zeros((0, 3, 3)), e, z, z, ids, pc.triangle_frames(np.zeros((0, 3, 3))), e, e, e)
        P = np.array(data.positions, np.float64).reshape(3, -1).T
        f = np.stack([np.array(x, np.int64) for x in data.faces], -1)
        part = np.array(data.face_part, np.int64)
        tri = P[f]
        scene_index = np.array(data.part_scene_index, np.int64)[part]
        # Mitsuba's normals transform as normals: under a mirroring to_world the
        # winding turns and they do not (rectangles, disks, spheres, cubes), so
        # the front is where the vertex normals point (flat faces: the winding)
        N = np.array(data.normals, np.float64).reshape(3, -1).T[f].sum(1)
        against = np.einsum("fc,fc->f", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), N) < 0
        flip = np.array(data.part_flip, bool)[part] ^ against
        two = np.array(data.part_two_sided, bool)[part]
        surface, outward = pc.closed_components(tri, part)
        return cls(tri, scene_index, flip, two, ids, pc.triangle_frames(tri), part, surface, outward)

    def __len__(self):
        return len(self.tri)


# -- per-light shadow polygons ---------------------------------------------------------

@dataclass
class LightShadows:
    """One light's shadows on every face.

    ``side``: +1/-1 the side of each face's plane the light is on (0: grazing
    or degenerate face: nothing reaches it); ``unblocked[f]``: list of regions
    (outer ring, [hole rings]) of int64 (m, 2) receiver-frame coordinates, the
    part of face f the light reaches (either side), or None for the whole
    face (``unblocked`` itself None where only the pieces were asked for);
    ``pieces``: the raw shadow polygons (3D corners (M, K, 3), corner counts,
    receiver) before the union (the scan-line method's input)."""
    light: LightGeometry
    side: np.ndarray
    receivers: np.ndarray
    unblocked: list
    pieces: tuple


def _face_ring(faces: Faces, f: int, scale: float = None) -> np.ndarray:
    return faces.rings[f]


def casters(faces: Faces, light: LightGeometry, ok, side) -> np.ndarray:
    """Bool per face: it can cast.  Of a closed surface the faces whose
    outward normal faces the light suffice
    (:func:`raster.shadows._polygon_clip.closed_components`), unless the (point)
    light is inside it."""
    outward = faces.outward.copy()
    if light.kind == "point":
        for sfc in np.unique(faces.surface[outward != 0]):
            sel = faces.surface == sfc
            if abs(pc.winding_number(faces.tri[sel], light.L)) > 0.5:
                outward[sel] = 0
    return ok & ((outward == 0) | (side * outward > 0))


def candidate_pairs(faces: Faces, light: LightGeometry, ok: np.ndarray, is_receiver: np.ndarray,
                    is_caster: np.ndarray):
    """(receiver, caster) index pairs whose bounds overlap in the light's view."""
    idx = np.flatnonzero(ok & (is_receiver | is_caster))
    lo, hi = pc.light_bounds(faces.tri[idx], light.kind, light.L)
    i, j = pc.overlapping_boxes(lo, hi)
    i, j = idx[i], idx[j]
    r = np.concatenate([i, j])
    c = np.concatenate([j, i])
    keep = is_receiver[r] & is_caster[c]
    return r[keep], c[keep]


def _light_volumes(faces: Faces, light: LightGeometry, side):
    o, u, v, n, area, size = faces.frames
    return pc.volume_planes(faces.tri, n, size, np.where(side == 0, 1.0, side), light.kind, light.L)


def shadow_pieces(faces: Faces, light: LightGeometry, r, c, side):
    """Shadow polygons of casters ``c`` on receivers ``r``: (3D corners, counts,
    receiver, receiver-plane xy) of the non-empty ones, oriented counter-clockwise."""
    o, u, v, n, area, size = faces.frames
    planes_N, planes_D = _light_volumes(faces, light, side)
    towards = (o, n * side[:, None], u, v)
    outs = []
    for s in range(0, len(r), PAIR_CHUNK):
        rr, cc = r[s:s + PAIR_CHUNK], c[s:s + PAIR_CHUNK]
        kept, Q, xy, a, cnt = pc.clip_to_volumes(faces.tri, rr, cc, planes_N, planes_D, towards, light.kind, light.L)
        rr = rr[kept]
        big = (cnt >= 3) & (np.abs(a) >= pc.SLIVER * area[rr])
        Q, xy, cnt, rr, a = Q[big], xy[big], cnt[big], rr[big], a[big]
        # counter-clockwise everywhere: the nonzero fill then unions them
        neg = a < 0
        if neg.any():
            K = xy.shape[1]
            k = np.arange(K)[None, :]
            rev = np.where(k < cnt[:, None], cnt[:, None] - 1 - k, k)
            rev = np.where(neg[:, None], rev, k)
            xy = np.take_along_axis(xy, rev[..., None], 1)
            Q = np.take_along_axis(Q, rev[..., None], 1)
        outs.append((Q, cnt, rr, xy))
    if not outs:
        K = pc.MAX_VERTS
        return np.zeros((0, K, 3)), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, K, 2))
    return tuple(np.concatenate(x) for x in zip(*outs))


def shadows_of(faces: Faces, light: LightGeometry, receivers="facing", grow: bool = False,
               regions: bool = True) -> LightShadows:
    """The unblocked region of every receiver face: ``receivers`` 'facing'
    (faces whose lit side faces the light: enough for lit areas) or 'all'
    (either side: what a renderer needs); ``grow``: of the face grown by
    ``DECAL_GROW`` (decals for drawing, not areas); ``regions`` False: only
    the shadow pieces (the scan-line method's input), ``unblocked`` None."""
    o, u, v, n, area, size = faces.frames
    ok = area > 0
    side = pc.light_side(o, n, size, light.kind, light.L) * ok
    if receivers == "facing":
        is_recv = (side != 0) & (faces.two_sided | (side * np.where(faces.flip, -1, 1) > 0))
    else:
        is_recv = side != 0
    r, c = candidate_pairs(faces, light, ok, is_recv, casters(faces, light, ok, side))
    Q, cnt, rr, xy = shadow_pieces(faces, light, r, c, side)
    if not regions:
        return LightShadows(light, side, is_recv, None, (Q, cnt, rr))
    order = np.argsort(rr, kind="stable")
    Q, cnt, rr, xy = Q[order], cnt[order], rr[order], xy[order]
    unblocked = [None] * len(faces)
    for f in np.flatnonzero(~is_recv):
        unblocked[f] = []
    with _no_cyclic_gc():
        _unblocked_regions(faces, unblocked, xy, cnt, rr, grow)
    return LightShadows(light, side, is_recv, unblocked, (Q, cnt, rr))


@contextlib.contextmanager
def _no_cyclic_gc():
    """Python's cyclic garbage collector paused: building ~10^5 corner tuples
    and Clipper trees would run it over and over (measured: 15 % of a build);
    nothing is lost, it runs again afterwards."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _unblocked_regions(faces: Faces, unblocked: list, xy, cnt, rr, grow: bool):
    """Per receiver of the (receiver-sorted) pieces: its face (grown with
    ``grow``) minus the union of its pieces, into ``unblocked``."""
    o, u, v, n, area, size = faces.frames
    scale = pc.int_scale(size)
    ixy = np.rint(xy * scale[rr][:, None, None]).astype(np.int64)
    full = np.zeros(len(faces), bool)
    if not grow and len(rr):
        # a receiver inside one piece is in shadow: no boolean work
        full[rr[pc.covering_piece(ixy.astype(np.float64), cnt, rr, faces.rings[rr].astype(np.float64))]] = True
    starts = np.flatnonzero(np.r_[True, rr[1:] != rr[:-1]]) if len(rr) else np.zeros(0, np.int64)
    ends = np.r_[starts[1:], len(rr)]
    recv = rr[starts]
    for f in recv[full[recv]]:
        unblocked[f] = []
    todo = np.flatnonzero(~full[recv])
    # corners of all pieces as one flat list of (x, y) tuples (zipped from two
    # flat conversions: 2x faster than nested lists), sliced per piece
    flat = ixy[np.arange(ixy.shape[1])[None, :] < cnt[:, None]]
    corners = list(zip(flat[:, 0].tolist(), flat[:, 1].tolist()))
    first = np.r_[0, np.cumsum(cnt)].tolist()
    paths = [corners[a:b] for a, b in zip(first[:-1], first[1:])]
    rings = faces.rings[recv[todo]].tolist()
    min_area = (pc.SLIVER * area * scale ** 2)[recv[todo]].tolist()
    for k, s, e, f in zip(range(len(todo)), starts[todo].tolist(), ends[todo].tolist(), recv[todo].tolist()):
        subject = _grown(faces.rings[f], pc.DECAL_GROW * pc.INT_RANGE) if grow else [rings[k]]
        clips = paths[s:e] if e - s <= UNION_GROUP * 4 else \
            _union_in_groups(paths[s:e], _spatial_order(ixy[s:e], cnt[s:e], UNION_GROUP), UNION_GROUP)
        tree = _boolean(subject, clips, pyclipper.CT_DIFFERENCE)
        unblocked[f] = _regions(tree, min_area[k])


def _spatial_order(ixy, cnt, group):
    """Pieces ordered by strips of their centroids' y, then x: groups of
    ``group`` consecutive pieces are neighbours."""
    w = np.arange(ixy.shape[1])[None, :] < cnt[:, None]
    c = (ixy * w[..., None]).sum(1) / cnt[:, None]
    strips = max(1, int(np.sqrt(len(c) / group)))
    lo, span = c[:, 1].min(), max(float(np.ptp(c[:, 1])), 1.0)
    return np.lexsort((c[:, 0], np.minimum((c[:, 1] - lo) / span * strips, strips - 1).astype(np.int64))).tolist()


# -- the model ------------------------------------------------------------------------

@dataclass
class Model:
    """Lit and shadowed polygons of every face for one or several lights (lit:
    by all of them).  ``lit[f]``: regions (outer, [holes]) in face f's integer
    frame (``frames``, ``scale``), or None for the whole face."""
    faces: Faces
    lights: list
    lit: list
    per_light: list = field(default_factory=list)    # LightShadows

    # -- areas ------------------------------------------------------------------
    def face_areas(self) -> tuple[np.ndarray, np.ndarray]:
        """(area, lit area) per face (a two-sided face: both sides)."""
        area = self.faces.frames[4]
        sides = np.where(self.faces.two_sided, 2.0, 1.0)
        scale = pc.int_scale(self.faces.frames[5])
        lit = np.empty(len(area))
        for f, reg in enumerate(self.lit):
            if reg is None:
                lit[f] = area[f]
            else:
                lit[f] = sum(_ring_area(o) + sum(_ring_area(h) for h in hs) for o, hs in reg) / scale[f] ** 2
        return area * sides, np.minimum(lit, area)

    def lit_area(self) -> dict:
        """{shape id: (area, lit area)} (see the module docstring for what counts)."""
        a, l = self.face_areas()
        A = np.bincount(self.faces.shape, a, len(self.faces.shape_ids))
        Ll = np.bincount(self.faces.shape, l, len(self.faces.shape_ids))
        return {sid: (float(A[k]), float(Ll[k])) for k, sid in enumerate(self.faces.shape_ids)}

    # -- meshes -----------------------------------------------------------------
    def lit_regions(self, f: int) -> list:
        if self.lit[f] is None:
            return [(_face_ring(self.faces, f, pc.int_scale(self.faces.frames[5][f])), [])]
        return self.lit[f]

    def shadowed_regions(self, f: int) -> list:
        if self.lit[f] is None:
            return []
        scale = pc.int_scale(self.faces.frames[5][f])
        ring = _face_ring(self.faces, f, scale)
        if not self.lit[f]:
            return [(ring, [])]
        tree = _boolean([ring.tolist()], [r.tolist() for r in _rings(self.lit[f])], pyclipper.CT_DIFFERENCE)
        return _regions(tree, pc.SLIVER * abs(_ring_area(ring)))

    def mesh(self, which: str = "lit"):
        """Triangles of the lit (``which`` 'lit') or shadowed ('shadowed')
        polygons: (vertices (V, 3) float64, faces (T, 3) int64, source face (T,))."""
        get = {"lit": self.lit_regions, "shadowed": self.shadowed_regions}[which]
        return triangulate(self.faces, [get(f) for f in range(len(self.faces))])

    def write_ply(self, path: str):
        """Both meshes as one binary PLY: per face ``lit`` (1/0) and ``source``
        (the scene triangle it lies on); written to a temporary file, then renamed."""
        Vl, Fl, Sl = self.mesh("lit")
        Vs, Fs, Ss = self.mesh("shadowed")
        write_ply(path, np.concatenate([Vl, Vs]), np.concatenate([Fl, Fs + len(Vl)]),
                  np.r_[np.ones(len(Fl), np.uint8), np.zeros(len(Fs), np.uint8)], np.r_[Sl, Ss])


# -- facing and the cone ----------------------------------------------------------------

def _lit_of(faces: Faces, sh: LightShadows) -> list:
    """Unblocked regions restricted to the lit side (front, or any side of a
    two-sided face) and a spot's cone."""
    front_lit = faces.two_sided | (sh.side * np.where(faces.flip, -1, 1) > 0)
    lit = [reg if front_lit[f] and sh.side[f] != 0 else [] for f, reg in enumerate(sh.unblocked)]
    if sh.light.cone is not None:
        lit = _clip_to_cone(faces, sh.light, lit)
    return lit


def cone_planes(light: LightGeometry, sides: int = CONE_SIDES):
    """Normals of the planes through the spot's position of an equal-area
    ``sides``-gon around its cone (inside: normal . (p - L) >= 0)."""
    (frame, cutoff) = light.cone
    x, y, z = frame[:, 0], frame[:, 1], frame[:, 2]
    # equal area: (n/2) R^2 sin(2 pi / n) = pi r^2, r = tan(cutoff)
    R = math.tan(min(cutoff, math.radians(89.9))) * math.sqrt((2 * math.pi / sides) / math.sin(2 * math.pi / sides))
    phi = np.arange(sides) * (2 * math.pi / sides)
    E = z[None] + R * (np.cos(phi)[:, None] * x[None] + np.sin(phi)[:, None] * y[None])
    nrm = np.cross(E, np.roll(E, -1, axis=0))
    return nrm * np.sign(nrm @ z)[:, None]


def _clip_to_cone(faces: Faces, light: LightGeometry, lit: list) -> list:
    if light.cone[1] >= math.pi / 2:
        return lit
    planes = cone_planes(light)
    d = np.einsum("fkc,pc->fpk", faces.tri - light.L, planes)      # (F, planes, 3)
    inside = np.all(d >= 0, axis=(1, 2))
    outside = np.any(np.all(d < 0, axis=2), axis=1)
    o, u, v = faces.frames[:3]
    scale = pc.int_scale(faces.frames[5])
    out = list(lit)
    for f in np.flatnonzero(~inside & ~outside):
        if lit[f] is not None and not lit[f]:
            continue
        P = _cone_section(faces, f, light, planes, d[f])
        if len(P) < 3:
            out[f] = []
            continue
        ring = np.rint(np.stack([(P - o[f]) @ u[f], (P - o[f]) @ v[f]], -1) * scale[f]).astype(np.int64)
        base = [r.tolist() for r in _rings(lit[f])] if lit[f] is not None \
            else [_face_ring(faces, f, scale[f]).tolist()]
        tree = _boolean(base, [ring.tolist()], pyclipper.CT_INTERSECTION)
        out[f] = _regions(tree, pc.SLIVER * faces.frames[4][f] * scale[f] ** 2)
    for f in np.flatnonzero(outside):
        out[f] = []
    return out


def _cone_section(faces: Faces, f: int, light: LightGeometry, planes, d):
    """Corners of the cone polygon's section with face f: where every edge ray
    of the pyramid meets the face's plane ahead of the light (a bounded
    section), that polygon, else the face clipped by the planes that cut it."""
    (frame, cutoff) = light.cone
    n, o = faces.frames[3][f], faces.frames[0][f]
    E = np.cross(np.roll(planes, 1, axis=0), planes)            # edge k between planes k-1 and k
    E *= np.sign(E @ frame[:, 2])[:, None]
    denom = E @ n
    h = (o - light.L) @ n
    t = h / np.where(denom == 0, np.inf, denom)
    if np.all(t > 0) and np.all(np.isfinite(t)):
        return light.L + t[:, None] * E
    P = faces.tri[f]
    for p in np.flatnonzero(np.any(d < 0, axis=1)):
        P = _clip_poly(P, planes[p], float(planes[p] @ light.L))
        if len(P) < 3:
            break
    return P


def _clip_poly(P, nrm, off):
    """One convex polygon (m, 3) clipped to nrm . p >= off."""
    d = P @ nrm - off
    out = []
    for k in range(len(P)):
        a, b, da, db = P[k], P[(k + 1) % len(P)], d[k], d[(k + 1) % len(P)]
        if da >= 0:
            out.append(a)
        if (da >= 0) != (db >= 0):
            out.append(a + (da / (da - db)) * (b - a))
    return np.array(out).reshape(-1, 3)


def _intersect(faces: Faces, a: list, b: list) -> list:
    out = []
    scale = pc.int_scale(faces.frames[5])
    for f, (ra, rb) in enumerate(zip(a, b)):
        if ra is None:
            out.append(rb)
        elif rb is None:
            out.append(ra)
        elif not ra or not rb:
            out.append([])
        else:
            tree = _boolean([r.tolist() for r in _rings(ra)], [r.tolist() for r in _rings(rb)],
                            pyclipper.CT_INTERSECTION)
            out.append(_regions(tree, pc.SLIVER * faces.frames[4][f] * scale[f] ** 2))
    return out


# -- public entry --------------------------------------------------------------------------

def build_for(faces: Faces, light: LightGeometry, receivers: str = "facing") -> Model:
    """:func:`build` for one light given as geometry, on faces read once (e.g.
    a list of sun directions over the same scene)."""
    sh = shadows_of(faces, light, receivers)
    return Model(faces, [light], _lit_of(faces, sh), [sh])


def build(scene, light=0, *, receivers: str = "facing") -> Model:
    """Split every face of ``scene`` (an ``mi.Scene`` or a raster
    :class:`~raster.core.scene.SceneData`) into lit and shadowed polygons for
    emitter ``light`` of ``scene.emitters()`` (an index, or a list of indices:
    lit by all of them).  ``receivers``: 'facing' (default; faces whose lit
    side faces the light) or 'all' (also the unblocked parts of faces seen
    from their other side, for renderers)."""
    if receivers not in ("facing", "all"):
        raise ReliefError(f"raster.shadows.shadow_polygons: receivers: expected 'facing' or 'all', got {receivers!r}")
    faces = Faces.from_scene(scene)
    emitters = list(scene.emitters()) if isinstance(scene, mi.Scene) else [l.emitter for l in scene.lights]
    where = "raster.shadows.shadow_polygons: light"
    if not emitters:
        raise ReliefError(f"{where}: the scene has no emitters")
    ks = [light] if is_integer(light) else list(light) if isinstance(light, (list, tuple, np.ndarray)) else None
    if not ks:
        raise ReliefError(f"{where}: expected an emitter index or a non-empty list of them, got {light!r}")
    per, lit, lit_side = [], None, None
    for k in ks:
        if not is_integer(k) or not 0 <= k < len(emitters):
            raise ReliefError(f"{where}: expected an index into scene.emitters() "
                              f"(0..{len(emitters) - 1}), got {k!r}")
        sh = shadows_of(faces, light_geometry(emitters[k], f"light {k}"), receivers)
        per.append(sh)
        lk = _lit_of(faces, sh)
        if lit is None:
            lit, lit_side = lk, sh.side
        else:
            lit = _intersect(faces, lit, lk)
            # a two-sided face lit on one side by one light and on the other by
            # another has no side that all of them light
            for f in np.flatnonzero(sh.side != lit_side):
                lit[f] = []
    return Model(faces, ks, lit, per)
