"""Fit a bump map (height, tilt or normal map texels) to target images from
several sensors.

The texels are not optimised directly. A height map is seen through its
derivatives only, and on a few views the high frequencies are poorly
constrained, so plain Adam on the texels stalls (measured: 21 dB on a view
held out of the fit, where 40 dB were possible). What helps:

* **coarse to fine** (``levels`` > 1, off by default): the fit starts on a map
  ``2^(levels-1)`` times coarser and doubles the resolution (``levels``
  stages, the iterations split evenly); every stage is bilinearly upsampled
  to the texture's resolution before rendering.  It was the default (3) until
  measured on generated scenes: started from the true map, the 3 levels end
  where a flat start ends (the coarse stages cannot hold the map's detail and
  leave for another basin), and one level with λ = R/8 lowered the mean
  held-out gap on 18 generated scenes from 9.1 to 5.2 dB (README);
* **Sobolev preconditioning** (Nicolet et al. 2021, "Large steps in inverse
  rendering of geometry", on the texel grid instead of a mesh): Adam moves a
  latent z with h = (I + λL)⁻¹ z, L the grid Laplacian with Neumann edges,
  solved exactly in the DCT basis that diagonalises it; gradients are
  diffused over ~sqrt(λ) texels, so a step moves smooth shapes, not single
  texels;
* **noise averaged out, not followed**: every iteration renders with its own
  seeds (different for the image and for its derivative, so the gradient of
  the squared error is unbiased), and the seeds are a function of the
  iteration index alone, so a resumed fit renders exactly what the
  uninterrupted one would. ``backend="raster"`` renders noise-free instead
  (``raster.render`` with a fixed stratified grid, direct lighting).

Measured on ``scenes.bump_fit`` (128² images, 64² map, 3 views + 1 held
out, two white point lights, 12 spp, 200 iterations, relief_bumpmap from a
flat map): held-out PSNR 49.0 dB (re-rendering the true map: 50.3 dB; the
start: 21.3 dB); plain Adam on the texels (levels=1, precondition=0, lr
0.05): 32.9 dB; coarse to fine alone: 41.0 dB; the preconditioner alone:
48.3 dB; the raster backend: 48.6 dB in 0.6x the time per iteration.

On scenes nobody designed for it (``scenes.bump_fit.generated``: glossy
``roughplastic`` under point and area lights, views with background around
the plane) these do not suffice: on 18 such scenes the held-out view ends
0.45-20.6 dB below the true map's (mean 5.2 dB; 10 within 1.5 dB), worst under
a single light, where the diffuse shading fixes only the slope along the
light and the glossy highlights' non-convex loss must supply the rest
(measurements in the README).
``init="search"`` starts from a global per-texel lookup of constant slopes
(:mod:`inverse.bump_search`): better than flat as a start, not after the
refinement (README), so it is off by default.

A tilt or normal map is fitted as the gradient of a height field by default
(``integrable``; :mod:`inverse.integrable_map`): on 12 generated tilt and
normal scenes the held-out gap fell on every one (mean 12.1 -> 9.9 dB).

The loss is the mean over the sensors of each image's mean squared error
(non-finite pixels of a render are left out, so a NaN of a BSDF cannot derail
the fit) plus ``smoothness`` times the mean squared difference of
neighbouring texels (a gradient penalty on the texture's resolution).
"""
from __future__ import annotations

import hashlib
import math
import time

import numpy as np

from mitsuba_plugins import ReliefError, attach_scene

from .checkpoint import adam_state, check_checkpoint_args, restore_adam_state, resume_state, save_checkpoint
from .targets import checked_target
from .result import FitResult

BACKENDS = ("mitsuba", "raster")
INITS = ("current", "search")    # init by name: the scene's texture, or bump_search.search_init


# -- the texel parametrisation ---------------------------------------------------
def interp_matrix(n_out: int, n_in: int) -> np.ndarray:
    """(n_out, n_in) linear interpolation between texel centres, clamped at
    the edges: the 1-D factor of a bilinear upsampling."""
    x = (np.arange(n_out) + 0.5) * (n_in / n_out) - 0.5
    x = np.clip(x, 0.0, n_in - 1.0)
    i0 = np.minimum(np.floor(x).astype(int), n_in - 1)
    i1 = np.minimum(i0 + 1, n_in - 1)
    f = x - i0
    A = np.zeros((n_out, n_in))
    rows = np.arange(n_out)
    np.add.at(A, (rows, i0), 1.0 - f)
    np.add.at(A, (rows, i1), f)
    return A


class Level:
    """One stage of the coarse-to-fine fit: latent z of shape (rh, rw, C) ->
    texels h = A_h · (I + λL)⁻¹ z · A_wᵀ of shape (H, W, C), and the adjoint."""

    def __init__(self, shape_latent, shape_full, lam: float):
        (self.rh, self.rw), (self.H, self.W) = shape_latent, shape_full
        self.lam = float(lam)
        self.Ah = interp_matrix(self.H, self.rh)
        self.Aw = interp_matrix(self.W, self.rw)
        # eigenvalues of the Neumann grid Laplacian in the DCT-II basis
        eh = 2.0 - 2.0 * np.cos(np.pi * np.arange(self.rh) / self.rh)
        ew = 2.0 - 2.0 * np.cos(np.pi * np.arange(self.rw) / self.rw)
        self.inv_eig = (1.0 / (1.0 + self.lam * (eh[:, None] + ew[None, :])))[..., None]

    def _solve(self, z, inverse=False):
        if self.lam == 0.0:
            return z
        import scipy.fft as sfft
        c = sfft.dctn(z, axes=(0, 1), norm="ortho")
        c = c / self.inv_eig if inverse else c * self.inv_eig
        return sfft.idctn(c, axes=(0, 1), norm="ortho")

    def upsample(self, x):
        return np.einsum("ia,abc,jb->ijc", self.Ah, x, self.Aw, optimize=True)

    def forward(self, z):
        """Texels of latent ``z``."""
        return self.upsample(self._solve(np.asarray(z, np.float64)))

    def adjoint(self, g):
        """Gradient w.r.t. z of a loss whose gradient w.r.t. the texels is ``g``
        (the solve is symmetric)."""
        return self._solve(np.einsum("ia,ijc,jb->abc", self.Ah, np.asarray(g, np.float64), self.Aw,
                                     optimize=True))

    def latent_of(self, coarse):
        """z with (I + λL)⁻¹ z = ``coarse`` (a map on this level's grid)."""
        return self._solve(np.asarray(coarse, np.float64), inverse=True)

    def coarse_of(self, z):
        return self._solve(np.asarray(z, np.float64))

    def project(self, full):
        """The map on this level's grid whose upsampling is closest (least
        squares) to the full-resolution map ``full``."""
        Ph, Pw = np.linalg.pinv(self.Ah), np.linalg.pinv(self.Aw)
        return np.einsum("ai,ijc,bj->abc", Ph, np.asarray(full, np.float64), Pw, optimize=True)


def level_shapes(H: int, W: int, levels: int) -> list[tuple[int, int]]:
    """Latent grid of each stage: halving from the full (H, W), at least 2x2."""
    shapes = []
    for k in reversed(range(levels)):
        s = (max(2, math.ceil(H / 2 ** k)), max(2, math.ceil(W / 2 ** k)))
        s = (min(s[0], H), min(s[1], W))
        if not shapes or shapes[-1] != s:
            shapes.append(s)
    return shapes


def stage_plan(iterations: int, n_stages: int) -> list[int]:
    """Iterations per stage: an even split, the remainder to the finest."""
    per = iterations // n_stages
    plan = [per] * n_stages
    plan[-1] += iterations - per * n_stages
    return plan


def smoothness_term(h):
    """Mean squared difference of neighbouring texels (rows and columns) and
    its gradient w.r.t. ``h`` (H, W, C)."""
    g = np.zeros_like(h)
    value = 0.0
    for axis in (0, 1):
        n = h.shape[axis]
        if n < 2:
            continue
        d = np.diff(h, axis=axis)
        value += float(np.mean(d * d))
        gd = 2.0 * d / d.size
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis], hi[axis] = slice(0, n - 1), slice(1, n)
        g[tuple(hi)] += gd
        g[tuple(lo)] -= gd
    return value, g


def psnr(image, reference, peak=None) -> float:
    """10 log10(peak² / MSE), ``peak`` the reference's maximum by default."""
    image = np.asarray(image, np.float64)
    reference = np.asarray(reference, np.float64)
    peak = float(np.max(reference)) if peak is None else float(peak)
    mse = float(np.mean((image - reference) ** 2))
    return math.inf if mse == 0 else 10.0 * math.log10(peak * peak / mse)


# -- input checks --------------------------------------------------------------------
def _validate(scene, targets, param, sensors, iterations, lr, smoothness, levels, precondition,
              spp, backend, raster_spp, init, checkpoint, checkpoint_every, resume):
    import drjit as dr
    import mitsuba as mi
    if not isinstance(scene, mi.Scene):
        raise ReliefError(f"fit_bump: scene: expected a mitsuba Scene, got {type(scene).__name__}")
    attach_scene(scene)   # relief_envmap / relief_cubemap: this scene's bounding sphere
    if backend not in BACKENDS:
        raise ReliefError(f"fit_bump: backend {backend!r}: expected one of {', '.join(BACKENDS)}")
    params = mi.traverse(scene)
    if not isinstance(param, str) or param not in params:
        close = [k for k in params.keys() if isinstance(param, str) and k.endswith(".data")][:8]
        raise ReliefError(f"fit_bump: parameter {param!r} is not in the scene's mi.traverse keys"
                          + (f"; texture data keys: {close}" if close else ""))
    if params.flags(param) & int(mi.ParamFlags.NonDifferentiable):
        raise ReliefError(f"fit_bump: parameter {param!r} is not differentiable "
                          "(mi.traverse flags it NonDifferentiable)")
    value = params[param]
    if not (dr.is_tensor_v(value) and dr.is_diff_v(value)
            and dr.type_v(value) in (dr.VarType.Float32, dr.VarType.Float64) and len(value.shape) == 3):
        raise ReliefError(f"fit_bump: parameter {param!r} is not a differentiable float texture data "
                          f"array (expected an (H, W, C) tensor such as 'plane.bsdf.nested_texture.data', "
                          f"got {type(value).__name__}{' of shape ' + str(tuple(value.shape)) if dr.is_tensor_v(value) else ''})")
    tex_shape = tuple(int(s) for s in value.shape)

    all_sensors = scene.sensors()
    if sensors is None:
        sensors = list(range(len(all_sensors)))
    else:
        sensors = [int(s) for s in sensors]
        bad = [s for s in sensors if not 0 <= s < len(all_sensors)]
        if bad or len(set(sensors)) != len(sensors):
            raise ReliefError(f"fit_bump: sensors: expected distinct indices in [0, {len(all_sensors)}), got {sensors}")
    if not sensors:
        raise ReliefError("fit_bump: the scene has no sensor to fit with")
    if isinstance(targets, np.ndarray) and targets.ndim in (2, 3):
        targets = [targets]
    try:
        targets = list(targets)
    except TypeError:
        raise ReliefError(f"fit_bump: targets: expected a list of images, got {type(targets).__name__}") from None
    if len(targets) != len(sensors):
        raise ReliefError(f"fit_bump: targets: expected one image per sensor ({len(sensors)}: "
                          f"sensors {sensors}), got {len(targets)}")
    checked = []
    for i, (t, s) in enumerate(zip(targets, sensors)):
        t = checked_target(t, all_sensors[s], f"fit_bump: target {i}", f"the film of sensor {s}")
        if backend == "raster" and t.shape[2] != 3:
            raise ReliefError(f"fit_bump: target {i}: the raster backend renders RGB; the film has {t.shape[2]} channels")
        checked.append(t)

    def _number(name, v, lo, strict, integer=False):
        try:
            x = int(v) if integer else float(v)
        except (TypeError, ValueError):
            raise ReliefError(f"fit_bump: {name}: expected a number, got {v!r}") from None
        if integer and x != v:
            raise ReliefError(f"fit_bump: {name}: expected an integer, got {v!r}")
        if not math.isfinite(x) or (x <= lo if strict else x < lo):
            raise ReliefError(f"fit_bump: {name}: expected {'>' if strict else '>='} {lo}, got {v!r}")
        return x
    iterations = _number("iterations", iterations, 1, False, True)
    lr = _number("lr", lr, 0, True)
    smoothness = _number("smoothness", smoothness, 0, False)
    levels = _number("levels", levels, 1, False, True)
    if precondition is not None:
        precondition = _number("precondition", precondition, 0, False)
    spp = _number("spp", spp, 0, False, True)
    raster_spp = _number("raster_spp", raster_spp, 1, False, True)
    if backend == "raster" and int(math.isqrt(raster_spp)) ** 2 != raster_spp:
        raise ReliefError(f"fit_bump: raster_spp: expected a square (1, 4, 9, ...), got {raster_spp}")
    checkpoint_every = check_checkpoint_args("fit_bump", checkpoint, checkpoint_every, resume)
    if isinstance(init, str):
        if init not in INITS:
            raise ReliefError(f"fit_bump: init {init!r}: expected one of {', '.join(INITS)} or an array")
    elif init is not None:
        init = np.asarray(init, dtype=np.float32)
        if init.ndim == 2 and tex_shape[2] == 1:
            init = init[..., None]
        if init.shape != tex_shape:
            raise ReliefError(f"fit_bump: init: expected the texture's shape {tex_shape}, got {init.shape}")
        if not np.isfinite(init).all():
            raise ReliefError("fit_bump: init: contains NaN or inf")
    if backend == "raster":
        try:
            import raster.render  # noqa: F401
        except ImportError as e:
            raise ReliefError(f"fit_bump: backend 'raster': the rasterizer is not available ({e})") from e
    return (params, checked, sensors, tex_shape, iterations, lr, smoothness, levels, precondition, spp,
            raster_spp, init, checkpoint_every)


def _fingerprint(targets, init, settings):
    h = hashlib.sha1()
    for t in targets:
        h.update(np.ascontiguousarray(t).tobytes())
    h.update(np.ascontiguousarray(init).tobytes())
    return {"kind": "fit_bump", "data": h.hexdigest()[:16], **settings}


# -- rendering ---------------------------------------------------------------------
class Objective:
    """The fit's loss as a function of the texels: ``evaluate(h, iteration)``
    renders every sensor at ``iteration``'s seeds and returns the image term
    (mean over the sensors of each image's mean squared error, non-finite
    pixels left out), its gradient w.r.t. ``h`` and the images.

    With the ``mitsuba`` backend the primal image comes from the integrator's
    ``render`` and the gradient from its ``render_backward`` (what
    ``mi.render`` runs inside ``dr.backward``), so the seeds are ours to
    choose: by default the derivative uses another seed than the image (an
    unbiased gradient of the expected loss); ``same_seed=True`` differentiates
    the very image the loss saw (the derivative of a deterministic function,
    comparable with finite differences). The ``raster`` backend is noise-free.
    """

    def __init__(self, scene, param, targets, sensors=None, *, backend="mitsuba", spp=0, raster_spp=4,
                 seed=0, same_seed=False, params=None):
        import mitsuba as mi
        self.scene, self.param = scene, param
        self.params = mi.traverse(scene) if params is None else params
        self.sensors = list(range(len(scene.sensors()))) if sensors is None else list(sensors)
        self.backend, self.raster_spp = backend, int(raster_spp)
        # spp=0: the sampler's count now, fixed for the whole fit (mi.render(spp=N)
        # sets a sampler's count for good, and load_dict shares identical samplers
        # between sensors, so a render elsewhere could change it under the fit)
        self.spp = [int(spp) or int(scene.sensors()[s].sampler().sample_count()) for s in self.sensors]
        self.seed, self.same_seed = int(seed), bool(same_seed)
        self.targets = [mi.TensorXf(np.asarray(t, np.float32)) for t in targets]
        self.shape = tuple(int(x) for x in self.params[param].shape)
        self.renders = 0
        self.data = {}
        if backend == "raster":
            import raster
            # imported once per sensor; the BSDFs (and their textures) are
            # looked up at shading time, so parameter updates reach the renders
            self.data = {s: raster.load(scene, sensor=s) for s in self.sensors}

    def seeds(self, iteration: int, k: int) -> tuple[int, int]:
        """Image and derivative seeds of view ``k`` at ``iteration``: a function
        of the iteration index alone (a resumed fit renders the same)."""
        base = ((self.seed * 1_000_003 + iteration * len(self.sensors) + k) * 2) % 2 ** 32
        return base, base if self.same_seed else (base + 1) % 2 ** 32

    def _set(self, h, grad: bool):
        import drjit as dr
        import mitsuba as mi
        ht = mi.TensorXf(np.asarray(h, np.float32).reshape(self.shape))
        if grad:
            dr.enable_grad(ht)
        self.params[self.param] = ht
        self.params.update()
        return ht

    def evaluate(self, h, iteration: int = 0, grad: bool = True):
        """(loss, gradient (H, W, C) float64 or None, [images])."""
        import drjit as dr
        n = len(self.sensors)
        ht = self._set(h, grad)
        loss, images = 0.0, []
        for k, s in enumerate(self.sensors):
            self.renders += 1
            tgt = self.targets[k]
            if grad and k:
                # Dr.Jit 1.5 pads 3-channel texture data to 4 channels once per
                # update; the previous view's backward pass cleared that copy's
                # edges to ``ht``, so without a fresh update every view after the
                # first added nothing to the gradient of a tilt or normal map
                # (measured: the 3-view gradient was the first view's over 3)
                self.params[self.param] = ht
                self.params.update()
            if self.backend == "raster":
                from raster.render import render
                img = render(self.data[s], spp=self.raster_spp, shading="bsdf").color
            else:
                seed, seed_grad = self.seeds(iteration, k)
                sensor = self.scene.sensors()[s]
                integrator = self.scene.integrator()
                with dr.suspend_grad():
                    img = integrator.render(self.scene, sensor, seed=seed, spp=self.spp[k],
                                            develop=True, evaluate=True)
            images.append(np.array(dr.detach(img)))
            res = dr.select(dr.isfinite(img), img - tgt, 0.0)
            lk = dr.mean(dr.square(res), axis=None) * (1.0 / n)
            loss += float(np.asarray(lk).ravel()[0])
            if not grad:
                continue
            if self.backend == "raster":
                dr.backward(lk)
            else:
                # d lk / d img of the squared error, then the integrator's adjoint pass
                grad_img = res * (2.0 / (n * dr.width(res.array)))
                integrator.render_backward(self.scene, self.params, grad_img, sensor, seed_grad,
                                           self.spp[k])
        g = np.array(dr.grad(ht), dtype=np.float64).reshape(self.shape) if grad else None
        if grad:
            self._set(h, False)      # leave the scene detached from this iteration's graph
        return loss, g, images


def _trend(history, last_stage: int) -> str:
    """How much the loss still fell over the last quarter of the finest stage
    (the fit has a fixed budget and no convergence test: this says whether
    more iterations would likely help)."""
    q = max(2, last_stage // 4)
    if len(history) < 2 * q:
        return ""
    before = float(np.mean([h["loss"] for h in history[-2 * q:-q]]))
    after = float(np.mean([h["loss"] for h in history[-q:]]))
    change = (after - before) / before if before > 0 else 0.0
    return f"; loss {change:+.1%} over the last {q} iterations"


def fit_bump(scene, targets, param, *, iterations=200, lr=0.03, smoothness=0.0, levels=1,
             precondition=None, sensors=None, spp=0, seed=0, init=None, backend="mitsuba",
             raster_spp=4, integrable=None, checkpoint=None, checkpoint_every=0, resume=False,
             progress=False, on_step=None) -> FitResult:
    """Fit the texture data at ``param`` so that the renders of the sensors
    match ``targets``.

    ===================== ========================================================================
    ``scene``             a loaded Mitsuba scene (an ``_ad_`` variant) whose BSDF reads the texture
    ``targets``           one (H, W, C) image per sensor in ``sensors``, each the size and channel
                          count of that sensor's film
    ``param``             ``mi.traverse`` key of the texture data to fit, an (H, W, C) float tensor:
                          a height map (``bumpmap``/``relief_bumpmap``: ``<shape>.bsdf.nested_texture.data``),
                          a tilt map or a normal map
    ``iterations``        Adam steps in all (default 200), split evenly over the stages
    ``lr``                Adam's learning rate in texture units (default 0.03)
    ``smoothness``        weight of the mean squared neighbour difference of the texels (default 0)
    ``levels``            coarse-to-fine stages, each halving the resolution (default 1: the
                          texels at full resolution; 3: a 64² map fits 16², 32², 64²)
    ``precondition``      λ of the Sobolev preconditioner (I + λL)⁻¹ at full resolution, coarser
                          stages λ·r/R; None: R/8 (8 for a 64² map); 0 turns it off
    ``sensors``           indices of the sensors the targets belong to (default: all, in order);
                          leave a view out here to hold it out of the fit
    ``spp``               samples per pixel of each render (0: each sensor's sampler count when
                          the fit starts)
    ``seed``              base of the per-iteration seeds
    ``init``              starting texture (default: the scene's current texture); ``"search"``: a
                          global per-texel search of constant slopes first (:mod:`inverse.bump_search`;
                          experimental, off by default: see the README's measurements)
    ``backend``           ``"mitsuba"`` (``mi.render`` with the scene's integrator) or ``"raster"``
                          (``raster.render``, shading ``bsdf``: noise-free direct light, no shadows)
    ``raster_spp``        samples per pixel of the raster backend, a square (default 4)
    ``integrable``        None (default): a tilt or normal map is fitted as the gradient of a height
                          field (:mod:`inverse.integrable_map`: one unknown per texel, no curl), any
                          other texture texel by texel; True: require a tilt or normal map; False:
                          fit a tilt or normal map's texels freely (a map no surface has)
    ``checkpoint``        .npz path, written every ``checkpoint_every`` iterations and at the end
    ``resume``            continue from ``checkpoint`` (the same fit, checked by a fingerprint) to
                          the result of an uninterrupted run
    ``progress``          show a tqdm bar with the loss
    ``on_step``           ``on_step(entry)`` after every iteration
    ===================== ========================================================================

    Returns a :class:`FitResult`: ``value`` the fitted texture (H, W, C), also
    written into the scene; ``history`` one entry per iteration with ``loss``
    (the image term at the texture that iteration rendered), ``reg`` (the
    smoothness term), ``value`` (RMS of the texels about their mean),
    ``resolution``, ``renders`` and ``seconds``; ``final_image`` the renders of
    the last iteration, (views, H, W, C); ``status`` ``"budget"`` (a
    fixed-budget fit has no convergence test, so ``converged`` is False; the
    message says how much the loss still fell at the end).

    Bad input (target shape or channels unlike the film, NaN/inf in a
    target, a ``param`` that is missing or not a differentiable texture)
    raises :class:`ReliefError` before anything is rendered.
    """
    (params, targets, sensors, tex_shape, iterations, lr, smoothness, levels, precondition, spp,
     raster_spp, init, checkpoint_every) = _validate(
        scene, targets, param, sensors, iterations, lr, smoothness, levels, precondition, spp, backend,
        raster_spp, init, checkpoint, checkpoint_every, resume)
    import drjit as dr
    import mitsuba as mi

    H, W, C = tex_shape
    R = max(H, W)
    search_renders = 0
    searched = isinstance(init, str) and init == "search"
    if searched and not resume:
        from .bump_search import search_init
        init, search_renders = search_init(scene, param, targets, sensors, seed=int(seed), params=params,
                                           progress=progress)
    elif searched:
        init = None     # resumed: the checkpoint holds the latent (and the fingerprint the choice)
    if init is None or isinstance(init, str):
        init = np.array(params[param], dtype=np.float32).reshape(tex_shape)
    surface = None
    if integrable is None or integrable:
        from .integrable_map import integrable_surface
        surface = integrable_surface(scene, param, params, tex_shape, sensors, init, required=bool(integrable))
    lam_full = R / 8.0 if precondition is None else float(precondition)
    shapes = level_shapes(H, W, levels)
    plan = stage_plan(iterations, len(shapes))
    settings = {"param": param, "iterations": iterations, "lr": lr, "smoothness": smoothness,
                "levels": levels, "precondition": lam_full, "sensors": sensors, "spp": spp,
                "seed": int(seed), "backend": backend,
                "raster_spp": raster_spp if backend == "raster" else None,
                "integrable": surface is not None}
    # a searched start is a function of the targets and settings: fingerprint the choice
    fp = _fingerprint(targets, np.zeros(0, np.float32) if searched else init,
                      {**settings, "init": "search"} if searched else settings)

    saved = resume_state(checkpoint, fp) if resume else None

    objective = Objective(scene, param, targets, sensors, backend=backend, spp=spp,
                          raster_spp=raster_spp, seed=seed, params=params)
    history = list(saved["history"]) if saved else []
    step = int(saved["step"]) if saved else 0
    objective.renders = int(saved["renders"]) if saved else search_renders
    t_before = float(saved["seconds"]) if saved else 0.0
    t0 = time.perf_counter()
    elapsed = lambda: t_before + time.perf_counter() - t0  # noqa: E731

    def texels_of(u):
        # u: the level's map at full resolution (heights where ``surface`` is set)
        return (u if surface is None else surface.forward(u)).astype(np.float32)

    def make_level(i):
        r = max(shapes[i])
        return Level(shapes[i], (H, W), lam_full * r / R)

    # stage boundaries: stage i runs iterations [start[i], start[i] + plan[i])
    start = np.concatenate([[0], np.cumsum(plan)[:-1]]).astype(int)
    # a checkpoint at a stage boundary still holds the finished stage's latent
    stage = int(saved["stage"]) if saved else 0
    level = make_level(stage)
    opt = mi.ad.Adam(lr=lr)
    if saved:
        opt["z"] = mi.TensorXf(np.asarray(saved["z"], np.float32))
        restore_adam_state(opt, "z", saved)
    else:
        start_map = init if surface is None else surface.heights_of(init)
        opt["z"] = mi.TensorXf(level.latent_of(level.project(start_map)).astype(np.float32))

    def checkpoint_state():
        state = {"fingerprint": fp, "step": step, "stage": stage, "history": history,
                 "renders": objective.renders,
                 "seconds": elapsed(), "z": np.array(opt["z"], dtype=np.float32)}
        state.update(adam_state(opt, "z"))
        return state

    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=iterations, initial=step, desc="fit bump", unit="it")
    last_images = None
    try:
        while step < iterations:
            while step == start[stage] + plan[stage] and stage + 1 < len(shapes):
                # next stage: upsample this stage's map onto the finer grid
                coarse = level.coarse_of(np.array(opt["z"]))
                up_h, up_w = interp_matrix(shapes[stage + 1][0], shapes[stage][0]), \
                    interp_matrix(shapes[stage + 1][1], shapes[stage][1])
                coarse = np.einsum("ia,abc,jb->ijc", up_h, coarse, up_w)
                stage += 1
                level = make_level(stage)
                opt = mi.ad.Adam(lr=lr)
                opt["z"] = mi.TensorXf(level.latent_of(coarse).astype(np.float32))

            u = level.forward(np.array(opt["z"]))
            h = texels_of(u)
            loss, g, images = objective.evaluate(h, step)
            reg = 0.0
            if smoothness:
                reg_value, reg_grad = smoothness_term(h.astype(np.float64))
                reg = smoothness * reg_value
                g += smoothness * reg_grad
            if surface is not None:
                g = surface.adjoint(u, g)
            dr.set_grad(opt["z"], mi.TensorXf(level.adjoint(g).astype(np.float32)))
            opt.step()
            last_images = images
            step += 1
            entry = {"step": step, "loss": loss, "reg": reg, "value": float(np.std(h)),
                     "resolution": list(shapes[stage]), "renders": objective.renders,
                     "seconds": elapsed()}
            history.append(entry)
            if bar is not None:
                bar.set_postfix(loss=f"{loss:.3e}", res=f"{shapes[stage][0]}x{shapes[stage][1]}")
                bar.update(1)
            if checkpoint_every and step % checkpoint_every == 0:
                save_checkpoint(checkpoint, checkpoint_state())
            if on_step is not None:
                on_step(entry)
    finally:
        if bar is not None:
            bar.close()

    value = texels_of(level.forward(np.array(opt["z"])))
    params[param] = mi.TensorXf(value)
    params.update()
    if checkpoint_every or resume:
        save_checkpoint(checkpoint, checkpoint_state())
    return FitResult(value=value, history=history, renders=objective.renders, seconds=elapsed(),
                     method=f"adam/{backend}", converged=False, status="budget",
                     message=f"{iterations} iterations over stages {[list(s) for s in shapes]}"
                             f"{_trend(history, plan[-1])}",
                     final_image=None if last_images is None else np.stack(last_images))
