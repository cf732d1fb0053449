"""Camera matrices (numpy, float64, OpenGL conventions) for the GL reference.

A view-projection ``vp`` maps world points to clip space, ``clip = vp @ [p, 1]``;
NDC x to the right, y up, z in [-1, 1]; the window depth the passes return is
``z_ndc * 0.5 + 0.5`` (glDepthRange(0, 1)). Images come back with row 0 at the
top (the GL rows are flipped on read), so pixel (x, y) of a returned array
is sampled at window position (x + 0.5, H - y - 0.5): Mitsuba's film position
((x + 0.5)/W, (y + 0.5)/H) when the matrix comes from :func:`from_mitsuba_sensor`.
"""
from __future__ import annotations

import numpy as np


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """gluPerspective: vertical field of view in degrees, aspect = width / height."""
    f = 1.0 / np.tan(np.radians(fov_y_deg) / 2)
    return np.array([
        [f / aspect, 0, 0, 0],
        [0, f, 0, 0],
        [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
        [0, 0, -1, 0]], dtype=np.float64)


def orthographic(left, right, bottom, top, near, far) -> np.ndarray:
    """glOrtho."""
    return np.array([
        [2 / (right - left), 0, 0, -(right + left) / (right - left)],
        [0, 2 / (top - bottom), 0, -(top + bottom) / (top - bottom)],
        [0, 0, -2 / (far - near), -(far + near) / (far - near)],
        [0, 0, 0, 1]], dtype=np.float64)


def look_at(eye, target, up) -> np.ndarray:
    """gluLookAt: world -> eye space, the eye looking down -z."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def pixel_rays(vp: np.ndarray, width: int, height: int):
    """World-space origin points on the near plane and unit directions of the
    rays through the pixel centres, as (H, W, 3) arrays, row 0 at the top."""
    inv = np.linalg.inv(vp)
    xs = (np.arange(width) + 0.5) / width * 2 - 1
    ys = 1 - (np.arange(height) + 0.5) / height * 2
    x, y = np.meshgrid(xs, ys)

    def unproject(z):
        p = np.stack([x, y, np.full_like(x, z), np.ones_like(x)], -1) @ inv.T
        return p[..., :3] / p[..., 3:]

    a, b = unproject(-1.0), unproject(1.0)
    d = b - a
    return a, d / np.linalg.norm(d, axis=-1, keepdims=True)


def depth_to_distance(depth: np.ndarray, vp: np.ndarray, eye) -> np.ndarray:
    """Distance from ``eye`` to the surface seen at each pixel centre, from the
    window depth a pass returned (``inf`` where depth is 1, the cleared value):
    comparable with a ray-cast distance or ``raster.Frame.depth``."""
    h, w = depth.shape
    inv = np.linalg.inv(vp)
    xs = (np.arange(w) + 0.5) / w * 2 - 1
    ys = 1 - (np.arange(h) + 0.5) / h * 2
    x, y = np.meshgrid(xs, ys)
    p = np.stack([x, y, depth.astype(np.float64) * 2 - 1, np.ones_like(x)], -1) @ inv.T
    p = p[..., :3] / p[..., 3:]
    dist = np.linalg.norm(p - np.asarray(eye, dtype=np.float64), axis=-1)
    return np.where(depth >= 1.0, np.inf, dist)


def from_mitsuba_sensor(sensor, near: float | None = None, far: float | None = None
                        ) -> tuple[np.ndarray, tuple[float, float, float]]:
    """(vp, eye) of a Mitsuba ``perspective`` sensor, so that GL pixel (x, y)
    of the returned images sees what ``sensor.sample_ray`` gives for film
    position ((x + 0.5)/W, (y + 0.5)/H). Needs mitsuba (imported here only).

    Mitsuba's camera space has +x to the left, +y up, +z forward; GL's eye
    space +x right, +y up, -z forward: the view matrix is diag(-1, 1, -1) times
    the inverse of ``to_world``. The projection uses Mitsuba's x_fov, aspect,
    near_clip and far_clip (or ``near`` / ``far``: Mitsuba's defaults 0.01 and
    1e4 leave a 24-bit depth buffer little precision far from the eye)."""
    import mitsuba as mi

    params = mi.traverse(sensor)
    to_world = np.array(params["to_world"].matrix, dtype=np.float64).reshape(4, 4)
    w, h = (int(v) for v in sensor.film().size())
    aspect = w / h
    x_fov = float(np.asarray(params["x_fov"]).ravel()[0])
    near = float(sensor.near_clip()) if near is None else float(near)
    far = float(sensor.far_clip()) if far is None else float(far)
    fov_y = np.degrees(2 * np.arctan(np.tan(np.radians(x_fov) / 2) / aspect))
    for k in ("principal_point_offset_x", "principal_point_offset_y"):
        if k in params and float(np.asarray(params[k]).ravel()[0]) != 0.0:
            raise ValueError(f"benchmarks.gl.from_mitsuba_sensor: {k} must be 0")
    view = np.diag([-1.0, 1.0, -1.0, 1.0]) @ np.linalg.inv(to_world)
    eye = tuple(to_world[:3, 3])
    return perspective(fov_y, aspect, near, far) @ view, eye
