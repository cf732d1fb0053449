"""Procedural images for the scenes (no asset files). All return float32
numpy arrays, row 0 at the top, values linear."""
from __future__ import annotations

import numpy as np


def checker(res=64, cells=8, a=(0.8, 0.8, 0.8), b=(0.1, 0.1, 0.1)) -> np.ndarray:
    i, j = np.meshgrid(np.arange(res), np.arange(res), indexing="ij")
    mask = ((i * cells // res) + (j * cells // res)) % 2 == 0
    return np.where(mask[..., None], np.float32(a), np.float32(b)).astype(np.float32)


def weave(res=128, threads=16, warp=(0.55, 0.12, 0.10), weft=(0.75, 0.55, 0.25)) -> np.ndarray:
    """Upholstery-like basket weave: the diffuse detail map of the lecture's table."""
    y, x = (np.mgrid[0:res, 0:res] + 0.5) / res * threads
    over = ((np.floor(x) + np.floor(y)) % 2 == 0)
    # thread profile: bright in the middle of a thread, dark in the gaps
    prof_x = np.sin(np.pi * (x % 1.0)) ** 0.5
    prof_y = np.sin(np.pi * (y % 1.0)) ** 0.5
    shade = np.where(over, prof_y, prof_x)[..., None]
    col = np.where(over[..., None], np.float32(warp), np.float32(weft))
    return (col * (0.35 + 0.65 * shade)).astype(np.float32)


def polish_mask(res=128, center=(0.5, 0.35), radius=0.28, softness=0.08) -> np.ndarray:
    """1 where a doorknob is polished by use, 0 where tarnished (single channel)."""
    y, x = (np.mgrid[0:res, 0:res] + 0.5) / res
    d = np.hypot(x - center[0], (y - center[1]) * 0.6)
    return np.clip((radius - d) / softness + 0.5, 0.0, 1.0).astype(np.float32)


def polish_band(res=128, width=0.18, waviness=0.05, softness=0.03) -> np.ndarray:
    """1 in a band around v = 0.5 (a sphere's equator), 0 elsewhere, with a worn, wavy edge."""
    y, x = (np.mgrid[0:res, 0:res] + 0.5) / res
    edge = width + waviness * np.sin(2 * np.pi * 5 * x) * np.cos(2 * np.pi * 3 * x)
    return np.clip((edge - np.abs(y - 0.5)) / softness + 0.5, 0.0, 1.0).astype(np.float32)


def neon_sign(res=(128, 32), color=(4.0, 0.6, 2.5), stroke=0.09) -> np.ndarray:
    """Emission map of a neon tube bent into a wave: the lecture's light map."""
    w, h = res
    y, x = (np.mgrid[0:h, 0:w] + 0.5)
    xs, ys = x / w, y / h
    curve = 0.5 + 0.3 * np.sin(2 * np.pi * 3 * xs)
    d = np.abs(ys - curve)
    tube = np.exp(-(d / stroke) ** 2)
    img = tube[..., None] * np.float32(color)
    return img.astype(np.float32)


def bumps(res=64, count=5, height=1.0, seed=1) -> np.ndarray:
    """A smooth height field (sum of Gaussian bumps), values in [0, 1]."""
    rng = np.random.default_rng(seed)
    y, x = (np.mgrid[0:res, 0:res] + 0.5) / res
    h = np.zeros((res, res))
    for cx, cy, r in zip(rng.random(count), rng.random(count), 0.06 + 0.08 * rng.random(count)):
        # periodic distance so the map tiles with 'repeat' wrapping
        dx = np.minimum(np.abs(x - cx), 1 - np.abs(x - cx))
        dy = np.minimum(np.abs(y - cy), 1 - np.abs(y - cy))
        h += np.exp(-(dx * dx + dy * dy) / (2 * r * r))
    h = h / h.max() * height
    return h.astype(np.float32)


def sky(res=(128, 64), sun_dir=(0.4, 0.7, 0.3), sun_size=0.08, sun=40.0) -> np.ndarray:
    """A lat-long sky in Mitsuba's envmap convention (u = atan2(d.x, -d.z)/2π,
    v = acos(d.y)/π, +Y up): blue zenith, warm horizon, dark ground, a sun."""
    w, h = res
    v, u = (np.mgrid[0:h, 0:w] + 0.5)
    theta = v / h * np.pi
    phi = u / w * 2 * np.pi
    d = np.stack([np.sin(theta) * np.sin(phi), np.cos(theta), -np.sin(theta) * np.cos(phi)], -1)
    up = d[..., 1:2]
    zen, hor, gnd = np.float32([0.25, 0.45, 1.0]), np.float32([1.0, 0.8, 0.6]), np.float32([0.25, 0.22, 0.2])
    t = np.clip(up, 0, 1) ** 0.5
    img = np.where(up > 0, hor * (1 - t) + zen * t, gnd * np.clip(1 + 2 * up, 0.3, 1))
    s = np.asarray(sun_dir, np.float64)
    s /= np.linalg.norm(s)
    c = d @ s
    img = img + sun * np.exp(-((1 - c) / (sun_size ** 2)))[..., None]
    return img.astype(np.float32)
