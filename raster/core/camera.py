"""Mitsuba-exact pinhole camera: the view and projection of a ``perspective`` sensor.

Mitsuba maps a film position ``s`` in [0, 1]^2 (relative to the crop window)
to a camera ray through ``sample_to_camera * (s + principal point offset)``,
with ``camera_to_sample = perspective_projection(film size, crop size, crop
offset, x_fov, near, far)`` (sensor.h).  Its integrators use
``s = (x + 0.5 + jitter) / crop size`` for pixel ``x`` of the crop window, so
the ray of pixel centre ``(x, y)`` is the one for ``s = ((x + 0.5)/W, (y + 0.5)/H)``.

This module takes that very matrix from Mitsuba (``mi.perspective_projection``
on the sensor's own parameters) and writes it as

    X = W * (ax * x/z + cx),   Y = H * (ay * y/z + cy)

for a camera-space point (x, y, z) (camera looks along +z), where X, Y are
continuous pixel coordinates of the crop window (pixel (i, j) has its centre
at (i + 0.5, j + 0.5)).  The inverse gives the camera-space direction through
any pixel position, ``D = ((X/W - cx)/ax, (Y/H - cy)/ay, 1)``.  Mitsuba starts
its rays on the near plane (``z = near``) and ends them on the far plane;
the rasterizer clips against the same planes (:mod:`raster.core.clip`).

An ``orthographic`` sensor (``mi.orthographic_projection``: X = W (ax x + cx))
is drawn by the same pinhole rasterizer through the projective map of its
view volume onto a pinhole's (the warp the shadow maps of directional lights
use too):

    (x, y, z) -> (x, y, 1) / (1 - z / F),   F = 2 * far

lines stay lines, x'/z' = x, and z' grows with z, so coverage and the depth
order are the orthographic ones; ``near``/``far`` then hold the warped clip
distances and ``clip_near``/``clip_far`` the sensor's.  Its rays run along
the optical axis from the camera's z = 0 plane, so distances along them are
camera z (Mitsuba's ``si.t`` + near: its rays start on the near plane).

All per-frame numbers enter kernels through ``dr.opaque`` so that moving the
camera does not recompile.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError

SUPPORTED_SENSORS = ("PerspectiveCamera", "OrthographicCamera", "ThinLensCamera")


@dataclass
class Camera:
    """A pinhole camera in Mitsuba's conventions (see the module docstring).

    ============== ==============================================================
    ``width``      crop-window width in pixels (the rendered image's width)
    ``height``     crop-window height in pixels
    ``to_world``   4x4 float64 camera-to-world matrix (rotation + translation)
    ``ax, cx``     X = width * (ax * x/z + cx)
    ``ay, cy``     Y = height * (ay * y/z + cy)
    ``near, far``  clip distances along the camera's z axis (warped when orthographic)
    ``orthographic`` an orthographic sensor (module docstring), drawn through the warp
    ``aperture_radius``, ``focus_distance``  a ``thinlens`` sensor's (:mod:`raster.core.thin_lens`)
    ``clip_near``  clip distances in world units (the sensor's, to_world's scale applied)
    ``rfilter``    the film's reconstruction filter (the resolve weights samples by it)
    ============== ==============================================================
    """
    width: int
    height: int
    to_world: np.ndarray
    ax: float
    ay: float
    cx: float
    cy: float
    near: float
    far: float
    rfilter: object = None     # the film's reconstruction filter (raster.core.reconstruction)
    orthographic: bool = False
    aperture_radius: float = 0.0   # a thin lens (raster.core.thin_lens): drawn as pinhole views
    focus_distance: float = 0.0
    clip_near: float = 0.0
    clip_far: float = 0.0

    @property
    def warp_far(self) -> float:
        """F of the orthographic warp (x, y, 1) / (1 - z/F): beyond every clipped point."""
        return 2.0 * float(self.clip_far)

    # -- construction -----------------------------------------------------
    @classmethod
    def from_sensor(cls, sensor) -> "Camera":
        name = sensor.class_name()
        if name not in SUPPORTED_SENSORS:
            raise ReliefError(
                f"raster: sensor {sensor.id()!r} is a {name}; the rasterizer supports the "
                "'perspective', 'orthographic' and 'thinlens' sensors only")
        params = mi.traverse(sensor)
        film = sensor.film()
        size, crop, offset = film.size(), film.crop_size(), film.crop_offset()
        near, far = float(params["near_clip"]), float(params["far_clip"])
        if name == "OrthographicCamera":
            return cls._orthographic(sensor, params, film, near, far)
        x_fov = float(np.array(params["x_fov"]).ravel()[0])
        ppo = np.zeros(2)
        if "principal_point_offset_x" in params:     # the thin lens has none
            ppo = np.array([float(np.array(params["principal_point_offset_x"]).ravel()[0]),
                            float(np.array(params["principal_point_offset_y"]).ravel()[0])])
        lens = {}
        if name == "ThinLensCamera":
            lens = dict(aperture_radius=float(np.array(params["aperture_radius"]).ravel()[0]),
                        focus_distance=float(np.array(params["focus_distance"]).ravel()[0]))
        m = _projection("perspective_projection", size, crop, offset, x_fov, near, far)
        if not (np.allclose(m[3], [0, 0, 1, 0]) and m[0, 1] == 0 and m[1, 0] == 0
                and m[0, 3] == 0 and m[1, 3] == 0):
            raise ReliefError(f"raster: sensor {sensor.id()!r}: unexpected projection matrix {m.tolist()}")
        # sensor.sample_ray adds size * ppo / crop_size to the film position.
        shift = np.array(size, dtype=np.float64) * ppo / np.array(crop, dtype=np.float64)
        to_world = np.array(params["to_world"].matrix, dtype=np.float64).reshape(4, 4)
        return cls(width=int(crop[0]), height=int(crop[1]), to_world=to_world,
                   ax=float(m[0, 0]), ay=float(m[1, 1]),
                   cx=float(m[0, 2] - shift[0]), cy=float(m[1, 2] - shift[1]),
                   near=near, far=far, rfilter=film.rfilter(), **lens)

    @classmethod
    def _orthographic(cls, sensor, params, film, near, far) -> "Camera":
        size, crop, offset = film.size(), film.crop_size(), film.crop_offset()
        m = _projection("orthographic_projection", size, crop, offset, near, far)
        if not (np.allclose(m[3], [0, 0, 0, 1]) and m[0, 1] == 0 and m[1, 0] == 0
                and m[0, 2] == 0 and m[1, 2] == 0):
            raise ReliefError(f"raster: sensor {sensor.id()!r}: unexpected projection matrix {m.tolist()}")
        to_world = np.array(params["to_world"].matrix, dtype=np.float64).reshape(4, 4)
        # Mitsuba sizes the view by to_world's scale: ray.o = to_world (x, y, near),
        # d = normalize(to_world (0, 0, 1)), maxt = far - near
        scale = np.linalg.norm(to_world[:3, :3], axis=0)
        R = to_world[:3, :3] / scale
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-5):
            raise ReliefError(f"raster: sensor {sensor.id()!r}: an orthographic to_world must be a rotation "
                              f"times a scale, got {to_world.tolist()}")
        to_world = to_world.copy()
        to_world[:3, :3] = R
        near, far = float(near * scale[2]), float(near * scale[2] + far - near)
        F = 2.0 * far
        return cls(width=int(crop[0]), height=int(crop[1]), to_world=to_world,
                   ax=float(m[0, 0] / scale[0]), ay=float(m[1, 1] / scale[1]), cx=float(m[0, 3]),
                   cy=float(m[1, 3]),
                   near=1.0 / (1.0 - near / F), far=1.0 / (1.0 - far / F), rfilter=film.rfilter(),
                   orthographic=True, clip_near=near, clip_far=far)

    def __post_init__(self):
        if not self.orthographic and not self.clip_far:
            self.clip_near, self.clip_far = self.near, self.far

    # -- scalar helpers ---------------------------------------------------
    @property
    def handedness(self) -> float:
        """-1.0 for a mirroring ``to_world`` (Mitsuba accepts look_at(...) @
        scale([-1, 1, 1])): it turns every triangle's winding in camera space."""
        return -1.0 if np.linalg.det(self.to_world[:3, :3]) < 0 else 1.0

    @property
    def origin(self) -> np.ndarray:
        return self.to_world[:3, 3].copy()

    def with_opaque_clip(self) -> "Camera":
        """This camera with ``near`` and ``far`` as opaque Dr.Jit scalars: a light
        view's clip planes follow the scene's bounds, and as literals they
        recompiled the clipper's kernels whenever the geometry moved."""
        return replace(self, near=dr.opaque(mi.Float, float(self.near)),
                       far=dr.opaque(mi.Float, float(self.far)))

    def opaque(self) -> dict:
        """The per-frame constants as opaque Dr.Jit scalars (no recompiles)."""
        r = self.to_world[:3, :3]
        o = self.to_world[:3, 3]
        return {
            "R": [[dr.opaque(mi.Float, float(r[i, j])) for j in range(3)] for i in range(3)],
            "o": [dr.opaque(mi.Float, float(o[i])) for i in range(3)],
            "ax": dr.opaque(mi.Float, self.ax), "ay": dr.opaque(mi.Float, self.ay),
            "cx": dr.opaque(mi.Float, self.cx), "cy": dr.opaque(mi.Float, self.cy),
            # the orthographic warp's 1/F follows the scene's bounds (a directional light's view)
            "inv_F": dr.opaque(mi.Float, 1.0 / self.warp_far) if self.orthographic else None,
            # clip distances as opaque values too: as literals, an animated
            # near_clip recompiled the clippers' kernels every frame
            "near": _opaque(self.near), "far": _opaque(self.far),
        }

    # -- vectorized maps ----------------------------------------------------
    def to_camera(self, p, c=None) -> mi.Point3f:
        """World -> camera space (x, y, z), z along the viewing direction."""
        c = c or self.opaque()
        R, o = c["R"], c["o"]
        d = [p[0] - o[0], p[1] - o[1], p[2] - o[2]]
        # R is orthonormal: world->camera is R^T (p - o).
        q = [R[0][j] * d[0] + R[1][j] * d[1] + R[2][j] * d[2] for j in range(3)]
        if self.orthographic:
            # the orthographic warp (module docstring): (x, y, 1) / (1 - z/F)
            s = dr.rcp(1.0 - q[2] * c["inv_F"])
            return mi.Point3f(q[0] * s, q[1] * s, s)
        return mi.Point3f(*q)

    def ray_distance(self, z, cos_axis):
        """Distance along a camera ray to rasterized depth ``z`` (camera z, or the
        warped z' of an orthographic camera, whose rays are parallel to the axis)."""
        if self.orthographic:
            return self.warp_far * (1.0 - dr.rcp(z))
        return z / cos_axis

    def axis_cosine(self, d, c=None) -> mi.Float:
        """Cosine between world directions ``d`` (unit) and the optical axis:
        camera z over distance along a ray."""
        R = (c or self.opaque())["R"]
        if self.orthographic:
            return dr.full(mi.Float, 1.0, dr.width(d[0]))
        return d[0] * R[0][2] + d[1] * R[1][2] + d[2] * R[2][2]

    def dir_to_world(self, v, c=None) -> mi.Vector3f:
        c = c or self.opaque()
        R = c["R"]
        return mi.Vector3f(*[R[i][0] * v[0] + R[i][1] * v[1] + R[i][2] * v[2] for i in range(3)])

    def project(self, pc, c=None, scale: float = 1.0):
        """Camera-space point -> continuous pixel coordinates (X, Y), times ``scale``
        (the number of samples per pixel along each axis for a supersampled grid)."""
        c = c or self.opaque()
        inv_z = dr.rcp(pc[2])
        sx = (self.width * scale) * (c["ax"] * pc[0] * inv_z + c["cx"])
        sy = (self.height * scale) * (c["ay"] * pc[1] * inv_z + c["cy"])
        return sx, sy

    def camera_direction(self, X, Y, c=None, scale: float = 1.0) -> mi.Vector3f:
        """Camera-space direction (z = 1) through pixel position (X, Y) / ``scale``."""
        c = c or self.opaque()
        sx = X * (1.0 / (self.width * scale))
        sy = Y * (1.0 / (self.height * scale))
        return mi.Vector3f((sx - c["cx"]) / c["ax"], (sy - c["cy"]) / c["ay"], 1.0)

    def ray(self, X, Y, c=None, scale: float = 1.0):
        """World-space eye position and unit direction through pixel position (X, Y)
        (orthographic: the point of the camera's z = 0 plane and the optical axis)."""
        c = c or self.opaque()
        if self.orthographic:
            v = self.camera_direction(X, Y, c, scale)
            o = self.dir_to_world(mi.Vector3f(v[0], v[1], 0.0), c) + mi.Vector3f(*c["o"])
            return mi.Point3f(o), self.dir_to_world(mi.Vector3f(0.0, 0.0, 1.0), c) + dr.zeros(mi.Vector3f, dr.width(X))
        d = dr.normalize(self.dir_to_world(self.camera_direction(X, Y, c, scale), c))
        return mi.Point3f(*c["o"]), d


def _opaque(v):
    """An opaque Dr.Jit scalar of ``v`` (itself if it is one already: a light
    view's :meth:`Camera.with_opaque_clip`)."""
    return v if dr.is_array_v(v) else dr.opaque(mi.Float, float(v))


def _projection(name, size, crop, offset, *values) -> np.ndarray:
    """Mitsuba's ``perspective_projection`` / ``orthographic_projection`` as a
    (4, 4) float64 array, computed by the scalar variant where it is built:
    in a JIT variant the matrix is a kernel with the clip distances and the
    field of view as literals, compiled anew whenever they change."""
    try:
        m = mi.scalar_rgb
    except (AttributeError, ImportError):
        m = mi
    v2 = m.ScalarVector2i
    proj = getattr(m, name)(v2(list(size)), v2(list(crop)), v2(list(offset)), *[float(x) for x in values])
    return np.array(proj.matrix, dtype=np.float64).reshape(4, 4)
