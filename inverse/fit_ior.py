"""Fit an index of refraction (the ``eta`` of a relief_dielectric) to a target image.

Every render of the fit uses one fixed seed, for the image and for its
derivative alike, so the objective is a deterministic function of eta and its
derivative is the derivative of that function (up to the discrete lobe
choices, whose effect enters as the dR/R weight). The renders go through
``relief_specular``, which keeps refracted directions attached to eta.

* ``scan`` (default): derivative-free. A coarse scan of the loss over
  ``bounds``, then Brent's method coarse to fine: the loss of the blurred
  pyramid's coarse levels chooses the basin, the plain images' loss refines
  it (:mod:`inverse.bracket_search`); the loss is the decorrelated squared
  error of :mod:`inverse.split_render`. Needed where the derivative says nothing: behind the
  glass a piecewise-constant backdrop (a checkerboard, lettering) moves in
  whole texels, so d image / d eta keeps only the Fresnel term and LM/BFGS
  stop where they start. Costs ``scan`` renders plus the refinement
  (about 17 in all), whatever the start.
* ``lm``: optimistix Levenberg-Marquardt on the residuals image - target,
  Jacobian by Dr.Jit forward mode through :mod:`inverse.jax_bridge`.
* ``bfgs``: optimistix BFGS on the mean squared error, gradient likewise.
* ``adam``: ``mi.ad.Adam`` on the same loss and gradient, the usual baseline.

Each optimistix step is jitted (``eqx.filter_jit`` around ``solver.step``,
the render a ``pure_callback`` inside); the steps are taken one at a time
from a Python loop, so that progress can be shown and checkpoints written.
The solver loop itself is not jitted.

The result's ``status`` says how the fit ended: ``converged`` (the method's
own convergence test), ``stalled`` (it stopped moving, or the minimum lies on
a bound, without its convergence test) or ``budget`` (``max_steps`` ran out).
"""
from __future__ import annotations

import hashlib
import math
import re
import time

import numpy as np

from mitsuba_plugins import ReliefError, attach_scene
from mitsuba_plugins.values import is_integer

from .checkpoint import adam_state, check_checkpoint_args, restore_adam_state, resume_state, save_checkpoint
from .targets import checked_target
from .result import FitResult

METHODS = ("scan", "lm", "bfgs", "adam")
_DEFAULT_STEPS = {"scan": 20, "lm": 20, "bfgs": 30, "adam": 100}
_DEFAULT_XTOL = {"scan": 1e-3, "lm": 1e-4, "bfgs": 1e-4, "adam": 1e-4}
_ETA_RANGE = (0.05, 10.0)      # proposals outside are clipped (an eta <= 0 is no material)


def _validate(scene, target, param, init, method, checkpoint_every, checkpoint, resume):
    import drjit as dr
    import mitsuba as mi
    from .jax_bridge import check_param, param_size
    if method not in METHODS:
        raise ReliefError(f"fit_ior: method {method!r}: expected one of {', '.join(METHODS)}")
    if not isinstance(scene, mi.Scene):
        raise ReliefError(f"fit_ior: scene: expected a mitsuba Scene, got {type(scene).__name__}")
    attach_scene(scene)   # relief_envmap / relief_cubemap: this scene's bounding sphere
    params = mi.traverse(scene)
    check_param(params, param)
    if param_size(params[param]) != 1 or dr.depth_v(params[param]) != 1:
        raise ReliefError(f"fit_ior: parameter {param!r}: expected a single scalar (an eta), "
                          f"got {type(params[param]).__name__} of {param_size(params[param])} values")
    target = checked_target(target, scene.sensors()[0], "fit_ior: target")
    try:
        if isinstance(init, (bool, np.bool_, str)):
            raise TypeError
        init = float(init)
    except (TypeError, ValueError):
        raise ReliefError(f"fit_ior: init: expected a number, got {init!r}") from None
    if not (math.isfinite(init) and init > 0):
        raise ReliefError(f"fit_ior: init: expected an eta > 0, got {init!r}")
    check_checkpoint_args("fit_ior", checkpoint, checkpoint_every, resume)
    return target, init


def _integer(name, v, lo, hi=None):
    if not is_integer(v) or v < lo or (hi is not None and v > hi):
        where = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise ReliefError(f"fit_ior: {name}: expected an integer {where}, got {v!r}")


def _positive(name, v, strict=True):
    try:
        x = float(v)
    except (TypeError, ValueError):
        x = math.nan
    if not (math.isfinite(x) and (x > 0 if strict else x >= 0)):
        raise ReliefError(f"fit_ior: {name}: expected a finite number {'>' if strict else '>='} 0, got {v!r}")


def _validate_numbers(spp, seed, max_steps, rtol, atol, xtol, patience, lr, max_depth):
    """Numeric settings, before anything renders: a bad one would otherwise
    fail after renders (xtol in scipy, lr in Adam) or not at all (max_steps 0)."""
    _integer("spp", 0 if spp is None else spp, 0)
    _integer("seed", seed, 0, 2 ** 32 - 1)    # Mitsuba's UInt32 seed
    if max_steps is not None:
        _integer("max_steps", max_steps, 1)
    _integer("patience", patience, 0)
    if max_depth is not None and not (is_integer(max_depth) and (max_depth >= 1 or max_depth == -1)):
        raise ReliefError(f"fit_ior: max_depth: expected an integer >= 1, -1 (unlimited, as Mitsuba's "
                          f"path) or None (the scene's integrator's), got {max_depth!r}")
    for name, v in (("rtol", rtol), ("atol", atol)):
        _positive(name, v, strict=False)
    if xtol is not None:
        _positive("xtol", xtol)
    _positive("lr", lr)


def _fingerprint(target, param, method, init, seed, spp, extra):
    h = hashlib.sha1(np.ascontiguousarray(target).tobytes()).hexdigest()[:16]
    return {"kind": "fit_ior", "param": param, "method": method, "init": init, "seed": int(seed),
            "spp": int(spp or 0), "target": h, **extra}


def _integrator(scene, integrator, max_depth, method):
    import mitsuba as mi
    from . import specular  # noqa: F401  (declares relief_specular)
    import mitsuba_plugins
    mitsuba_plugins.register()
    if integrator is not None:
        if not isinstance(integrator, mi.Integrator):
            raise ReliefError(f"fit_ior: integrator: expected a Mitsuba integrator (mi.load_dict"
                              f"({{'type': 'path'}})), got {integrator!r}")
        return integrator
    if max_depth is None:
        max_depth = scene_max_depth(scene)
        if max_depth == -1 and method != "scan":
            max_depth = DEFAULT_MAX_DEPTH      # relief_specular needs a finite depth
    if method == "scan":
        # derivative-free: Mitsuba's own path tracer (measured: compiles in a
        # third of relief_specular's time and renders in 0.4x)
        return mi.load_dict({"type": "path", "max_depth": int(max_depth)})
    own = scene.integrator()
    if own is not None and type(own).__name__ == "ReliefSpecular":
        return own
    return mi.load_dict({"type": "relief_specular", "max_depth": int(max_depth)})


DEFAULT_MAX_DEPTH = 6


def scene_max_depth(scene) -> int:
    """The path depth of the scene's own integrator (-1, unlimited, as
    ``path`` and ``volpath`` default to), DEFAULT_MAX_DEPTH for a scene
    without one or an integrator without a depth: a
    target rendered as the scene says is met at its own depth (a sphere
    behind a pane at unlimited depth, fitted at 6, ended 0.16 off)."""
    own = scene.integrator()
    m = None if own is None else re.search(r"max_depth\s*=\s*(-?\d+)", str(own))
    if not m:
        return DEFAULT_MAX_DEPTH
    depth = int(m.group(1))
    return -1 if depth < 0 or depth >= 2 ** 31 else depth     # volpath prints -1 as a UInt32


def fit_ior(scene, target, param, *, init, method="scan", spp=0, seed=0, max_steps=None,
            rtol=1e-3, atol=1e-8, xtol=None, patience=3, lr=0.02, bounds=(1.0, 2.5), scan=9,
            pyramid=1, integrator=None, max_depth=None, checkpoint=None, checkpoint_every=0,
            resume=False, progress=False, on_step=None) -> FitResult:
    """Fit the eta at ``param`` so that the render matches ``target``.

    ===================== ========================================================================
    ``scene``             a loaded Mitsuba scene holding a relief_dielectric
    ``target``            an (H, W, C) array matching the first sensor's film
    ``param``             the ``mi.traverse`` key of that eta (e.g. ``"glass.bsdf.eta"``)
    ``init``              the starting eta (``scan``: one more point of the scan when it lies
                          outside ``bounds``, which then grow to hold it)
    ``method``            ``"scan"`` (default), ``"lm"``, ``"bfgs"`` or ``"adam"``
    ``spp``               samples per pixel of every render (0: the scene's sampler count;
                          ``scan``: four times it, as its renders share one seed and their
                          noise moves the loss's minimum: SCAN_SPP_FACTOR)
    ``seed``              the fixed seed of every render
    ``max_steps``         renders (``scan``) or steps at most (default 20 / 20 / 30 / 100)
    ``rtol``, ``atol``    optimistix's termination tolerances (LM, BFGS)
    ``xtol``              ``scan``: width of the final bracket (default 1e-3); LM/BFGS: they stop,
                          as stalled, once the last ``patience`` values lie within ``xtol``
                          (default 1e-4)
    ``lr``                Adam's learning rate
    ``bounds``            ``scan``: the range of eta scanned (default 1.0 to 2.5)
    ``scan``              ``scan``: points of the coarse scan (default 9)
    ``pyramid``           ``scan``: levels of the blurred image pyramid the final refinement's
                          loss averages over (default 1: the images alone; measured, 4 levels
                          moved the minimum behind lettering by up to 5e-3); the coarse levels
                          (3-12 pixels) always choose the basin first
    ``integrator``        to render with (default: ``path`` for ``scan``, ``relief_specular`` for
                          the others, with ``max_depth``: default the scene's own integrator's
                          depth (-1, unlimited, as ``path`` defaults to; ``scan`` only), 6 where
                          it has none)
    ``checkpoint``        a .npz path, written every ``checkpoint_every`` steps and at the end
    ``resume``            continue from it (the same fit, checked by a fingerprint) to the same
                          result as an uninterrupted run
    ``progress``          show a tqdm bar with the loss; ``on_step(entry)`` after every step
    ===================== ========================================================================

    Returns a :class:`FitResult` whose ``status`` is ``converged``, ``stalled``
    or ``budget`` (see the module docstring). Bad input raises
    :class:`ReliefError` before anything is rendered.
    """
    _validate_numbers(spp, seed, max_steps, rtol, atol, xtol, patience, lr, max_depth)
    spp = int(spp or 0)
    target, init = _validate(scene, target, param, init, method, checkpoint_every, checkpoint, resume)
    if max_depth == -1 and method != "scan" and integrator is None:
        raise ReliefError(f"fit_ior: max_depth: method {method!r} renders with relief_specular, which "
                          "needs a finite depth (>= 1); give one, or use method='scan'")
    bounds, scan, pyramid = _validate_scan(bounds, scan, pyramid, init)
    from .jax_bridge import DrJitRenderer

    steps = int(max_steps if max_steps is not None else _DEFAULT_STEPS[method])
    xtol = float(_DEFAULT_XTOL[method] if xtol is None else xtol)
    extra = {"rtol": rtol, "atol": atol, "xtol": xtol, "patience": patience,
             "lr": lr if method == "adam" else None}
    if method == "scan":
        extra = {"xtol": xtol, "bounds": list(bounds), "scan": scan, "pyramid": pyramid}
    fp = _fingerprint(target, param, method, init, seed, spp, extra)
    integ = _integrator(scene, integrator, max_depth, method)
    renderer = DrJitRenderer(scene, [param], seed=seed, spp=spp, integrator=integ)
    saved = resume_state(checkpoint, fp) if resume else None

    run = _Run(renderer, target, steps, progress, on_step, checkpoint, checkpoint_every, fp, saved,
               xtol, patience)
    try:
        if method == "scan":
            value, status, message = _scan(run, bounds, scan, pyramid, xtol, saved)
        elif method == "adam":
            value, status, message = _adam(run, init, lr, saved)
        else:
            value, status, message = _optimistix(run, init, method, rtol, atol, saved)
    finally:
        run.close()
    if checkpoint_every or resume:
        run.save(final=True)
    return FitResult(value=float(value), history=run.history, renders=renderer.renders,
                     seconds=run.elapsed(), method=method, converged=status == "converged",
                     status=status, message=message, final_image=run.image_at(value))


def _validate_scan(bounds, scan, pyramid, init):
    try:
        lo, hi = (float(b) for b in bounds)
    except (TypeError, ValueError):
        raise ReliefError(f"fit_ior: bounds: expected two numbers (lo, hi), got {bounds!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise ReliefError(f"fit_ior: bounds: expected 0 < lo < hi, got {bounds!r}")
    if int(scan) != scan or scan < 3:
        raise ReliefError(f"fit_ior: scan: expected an integer >= 3, got {scan!r}")
    if int(pyramid) != pyramid or pyramid < 1:
        raise ReliefError(f"fit_ior: pyramid: expected an integer >= 1, got {pyramid!r}")
    # a start outside the range widens it by one scan cell beyond the start
    cell = (hi - lo) / (int(scan) - 1)
    if init < lo:
        lo = max(init - cell, 0.5 * init)
    if init > hi:
        hi = init + cell
    return (lo, hi), int(scan), int(pyramid)


# Every render of the scan uses the same seed, so the loss is one frozen noise
# realisation: its minimum moves by how the noise projects onto d image / d eta.
# Behind lettering at eta 1.30-1.36 (20 generated scenes, 96^2, a 64-spp
# sampler) the scene's own count left 9 of 20 fits beyond 5e-3 (up to 2.1e-2);
# twice it 2 (6.9e-3), four times it 1 (9.7e-3, the 256-spp target's own
# noise: with a 4096-spp target that scene's minimum is 1.2e-3 from the truth).
SCAN_SPP_FACTOR = 4


def _scan(run, bounds, n_scan, pyramid, xtol, saved):
    """Coarse scan + coarse-to-fine Brent on the decorrelated squared error
    of every pyramid level; one render per step."""
    import drjit as dr
    from .bracket_search import Evaluations, scan_and_refine
    from .split_render import coarse_levels, decorrelated_levels, render_halves

    r = run.renderer
    spp = r.spp or SCAN_SPP_FACTOR * int(r.scene.sensors()[r.sensor].sampler().sample_count())

    def loss(x):
        with dr.suspend_grad():
            r._set([x])
            a, b = render_halves(r.scene, r.integrator, r.seed, spp, r.sensor)
        r.renders += 1
        levels = decorrelated_levels(a, b, run.target)
        run.evaluated([x], (0.5 * (a + b)).astype(np.float32), fine(levels))
        run.state = {"evaluations": [[k, list(ev.known[k])] for k in ev.order] + [[x, list(levels)]]}
        run.end_step(x)
        return levels

    def fine(levels):
        return float(np.mean(levels[:pyramid]))

    coarse_idx = coarse_levels(run.target.shape[:2])

    def coarse(levels):
        return float(np.mean(levels[coarse_idx]))

    ev = Evaluations(loss, run.steps, saved["evaluations"] if saved else None)
    x, status, message = scan_and_refine(ev, bounds[0], bounds[1], n_scan, xtol, fine=fine, coarse=coarse)
    run.state = {"evaluations": [[k, list(ev.known[k])] for k in ev.order]}
    return x, status, message


class _Run:
    """Bookkeeping shared by the methods: history, progress bar, checkpoints."""

    def __init__(self, renderer, target, steps, progress, on_step, path, every, fp, saved, xtol, patience):
        self.renderer, self.target, self.steps = renderer, target, steps
        self.xtol, self.patience = float(xtol), int(patience)
        self.path, self.every, self.fp = path, int(every), fp
        self.on_step = on_step
        self.history = list(saved["history"]) if saved else []
        self.step = int(saved["step"]) if saved else 0
        self.t_before = float(saved["seconds"]) if saved else 0.0
        if saved:
            renderer.renders = int(saved["renders"])
        self.t0 = time.perf_counter()
        self.pending = []                      # evaluations of the current step
        self.best_loss, self.best_image, self.best_x = math.inf, None, None
        self.state = {}                        # method state for checkpoints
        self.bar = None
        if progress:
            from tqdm import tqdm
            self.bar = tqdm(total=steps, initial=self.step, desc="fit ior", unit="step")

    def elapsed(self):
        return self.t_before + time.perf_counter() - self.t0

    def stalled(self) -> bool:
        """The last ``patience`` evaluated values agree to ``xtol``."""
        if self.patience < 1 or len(self.history) < self.patience:
            return False
        last = [h["value"] for h in self.history[-self.patience:]]
        return max(last) - min(last) < self.xtol

    def evaluated(self, x, img, loss=None):
        """Record an evaluation (``loss`` default: the image's mean squared error)."""
        if loss is None:
            loss = float(np.mean((img.astype(np.float64) - self.target) ** 2))
        x = float(np.ravel(x)[0])
        self.pending.append((x, loss))
        if loss < self.best_loss:
            self.best_loss, self.best_image, self.best_x = loss, img, x
        return loss

    def image_at(self, value):
        """The render at ``value``: the best image seen if it was taken there,
        else a render (a resumed fit whose best point was evaluated before
        the interruption)."""
        if self.best_image is not None and self.best_x == float(value):
            return self.best_image
        return self.renderer.primal([float(value)])

    def end_step(self, value):
        value_eval, loss = self.pending[-1] if self.pending else (float(value), math.nan)
        self.pending = []
        self.step += 1
        entry = {"step": self.step, "loss": loss, "value": value_eval, "next": float(value),
                 "renders": self.renderer.renders, "seconds": self.elapsed()}
        self.history.append(entry)
        if self.bar is not None:
            self.bar.set_postfix(loss=f"{loss:.3e}", eta=f"{value_eval:.5f}")
            self.bar.update(1)
        if self.on_step is not None:
            self.on_step(entry)
        if self.every and self.step % self.every == 0:
            self.save()
        return entry

    def save(self, final=False):
        if not self.path or not self.state:
            return
        state = {"fingerprint": self.fp, "step": self.step, "history": self.history,
                 "renders": self.renderer.renders, "seconds": self.elapsed()}
        state.update(self.state)
        save_checkpoint(self.path, state)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _optimistix(run, init, method, rtol, atol, saved):
    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import optimistix as optx
    from .jax_bridge import jvp_function

    renderer, target = run.renderer, run.target
    n = float(target.size)
    lo, hi = _ETA_RANGE
    # Scale the residuals so that J^T J ~ 1 at the start: LM's damping and
    # BFGS's first step (identity Hessian) are not scale invariant. The pass
    # is cached, so the first step re-uses it.
    if saved:
        scale = float(saved["scale"])
    else:
        _, jac0 = renderer.primal_and_jacobian([float(np.float32(init))])
        rms = float(np.sqrt(np.mean(jac0.astype(np.float64) ** 2)))
        scale = 1.0 / rms if rms > 0 else 1.0

    def _log(x, img):
        run.evaluated(np.asarray(x), np.asarray(img))
        return np.float32(0)

    image = jvp_function(renderer)
    # the callback that records each evaluated point on the host
    record = lambda x, img: jax.pure_callback(_log, jax.ShapeDtypeStruct((), jnp.float32), x, img,
                                               vmap_method="sequential")
    t = jnp.asarray(target)

    def residuals(y, args):
        x = jnp.clip(y, lo, hi)
        img = image(x)
        r = (img - t).ravel() * (scale / math.sqrt(n))
        # zero-valued dependency keeps the recording in the traced computation
        return r + 0.0 * record(jax.lax.stop_gradient(x), jax.lax.stop_gradient(img)), None

    if method == "lm":
        solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)
        fn = residuals
        f_struct = jax.ShapeDtypeStruct((int(n),), jnp.float32)
    else:
        solver = optx.BFGS(rtol=rtol, atol=atol)

        def fn(y, args):
            r, aux = residuals(y, args)
            return jnp.sum(r * r), aux
        f_struct = jax.ShapeDtypeStruct((), jnp.float32)

    options, tags = {}, frozenset()
    y = jnp.asarray([init], dtype=jnp.float32)
    state = solver.init(fn, y, None, options, f_struct, None, tags)
    # The state's arrays go into the checkpoint; its static part (functions,
    # structure) is rebuilt by init, which renders nothing.
    dynamic, static = eqx.partition(state, eqx.is_array)
    leaves, treedef = jax.tree_util.tree_flatten(dynamic)
    if saved:
        y = jnp.asarray(saved["y"], dtype=jnp.float32)
        if int(saved.get("n_leaves", -1)) != len(leaves):
            raise ReliefError("fit_ior: checkpoint does not match this solver's state "
                              f"({saved.get('n_leaves')} arrays, expected {len(leaves)})")
        restored = [jnp.asarray(saved[f"leaf_{i}"], dtype=leaf.dtype).reshape(leaf.shape)
                    for i, leaf in enumerate(leaves)]
        state = eqx.combine(jax.tree_util.tree_unflatten(treedef, restored), static)

    step = eqx.filter_jit(lambda y, state: solver.step(fn, y, None, options, state, tags))
    terminate = eqx.filter_jit(lambda y, state: solver.terminate(fn, y, None, options, state, tags))

    def remember(y, state):
        leaves = jax.tree_util.tree_leaves(eqx.filter(state, eqx.is_array))
        run.state = {"y": np.asarray(y), "scale": scale, "n_leaves": len(leaves),
                     **{f"leaf_{i}": np.asarray(l) for i, l in enumerate(leaves)}}

    remember(y, state)
    done, result = terminate(y, state)
    aux = None
    stalled = run.stalled()
    while not bool(done) and not stalled and run.step < run.steps:
        new_y, state, aux = step(y, state)
        done, result = terminate(y, state)
        y = new_y
        remember(y, state)
        run.end_step(float(jnp.clip(y, lo, hi)[0]))
        stalled = run.stalled()
    if stalled and not bool(done):
        # The values stopped moving before the solver's own test fired: at the
        # noise floor, or where the derivative says nothing (a piecewise-constant
        # backdrop); the best evaluated point, not a trial step, and no claim.
        best = min(run.history, key=lambda h: h["loss"])
        return best["value"], "stalled", f"stalled: last {run.patience} values within {run.xtol:g}"
    y_final, _, _ = solver.postprocess(fn, y, aux, None, options, state, tags, result)
    if bool(done) and result == optx.RESULTS.successful:
        status, message = _checked_minimum(run, float(jnp.clip(y_final, lo, hi)[0]))
    elif not bool(done):
        status, message = "budget", f"stopped after {run.step} steps (max_steps)"
    else:
        status, message = "stalled", str(optx.RESULTS[result])
    return float(jnp.clip(y_final, lo, hi)[0]), status, message


_PROBE = 1e-2     # eta step of the minimum check: a refracted checker edge moves by pixels


def _checked_minimum(run, x):
    """optimistix stops when its steps become small, which an uninformative
    derivative (a piecewise-constant backdrop: only the Fresnel term) also
    causes. Claim convergence only if the loss at x -/+ _PROBE is not lower
    (two renders)."""
    def loss(v):
        img = run.renderer.primal([v])
        return float(np.mean((img.astype(np.float64) - run.target) ** 2))
    start = float(run.history[0]["value"]) if run.history else x
    if abs(x - start) < _PROBE / 10:
        # behind a checkerboard the loss can also be locally lowest at the start
        # (seed 2640: BFGS stayed at 1.3001, truth 1.804, and passed the probe)
        return "stalled", (f"optimistix stopped at {x:.5f}, {abs(x - start):.1e} from its start: the "
                           "derivative may see nothing here (try method='scan')")
    here = loss(x)
    for v in (x - _PROBE, x + _PROBE):
        if loss(v) < here:
            return "stalled", (f"optimistix stopped at {x:.5f}, but the loss is lower at {v:.5f}: "
                               "the derivative says little here (try method='scan')")
    return "converged", "converged"


def _adam(run, init, lr, saved):
    import drjit as dr
    import mitsuba as mi

    renderer, target = run.renderer, run.target
    lo, hi = _ETA_RANGE
    opt = mi.ad.Adam(lr=lr)
    opt["eta"] = mi.Float(init)
    if saved:
        opt["eta"] = mi.Float(float(saved["adam_value"]))
        restore_adam_state(opt, "eta", saved)

    def remember():
        run.state = {"adam_value": float(opt["eta"][0]), **adam_state(opt, "eta")}

    # no stall test: Adam's momentum makes values linger at every turning point
    while run.step < run.steps:
        x = float(opt["eta"][0])
        img, jac = renderer.primal_and_jacobian([x])
        run.evaluated([x], img)
        g = 2.0 * float(np.mean((img.astype(np.float64) - target) * jac[..., 0]))
        dr.set_grad(opt["eta"], mi.Float(g))
        opt.step()
        opt["eta"] = dr.clip(opt["eta"], lo, hi)
        remember()
        run.end_step(float(opt["eta"][0]))
    # Adam has no convergence test: it runs its budget
    return float(opt["eta"][0]), "budget", f"{run.step} Adam steps"
