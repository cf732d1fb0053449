"""Thin-lens depth of field by accumulating pinhole views over the aperture
(Haeberli & Akeley 1990, the accumulation buffer's depth of field).

Mitsuba's ``thinlens`` sensor traces, for film position s and aperture sample
u, the ray from the lens point a = aperture_radius · concentric_disk(u)
(z = 0 in camera space) through the point of the focus plane z =
focus_distance that the pinhole ray of s reaches, starting on the near plane.
The view from lens point a is therefore a pinhole at a whose frustum is
sheared (not rotated) so that every pixel still sees the same focus-plane
point: for camera-space q and q' = q − a,

    X / W = ax · q'x / q'z + (cx + ax · ax_a / f),   likewise for Y,

i.e. the same camera translated by a with its principal point moved by
ax · a / f.  Averaging the views over a stratified set of lens points
converges to Mitsuba's image as the set grows.
"""
from __future__ import annotations

from dataclasses import replace

import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError
from mitsuba_plugins.values import square_root


def lens_points(lens_samples: int) -> np.ndarray:
    """(N, 2) points of the unit disk: an n x n grid of cell centres on the
    square mapped by Mitsuba's ``square_to_uniform_disk_concentric``."""
    n = square_root(lens_samples)
    if n < 1:
        raise ReliefError(f"raster: lens_samples: expected a square number >= 1, got {lens_samples!r}")
    g = (np.arange(n) + 0.5) / n
    u, v = np.meshgrid(g, g, indexing="xy")
    d = mi.warp.square_to_uniform_disk_concentric(
        mi.Point2f(u.ravel().astype(np.float32), v.ravel().astype(np.float32)))
    return np.stack([np.array(d[0], np.float64), np.array(d[1], np.float64)], -1)


def pinhole(camera):
    """The view through the lens centre (Mitsuba's ray for aperture sample (0.5, 0.5))."""
    return replace(camera, aperture_radius=0.0)


def views(camera, lens_samples: int) -> list:
    """One sheared pinhole camera per lens point (module docstring), equal weights."""
    f = float(camera.focus_distance)
    R = camera.to_world[:3, :3]
    out = []
    for a in float(camera.aperture_radius) * lens_points(lens_samples):
        M = camera.to_world.copy()
        M[:3, 3] = M[:3, 3] + R[:, 0] * a[0] + R[:, 1] * a[1]
        out.append(replace(camera, to_world=M, aperture_radius=0.0,
                           cx=camera.cx + camera.ax * a[0] / f, cy=camera.cy + camera.ay * a[1] / f))
    return out
