"""Checking target images against the sensors they belong to, before any render."""
from __future__ import annotations

import numpy as np

from mitsuba_plugins import ReliefError


def film_shape(sensor) -> tuple[int, int, int]:
    """(H, W, C) of the images ``sensor`` renders."""
    film = sensor.film()
    w, h = film.crop_size()
    return int(h), int(w), int(film.base_channels_count())


def checked_target(target, sensor, who: str, film_of: str = "the sensor's film") -> np.ndarray:
    """``target`` as float32 (H, W, C) matching ``sensor``'s film, or a ReliefError
    starting with ``who`` (e.g. "fit_ior: target") that says what was expected."""
    shape = film_shape(sensor)
    t = np.asarray(target, dtype=np.float32)
    if t.ndim == 2 and shape[2] == 1:
        t = t[..., None]
    if t.shape != shape:
        raise ReliefError(f"{who}: expected an image of shape {shape} ({film_of}: "
                          f"{shape[1]}x{shape[0]}, {shape[2]} channels), got shape {t.shape}")
    bad = ~np.isfinite(t)
    if bad.any():
        raise ReliefError(f"{who}: {int(bad.sum())} values are NaN or inf "
                          f"(first at pixel {tuple(int(k) for k in np.argwhere(bad)[0][:2])})")
    return t
