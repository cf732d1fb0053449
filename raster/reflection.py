"""Reflection and refraction directions (the lecture's formulas) and the
OpenGL cube-map face selection used for cube-mapped reflections.

Vector conventions (the lecture's figures): ``v``/``i`` point *away* from the
surface (towards the viewer / where the light comes from), ``n`` is a unit
normal.  All functions take and return the active variant's mi.Vector3f /
mi.Float arrays, branch with ``dr.select`` and are differentiable.
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi


def reflect(v, n):
    """Mirror direction R = 2 (N.V) N - V (unit if v and n are)."""
    v, n = mi.Vector3f(v), mi.Vector3f(n)
    return dr.fma(2.0 * dr.dot(n, v), n, -v)


def refract(i, n, eta_i, eta_t):
    """Refracted direction by the lecture's formula
    t = (eta_i/eta_t) (n cos(theta_i) - i) - cos(theta_t) n,
    cos(theta_t) = sqrt(1 - (eta_i/eta_t)^2 (1 - cos^2(theta_i))).

    ``i`` points away from the surface on the side whose index is ``eta_i``
    (floats or mi.Float); ``n`` may face either way (it is flipped to
    ``i``'s side).  Returns ``(t, tir)``: ``t`` is a unit vector on the far
    side, and where total internal reflection happens (``tir`` True, i.e.
    (eta_i/eta_t) sin(theta_i) > 1) it is the mirror direction instead."""
    i, n = mi.Vector3f(i), mi.Vector3f(n)
    cos_i = dr.dot(n, i)
    n = dr.select(cos_i < 0.0, -n, n)
    cos_i = dr.abs(cos_i)
    eta = mi.Float(eta_i) / mi.Float(eta_t)
    sin2_t = eta * eta * dr.maximum(1.0 - cos_i * cos_i, 0.0)
    tir = sin2_t > 1.0
    cos_t = dr.safe_sqrt(1.0 - sin2_t)
    t = dr.fma(eta, dr.fma(n, cos_i, -i), -cos_t * n)
    return dr.select(tir, reflect(i, n), t), tir


# OpenGL 4.6 Table 8.19 (cube map face selection): per face, the major axis
# and the (sc, tc) components as (axis, sign) pairs.
_FACES = (
    # face: (major axis, major sign, (sc axis, sc sign), (tc axis, tc sign))
    (0, +1, (2, -1), (1, -1)),  # +X: sc = -rz, tc = -ry
    (0, -1, (2, +1), (1, -1)),  # -X: sc = +rz, tc = -ry
    (1, +1, (0, +1), (2, +1)),  # +Y: sc = +rx, tc = +rz
    (1, -1, (0, +1), (2, -1)),  # -Y: sc = +rx, tc = -rz
    (2, +1, (0, +1), (1, -1)),  # +Z: sc = +rx, tc = -ry
    (2, -1, (0, -1), (1, -1)),  # -Z: sc = -rx, tc = -ry
)


def cube_face(direction):
    """OpenGL cube-map lookup of ``direction`` (need not be unit):
    ``(face, s, t)`` with face in 0..5 = +X, -X, +Y, -Y, +Z, -Z (the
    component of largest magnitude picks the pair, its sign the face; ties
    go to x, then y) and s = (sc/|ma| + 1)/2, t = (tc/|ma| + 1)/2 in [0, 1]
    per the GL table.  (s, t) index a face image like ``raster.texture``:
    s along columns, t = 0 is row 0 (for the four side faces, the +y edge)."""
    d = mi.Vector3f(direction)
    ax, ay, az = dr.abs(d.x), dr.abs(d.y), dr.abs(d.z)
    use_x = (ax >= ay) & (ax >= az)
    use_y = ~use_x & (ay >= az)
    face = dr.select(use_x, dr.select(d.x >= 0, mi.UInt32(0), mi.UInt32(1)),
                     dr.select(use_y, dr.select(d.y >= 0, mi.UInt32(2), mi.UInt32(3)),
                               dr.select(d.z >= 0, mi.UInt32(4), mi.UInt32(5))))
    ma = dr.select(use_x, ax, dr.select(use_y, ay, az))
    sc, tc = mi.Float(0.0), mi.Float(0.0)
    for k, (_, _, (s_axis, s_sign), (t_axis, t_sign)) in enumerate(_FACES):
        on = face == k
        sc = dr.select(on, s_sign * d[s_axis], sc)
        tc = dr.select(on, t_sign * d[t_axis], tc)
    inv = dr.select(ma > 0.0, dr.rcp(dr.select(ma > 0.0, ma, 1.0)), 0.0)
    return face, dr.fma(sc * inv, 0.5, 0.5), dr.fma(tc * inv, 0.5, 0.5)


def cube_face_axes(face: int):
    """(major, s_axis, t_axis) of one face as mi.ScalarVector3f: the
    direction through the face centre and the directions in which s and t
    grow.  A camera rendering that face looks along ``major`` with image x
    along ``s_axis`` and image rows (downwards) along ``t_axis``, 90 degree
    field of view."""
    axis, sign, (sa, ss), (ta, ts) = _FACES[face]
    unit = lambda k, s: mi.ScalarVector3f(*[float(s) if j == k else 0.0 for j in range(3)])  # noqa
    return unit(axis, sign), unit(sa, ss), unit(ta, ts)


def cube_direction(face, s, t):
    """Unit direction through (s, t) of ``face`` (mi.UInt32 or int): the
    inverse of :func:`cube_face`."""
    face = mi.UInt32(face)
    sc, tc = dr.fma(mi.Float(s), 2.0, -1.0), dr.fma(mi.Float(t), 2.0, -1.0)
    d = mi.Vector3f(0.0)
    for k in range(6):
        major, s_axis, t_axis = cube_face_axes(k)
        dk = mi.Vector3f(major) + sc * mi.Vector3f(s_axis) + tc * mi.Vector3f(t_axis)
        d = dr.select(face == k, dk, d)
    return dr.normalize(d)
