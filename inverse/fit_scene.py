"""Fit poses of lights and shapes to target images through the rasterizer's
visibility gradients (:mod:`raster.core.antialias`, :mod:`raster.shadows.moment_shadow_map`).

``fit_scene(scene, targets, params)`` renders ``raster.render`` for each
target's sensor, takes the mean squared error against the targets and steps
Adam (``mi.ad.Adam``) on a few latent variables that set ``mi.traverse``
parameters, each in one of these ways (``params``: {key: how}):

================== ==================================================================
``"value"``        the parameter's own values (a point light's ``position``, any
                   array parameter)
``"translate"``    a 3-vector offset: of a transform (``to_world``: applied before it)
                   or of every vertex (``vertex_positions``)
``("rotate", axis)`` an angle in degrees about ``axis`` through the centre of the
                   shape's vertices (``vertex_positions``) or the transform's origin
                   (``to_world``)
``("vertex", i)``  a 3-vector offset of vertex ``i`` of ``vertex_positions`` alone
                   (a corner of a caster from its shadow)
================== ==================================================================

Shadows of point, spot, directional and area lights carry gradients with
respect to the light's pose and the casters (Mitsuba's own integrators give
none for a point light's ``position``).  Progress with tqdm, checkpoints (.npz, atomic) every
``checkpoint_every`` steps, resumable.
"""
from __future__ import annotations

import hashlib
import inspect
import math
import time

import drjit as dr
import mitsuba as mi
import numpy as np

import raster
from mitsuba_plugins import ReliefError
from mitsuba_plugins.values import is_integer, is_real, square_root

from .checkpoint import adam_state, load_checkpoint, restore_adam_state, save_checkpoint
from .result import FitResult
from .targets import checked_target


class _Latent:
    """One fitted quantity and how it sets its parameter."""

    def __init__(self, params, key, how):
        if key not in params:
            raise ReliefError(f"fit_scene: params: no parameter {key!r} in mi.traverse(scene) "
                              f"(keys like {', '.join(list(params.keys())[:4])}, ...)")
        self.key = key
        self.base = type(params[key])(params[key])
        is_transform = hasattr(self.base, "matrix")
        self.how = how if isinstance(how, str) else (how[0] if isinstance(how, (tuple, list)) and how else None)
        if self.how == "value":
            self.init = np.array(self.base, dtype=np.float64).ravel()
        elif self.how == "translate" and (is_transform or key.endswith("vertex_positions")):
            self.init = np.zeros(3)
        elif self.how == "rotate" and (is_transform or key.endswith("vertex_positions")) and len(how) == 2:
            axis = np.asarray(how[1], np.float64)
            if axis.shape != (3,) or not np.linalg.norm(axis) > 0:
                raise ReliefError(f"fit_scene: params[{key!r}]: rotate axis: expected 3 numbers, got {how[1]!r}")
            self.axis = axis / np.linalg.norm(axis)
            self.init = np.zeros(1)
            if not is_transform:
                self.centre = np.array(dr.unravel(mi.Point3f, self.base)).mean(1)
        elif self.how == "vertex" and key.endswith("vertex_positions") and len(how) == 2:
            n = dr.width(self.base) // 3
            if not isinstance(how[1], (int, np.integer)) or not 0 <= how[1] < n:
                raise ReliefError(f"fit_scene: params[{key!r}]: vertex: expected an index in [0, {n}), "
                                  f"got {how[1]!r}")
            self.index = int(how[1])
            self.init = np.zeros(3)
        else:
            raise ReliefError(f"fit_scene: params[{key!r}]: expected 'value', 'translate' (to_world, "
                              f"vertex_positions), ('rotate', axis) or ('vertex', i) (vertex_positions), "
                              f"got {how!r}")

    def apply(self, params, x):
        """Set the parameter from the latent ``x`` (mi.Float of len(init))."""
        b = self.base
        comp = lambda i: dr.gather(mi.Float, x, mi.UInt32(i))     # stays on the AD graph
        if self.how == "value":
            params[self.key] = type(b)(*[comp(i) for i in range(len(self.init))]) if dr.depth_v(b) > 1 \
                and dr.width(b) == 1 else type(b)(x)
            return
        if self.how == "translate":
            t = mi.Vector3f(comp(0), comp(1), comp(2))
            if hasattr(b, "matrix"):
                params[self.key] = mi.Transform4f().translate(t) @ b
            else:
                n = dr.width(b) // 3
                params[self.key] = b + dr.ravel(mi.Point3f(t) + dr.zeros(mi.Point3f, n))
            return
        if self.how == "vertex":
            n = dr.width(b) // 3
            t = mi.Vector3f(comp(0), comp(1), comp(2))
            moved = dr.arange(mi.UInt32, n) == self.index
            params[self.key] = b + dr.ravel(dr.select(moved, mi.Point3f(t), mi.Point3f(0.0)))
            return
        R = mi.Transform4f().rotate(mi.Vector3f(*[float(a) for a in self.axis]), comp(0))
        if hasattr(b, "matrix"):
            params[self.key] = b @ R          # about the shape's own origin
        else:
            c = mi.Point3f(*[float(v) for v in self.centre])
            p = dr.unravel(mi.Point3f, b)
            params[self.key] = dr.ravel(R @ (p - c) + c)


def _targets(scene, targets):
    sensors = scene.sensors()
    targets = list(targets) if isinstance(targets, (list, tuple)) else [targets]
    if not 1 <= len(targets) <= len(sensors):
        raise ReliefError(f"fit_scene: targets: expected 1 to {len(sensors)} images (one per sensor), "
                          f"got {len(targets)}")
    return [checked_target(t, sensors[k], f"fit_scene: targets[{k}]")[..., :3] for k, t in enumerate(targets)]


def fit_scene(scene, targets, params: dict, *, iterations: int = 100, lr: float = 0.02, spp: int = 4,
              shadows: str = "map", raster_options: dict | None = None, checkpoint: str | None = None,
              checkpoint_every: int = 0, resume: bool = False, progress: bool = False) -> FitResult:
    """Fit the latent variables of ``params`` (see the module docstring) so
    that ``raster.render`` of each sensor matches ``targets`` (one (H, W, 3)
    image per sensor, in sensor order).

    =================== ================================================================
    ``iterations``      Adam steps (default 100)
    ``lr``              Adam's learning rate, in the units of the latents (default 0.02)
    ``spp``             raster samples per pixel, a square (default 4)
    ``shadows``         raster shadows (default 'map')
    ``raster_options``  further keywords of ``raster.render``
    ``checkpoint``      .npz path, written every ``checkpoint_every`` steps and at the end
    ``resume``          continue from ``checkpoint`` (the same fit, checked by a fingerprint)
    ``progress``        a tqdm bar with the loss
    =================== ================================================================

    Returns a :class:`FitResult`: ``value`` {key: fitted latent (numpy)},
    ``history`` per step (loss, value: the latents concatenated)."""
    if not isinstance(scene, mi.Scene):
        raise ReliefError(f"fit_scene: scene: expected a mitsuba Scene, got {type(scene).__name__}")
    if not isinstance(params, dict) or not params:
        raise ReliefError("fit_scene: params: expected a dict {mi.traverse key: 'value' | 'translate' | "
                          "('rotate', axis) | ('vertex', i)}")
    for name, v, lo in (("iterations", iterations, 1), ("spp", spp, 1), ("checkpoint_every", checkpoint_every, 0)):
        if not is_integer(v) or v < lo:
            raise ReliefError(f"fit_scene: {name}: expected an integer >= {lo}, got {v!r}")
    if not square_root(spp):
        raise ReliefError(f"fit_scene: spp: expected a square (1, 4, 9, ...), got {spp!r}")
    if not (is_real(lr) and math.isfinite(lr) and lr > 0):
        raise ReliefError(f"fit_scene: lr: expected a finite number > 0, got {lr!r}")
    if (checkpoint_every or resume) and not checkpoint:
        raise ReliefError("fit_scene: checkpoint: a checkpoint path is needed for checkpoint_every/resume")
    from raster.shadows.passes import SHADOWS
    if shadows not in SHADOWS:
        raise ReliefError(f"fit_scene: shadows: expected one of {', '.join(SHADOWS)}, got {shadows!r}")
    if raster_options is not None and not isinstance(raster_options, dict):
        raise ReliefError(f"fit_scene: raster_options: expected a dict of raster.render options, got {raster_options!r}")
    taken = set(inspect.signature(raster.render).parameters) - {"scene", "sensor", "spp", "shadows"}
    unknown = sorted(set(raster_options or {}) - taken)
    if unknown:
        raise ReliefError(f"fit_scene: raster_options: {', '.join(map(repr, unknown))} not an option of "
                          f"raster.render (sensor, spp and shadows are fit_scene's own)")
    imgs = _targets(scene, targets)
    tp = mi.traverse(scene)
    latents = [_Latent(tp, k, how) for k, how in params.items()]
    opts = dict(raster_options or {})
    fingerprint = {"kind": "fit_scene", "params": repr(sorted(params.items(), key=lambda kv: kv[0])),
                   "lr": float(lr), "spp": int(spp), "shadows": shadows,
                   "targets": hashlib.sha1(b"".join(np.ascontiguousarray(t).tobytes() for t in imgs)).hexdigest()[:16]}
    opt = mi.ad.Adam(lr=lr)
    for i, lat in enumerate(latents):
        opt[f"x{i}"] = mi.Float(lat.init.astype(np.float32))
    history, step, renders, t_before = [], 0, 0, 0.0
    if resume:
        saved = load_checkpoint(checkpoint)
        if saved.get("fingerprint") != fingerprint:
            raise ReliefError(f"{checkpoint}: checkpoint of another fit ({saved.get('fingerprint')}), "
                              f"not of this one ({fingerprint})")
        if any(f"adam{i}_t" not in saved for i in range(len(latents))):
            raise ReliefError(f"{checkpoint}: checkpoint without the optimiser's state (written by an "
                              "earlier relief): resuming it would not continue the same fit; start afresh")
        for i in range(len(latents)):
            opt[f"x{i}"] = mi.Float(np.asarray(saved[f"x{i}"], np.float32))
            # Adam's step count and moments too: a fresh Adam's first step is lr
            # in every coordinate, which the uninterrupted fit does not take
            restore_adam_state(opt, f"x{i}", saved, prefix=f"adam{i}")
        history, step, renders, t_before = saved["history"], int(saved["step"]), int(saved["renders"]), \
            float(saved["seconds"])
    targets_t = [mi.TensorXf(t) for t in imgs]
    t0 = time.time()

    def current():
        return {lat.key: np.array(opt[f"x{i}"], dtype=np.float64) for i, lat in enumerate(latents)}

    def state():
        s = {f"x{i}": np.array(opt[f"x{i}"]) for i in range(len(latents))}
        for i in range(len(latents)):
            s.update(adam_state(opt, f"x{i}", prefix=f"adam{i}"))
        s.update(step=step, renders=renders, seconds=t_before + time.time() - t0, history=history,
                 fingerprint=fingerprint)
        return s

    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=iterations, initial=step, desc="fit scene", unit="it")
    try:
        while step < iterations:
            for i, lat in enumerate(latents):
                lat.apply(tp, opt[f"x{i}"])
            tp.update()
            loss = 0.0
            for k, target in enumerate(targets_t):
                img = raster.render(scene, sensor=k, spp=spp, shadows=shadows, **opts).color
                loss = loss + dr.mean(dr.square(img - target), axis=None)
                renders += 1
            dr.backward(loss)
            value = np.concatenate([np.array(opt[f"x{i}"], dtype=np.float64) for i in range(len(latents))])
            opt.step()
            step += 1
            history.append({"step": step, "loss": float(np.asarray(dr.detach(loss)).ravel()[0]),
                            "value": value.tolist(), "renders": renders,
                            "seconds": t_before + time.time() - t0})
            if bar is not None:
                bar.set_postfix(loss=f"{history[-1]['loss']:.3e}")
                bar.update(1)
            if checkpoint_every and step % checkpoint_every == 0:
                save_checkpoint(checkpoint, state())
    finally:
        if bar is not None:
            bar.close()
    if checkpoint_every or resume:
        save_checkpoint(checkpoint, state())
    # leave the scene at the fitted values (detached)
    with dr.suspend_grad():
        for i, lat in enumerate(latents):
            lat.apply(tp, mi.Float(dr.detach(opt[f"x{i}"])))
        tp.update()
    return FitResult(value=current(), history=history, renders=renders, seconds=t_before + time.time() - t0,
                     method="adam", converged=False, status="budget", message=f"{step} Adam steps")
