"""The stencil passes of shadow volumes: step 2 of the lecture's three-pass
frame, a mask per light over the depth buffer (:func:`mask`).

Counting (one two-sided stencil draw each, :mod:`raster.shadows.stencil`; the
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

from dataclasses import dataclass, replace

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError

from ..core import hiz as _hiz
from ..core import homogeneous as _h
from ..core import rasterize
from ..core.rasterize import Target
from ..core.topology import scene_bounds, topology
from . import stencil as _stencil
from .volume import FRONT_CAP, HardLight, _lights, build, rasterize_volume, volume_inputs

METHODS = ("zpass", "zfail", "xor")


def states(method: str, bits: int = 8):
    """The lecture's stencil configuration(s) of ``method`` as
    :class:`raster.shadows.stencil.State` (two-sided: one draw)."""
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
    raise ReliefError(f"raster.shadows.volume: method: expected one of {', '.join(METHODS)}, got {method!r}")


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
    cover are not generated (:mod:`raster.core.hiz`) and volumes behind idle sheets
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
    h, planes, offsets = volume_inputs(vol, cam, target, c, face_offsets)
    complement = False
    if shortcut and method == "zfail":
        complement = not _h.cuts_near_rectangle(h, cam, target, c, _h.clip_planes(cam, target, c)[0], _h.all_finite(h))
    # Only depth-passing fragments count (unless depth fail is drawn literally):
    # the row spans behind the visible samples are dropped (raster.core.hiz, blocks
    # of background only included: the stencil there is unspecified), and the
    # volumes behind idle sheets are clipped away.  (Clipping at the farthest
    # visible depth as well made more, smaller triangles than it saved.)
    counting_passes = shortcut and (method != "zfail" or complement)
    if counting_passes:
        # the counts are sums over depth-passing fragments, straight from a
        # symbolic stream in chunks (raster.core.rasterize.FragmentChunks)
        hiz = hz or _hiz.build(zbuf, target, background=False)
        frags = _h.rasterize_homogeneous(h, planes, cam, target, c, offsets, extra_planes=behind, hiz=hiz,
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
    frags = _h.rasterize_homogeneous(h, planes, cam, target, c, offsets)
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
        passing = ok & (f.depth < rasterize.depth_of(zbuf, f.sample, ok))
        slot = f.sample if N == 1 else f.sample + dr.gather(mi.UInt32, vol.light, f.tri, ok) * size
        dr.scatter_reduce(dr.ReduceOp.Add, count, dr.select(f.front, d_front, d_back), slot, passing,
                          mode=rasterize.BUFFER_REDUCE)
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
    zn = camera.near * (1.0 + 1e-4) + 1e-7          # the volumes' near clip plane (_h.clip_planes)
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
    sheets; the :class:`raster.core.hiz.HiZ` of the buffer; the clip planes behind
    idle sheets) from one kernel over the depth buffer and one reduction each
    (one host sync).

    Idle sheets: planar open parts whose shadow volume holds no visible
    sample, every visible point being on the lights' side of the sheet's
    plane (or on it), so the volume behind it changes no count and is not
    drawn (a floor under its lights).  The HiZ is built without background
    (None where :func:`raster.core.hiz.from_sample_bits` cannot make it).  The clip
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
    # the block maxima of raster.core.hiz come from the same bits (a pass over the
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
