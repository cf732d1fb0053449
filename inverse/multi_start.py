""":func:`inverse.fit_bump` from several starts, keeping the fit whose
training images match the targets best (multi-start local optimisation).

Each fit is scored by mean((I₁ − T)(I₂ − T)) over the training views, two
renders of its final texture with independent seeds: an unbiased estimate of
the squared error of the expected image (E[I] − T)², which the fit's
gradient descends.  The loss the fit reports, mean((I − T)²) of one render,
adds that render's variance, which depends on the texture: with 256-spp
targets at 32² it ranked a fit from a flat start below one from the true map.

Measured on the 18 generated bump-fit scenes (README, "Bump-map fitting"):
the flat start and ``init="search"`` each end better on about half of them,
and keeping the one with the lower training loss (the mean over the last 20
steps) gave a mean held-out gap of 4.2 dB against 5.2 for the flat start
alone, at 3-5 times the renders.

=============== ===================================================================
``starts``      what each fit starts from: ``"current"`` (the scene's texture when
                the call is made), ``"search"`` (:mod:`inverse.bump_search`) or a
                texture array; default ``("current", "search")``
other keywords  passed to every :func:`inverse.fit_bump` call (not ``init``, and no
                ``checkpoint``: the fits would share its file)
=============== ===================================================================
"""
from __future__ import annotations

import numpy as np

from mitsuba_plugins import ReliefError

from .fit_bump import fit_bump
from .result import FitResult


def fit_bump_starts(scene, targets, param, *, starts=("current", "search"), **kwargs) -> FitResult:
    """The :class:`FitResult` of the start whose fit scores best (module
    docstring), with ``renders`` (the two scoring renders per view and start
    included) and ``seconds`` of all the fits; the scene is left with that
    fit's texture.  ``message`` names each start's score."""
    import mitsuba as mi
    for bad in ("init", "checkpoint", "resume"):
        if kwargs.get(bad) is not None and kwargs.get(bad) is not False:
            raise ReliefError(f"fit_bump_starts: {bad}: not accepted (give the starts in 'starts'; "
                              "one checkpoint file cannot hold several fits)")
    if isinstance(starts, str) or len(starts) == 0:
        raise ReliefError(f"fit_bump_starts: starts: expected a non-empty sequence, got {starts!r}")
    params = mi.traverse(scene)
    if param not in params:
        raise ReliefError(f"fit_bump_starts: param {param!r} is not a parameter of the scene")
    current = np.array(params[param])
    runs = []
    for k, start in enumerate(starts):
        params[param] = mi.TensorXf(current)     # every start from the same scene
        params.update()
        if isinstance(start, str) and start == "current":
            init, name = None, "current"
        else:
            init, name = start, start if isinstance(start, str) else f"array {k}"
        r = fit_bump(scene, targets, param, init=init, **kwargs)
        texture = np.array(mi.traverse(scene)[param])
        runs.append((_score(scene, param, targets, texture, kwargs), name, r, texture))
    _, name, best, texture = min(runs, key=lambda run: run[0])
    params[param] = mi.TensorXf(texture)
    params.update()
    best.renders = sum(run[2].renders for run in runs) + 2 * len(targets) * len(runs)
    best.seconds = sum(run[2].seconds for run in runs)
    scores = ", ".join(f"{n} {s:.3e}" for s, n, _, _ in runs)
    best.message = f"{best.message}; kept the start {name!r} (scores: {scores})"
    return best


def _score(scene, param, targets, texture, kwargs) -> float:
    """mean over the views of mean((I₁ − T)(I₂ − T)), two renders of
    ``texture`` by the fit's own renderer, from another seed base than the
    fit's steps (the same two seeds for every start)."""
    from .fit_bump import Objective
    obj = Objective(scene, param, targets, kwargs.get("sensors"), backend=kwargs.get("backend", "mitsuba"),
                    spp=kwargs.get("spp", 0), raster_spp=kwargs.get("raster_spp", 4),
                    seed=int(kwargs.get("seed", 0)) + 7919)
    _, _, first = obj.evaluate(texture, iteration=0, grad=False)
    _, _, second = obj.evaluate(texture, iteration=1, grad=False)
    terms = []
    for a, b, t in zip(first, second, targets):
        t = np.asarray(t, np.float64)
        prod = (np.asarray(a, np.float64) - t) * (np.asarray(b, np.float64) - t)
        terms.append(np.mean(np.where(np.isfinite(prod), prod, 0.0)))
    return float(np.mean(terms))
