"""Calling Dr.Jit renders from JAX, differentiably.

``drjit.wrap`` only converts in the other direction usefully here: with
``source='jax', target='drjit'`` Dr.Jit 1.5 raises "unsupported combination".
So a render enters JAX as an opaque host callback (``jax.pure_callback``) and
its derivative is supplied by hand:

* :func:`jvp_function` — ``jax.custom_jvp``. The JVP rule asks Dr.Jit for the
  full Jacobian by forward mode (one pass per scalar parameter, each pass also
  giving the image) and returns ``J @ t`` computed in JAX, so the tangent map
  is linear in JAX's eyes: ``jit``, ``while_loop``, ``jacfwd``, ``jacrev``,
  ``grad`` and therefore optimistix (LM, Gauss-Newton, BFGS) all work. Suited
  to few parameters (an index of refraction).
* :func:`vjp_function` — ``jax.custom_vjp``. One primal pass, and one
  Dr.Jit reverse-mode pass per cotangent: for many parameters. No forward
  mode (``jacfwd``/``jvp`` raise), so not for LM.

Every render uses the same fixed seed for primal and derivative, so the
derivative belongs to the objective being minimised (``mi.render`` refuses
equal seeds; we call the integrator's ``render``/``render_forward``/
``render_backward`` directly). The callbacks run on the host, one at a time;
``renderer.renders`` counts Dr.Jit passes.
"""
from __future__ import annotations

import numpy as np
import drjit as dr
import mitsuba as mi

from mitsuba_plugins import ReliefError

from .targets import film_shape


def param_size(value) -> int:
    """Number of scalars of a traverse parameter (a Float, a 3-vector, ...)."""
    flat = dr.ravel(value) if dr.depth_v(value) > 1 else value
    return dr.width(flat)


class DrJitRenderer:
    """A fixed-seed image as a function of a flat vector of scene parameters.

    ``keys`` are ``mi.traverse`` keys (each a Float or array of floats); the
    vector is their concatenation. ``seed`` and ``spp`` fix the samples of
    every render (primal and derivatives alike)."""

    def __init__(self, scene, keys, *, seed: int = 0, spp: int = 0, sensor: int = 0, integrator=None):
        self.scene = scene
        self.params = mi.traverse(scene)
        self.keys = list(keys)
        for k in self.keys:
            check_param(self.params, k)
        self.sizes = [param_size(self.params[k]) for k in self.keys]
        self.types = [type(self.params[k]) for k in self.keys]
        self.n = sum(self.sizes)
        self.seed, self.spp, self.sensor = int(seed), int(spp), sensor
        self.integrator = integrator if integrator is not None else scene.integrator()
        self.shape = film_shape(scene.sensors()[sensor])
        self.renders = 0                    # Dr.Jit render passes so far
        self._last = None                   # (x, image, jacobian) of the last forward pass

    # -- parameter vector <-> scene ----------------------------------------------
    def _set(self, x, grad: bool = False):
        x = np.asarray(x, dtype=np.float64).ravel()
        if x.size != self.n:
            raise ReliefError(f"expected {self.n} parameter values, got {x.size}")
        out, i = [], 0
        for k, n, tp in zip(self.keys, self.sizes, self.types):
            # opaque: a literal would be baked into the kernel and recompile it per value
            flat = mi.Float(x[i:i + n].astype(np.float32)) if n > 1 else dr.opaque(mi.Float, float(x[i]))
            v = dr.unravel(tp, flat) if dr.depth_v(tp) > 1 else flat
            if grad:
                dr.enable_grad(v)
            self.params[k] = v
            out.append(v)
            i += n
        self.params.update()
        return out

    def _image(self, img) -> np.ndarray:
        return np.array(img, dtype=np.float32).reshape(self.shape)

    # -- passes ------------------------------------------------------------------
    def primal(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64).ravel()
        if self._last is not None and np.array_equal(self._last[0], x):
            return self._last[1]
        with dr.suspend_grad():
            self._set(x)
            img = self.integrator.render(self.scene, self.sensor, seed=self.seed, spp=self.spp)
        self.renders += 1
        return self._image(img)

    def _forward(self, values, tangent):
        """One forward-mode pass along ``tangent``: (image, d image)."""
        i = 0
        for v, n in zip(values, self.sizes):
            t = tangent[i:i + n].astype(np.float32)
            dr.set_grad(v, dr.unravel(type(v), mi.Float(t)) if dr.depth_v(v) > 1 else mi.Float(t))
            i += n
        if hasattr(self.integrator, "render_primal_and_forward"):
            img, d_img = self.integrator.render_primal_and_forward(self.scene, self.params, self.sensor,
                                                                   seed=self.seed, spp=self.spp)
            self.renders += 1
        else:
            d_img = self.integrator.render_forward(self.scene, self.params, self.sensor,
                                                   seed=self.seed, spp=self.spp)
            with dr.suspend_grad():
                img = self.integrator.render(self.scene, self.sensor, seed=self.seed, spp=self.spp)
            self.renders += 2
        return self._image(img), self._image(d_img)

    def primal_and_jacobian(self, x):
        """Image (H, W, C) and Jacobian (H, W, C, P): one forward pass per parameter
        (none when ``x`` is the point of the previous call: renders are deterministic)."""
        x = np.asarray(x, dtype=np.float64).ravel()
        if self._last is not None and np.array_equal(self._last[0], x):
            return self._last[1], self._last[2]
        values = self._set(x, grad=True)
        cols, img = [], None
        for j in range(self.n):
            e = np.zeros(self.n)
            e[j] = 1.0
            img_j, col = self._forward(values, e)
            img = img_j if img is None else img
            cols.append(col)
        for v in values:
            dr.disable_grad(v)
        jac = np.stack(cols, axis=-1)
        self._last = (x.copy(), img, jac)
        return img, jac

    def vjp(self, x, cotangent) -> np.ndarray:
        """cotangent (H, W, C) -> gradient (P,): one reverse-mode pass."""
        values = self._set(x, grad=True)
        grad_in = mi.TensorXf(np.asarray(cotangent, dtype=np.float32).reshape(self.shape))
        self.integrator.render_backward(self.scene, self.params, grad_in, self.sensor,
                                        seed=self.seed, spp=self.spp)
        self.renders += 1
        g = np.concatenate([np.asarray(dr.ravel(dr.grad(v)) if dr.depth_v(v) > 1 else dr.grad(v),
                                       dtype=np.float64).ravel() for v in values])
        for v in values:
            dr.disable_grad(v)
        return g


def check_param(params, key: str) -> None:
    """A clear error unless ``key`` names a differentiable floating-point parameter."""
    if key not in params:
        close = [k for k in params.keys() if key.split(".")[-1] in k][:8]
        raise ReliefError(f"parameter {key!r} is not in the scene's mi.traverse keys"
                          + (f" (similar: {close})" if close else f" ({len(params.keys())} keys)"))
    if params.flags(key) & int(mi.ParamFlags.NonDifferentiable):
        hint = ("; the built-in dielectric's eta is not: use relief_dielectric"
                if key.endswith("eta") else "")
        raise ReliefError(f"parameter {key!r} is not differentiable (mi.traverse flags it NonDifferentiable{hint})")
    v = params[key]
    if not (dr.is_array_v(v) and dr.is_diff_v(v) and dr.type_v(v) in (dr.VarType.Float32, dr.VarType.Float64)):
        raise ReliefError(f"parameter {key!r} is not a differentiable floating-point array "
                          f"(got {type(v).__name__}); the variant must be an _ad_ one")


# -- JAX side --------------------------------------------------------------------
def jvp_function(renderer: DrJitRenderer):
    """``f(x) -> image`` for JAX with forward-mode derivatives (``jax.custom_jvp``)."""
    import jax
    import jax.numpy as jnp

    img_shape = jax.ShapeDtypeStruct(renderer.shape, jnp.float32)
    jac_shape = jax.ShapeDtypeStruct(renderer.shape + (renderer.n,), jnp.float32)

    def _primal(x):
        return renderer.primal(np.asarray(x))

    def _both(x):
        img, jac = renderer.primal_and_jacobian(np.asarray(x))
        return img, jac.astype(np.float32)

    @jax.custom_jvp
    def f(x):
        return jax.pure_callback(_primal, img_shape, x, vmap_method="sequential")

    @f.defjvp
    def f_jvp(primals, tangents):
        (x,), (t,) = primals, tangents
        img, jac = jax.pure_callback(_both, (img_shape, jac_shape), x, vmap_method="sequential")
        # linear in t inside JAX: transposable, so grad/jacrev work too
        return img, jnp.tensordot(jac, t.astype(jac.dtype), axes=1)

    return f


def vjp_function(renderer: DrJitRenderer):
    """``f(x) -> image`` for JAX with reverse-mode derivatives (``jax.custom_vjp``)."""
    import jax
    import jax.numpy as jnp

    img_shape = jax.ShapeDtypeStruct(renderer.shape, jnp.float32)
    grad_shape = jax.ShapeDtypeStruct((renderer.n,), jnp.float32)

    def _primal(x):
        return renderer.primal(np.asarray(x))

    def _vjp(x, cot):
        return renderer.vjp(np.asarray(x), np.asarray(cot)).astype(np.float32)

    @jax.custom_vjp
    def f(x):
        return jax.pure_callback(_primal, img_shape, x, vmap_method="sequential")

    def f_fwd(x):
        return f(x), x

    def f_bwd(x, cot):
        g = jax.pure_callback(_vjp, grad_shape, x, cot, vmap_method="sequential")
        return (g.astype(x.dtype),)

    f.defvjp(f_fwd, f_bwd)
    return f
