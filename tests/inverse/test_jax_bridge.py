"""The JAX <-> Dr.Jit bridge: JAX transformations of a render give what
Dr.Jit's own forward and reverse modes give, inside jit and while_loop; the
environment's scale, which the image is linear in, checks the Jacobian
analytically."""
import jax
import jax.numpy as jnp
import mitsuba as mi
import numpy as np
import pytest

import inverse
import scenes
from inverse.jax_bridge import DrJitRenderer, jvp_function, vjp_function
from mitsuba_plugins import ReliefError
from scenes.glass import ETA_KEY

inverse.register()
KEYS = [ETA_KEY, "env.scale"]
X0 = np.array([1.5, 1.0], dtype=np.float32)


@pytest.fixture(scope="module")
def renderer():
    scene = mi.load_dict(scenes.build("glass", res=8, spp=16), optimize=False)
    return DrJitRenderer(scene, KEYS, seed=3)


def test_primal_and_jacobian_one_pass_per_parameter(renderer):
    n0 = renderer.renders
    img, jac = renderer.primal_and_jacobian(X0)
    assert renderer.renders - n0 == 2
    assert img.shape == (8, 8, 3) and jac.shape == (8, 8, 3, 2)
    # same seed: the primal of the forward pass is the plain render
    assert np.array_equal(img, DrJitRenderer(renderer.scene, KEYS, seed=3).primal(X0))
    # the image is linear in the environment's scale: d img / d scale = img / scale
    assert np.allclose(jac[..., 1], img / X0[1], rtol=1e-4, atol=1e-6)
    # a repeated point is not rendered again
    renderer.primal_and_jacobian(X0)
    assert renderer.renders - n0 == 2


def test_custom_jvp_under_jit_jacfwd_jacrev_grad(renderer):
    f = jvp_function(renderer)
    img, jac = renderer.primal_and_jacobian(X0 + np.float32(0.01))
    x = jnp.asarray(X0 + np.float32(0.01))
    assert np.allclose(jax.jit(f)(x), img)
    assert np.allclose(jax.jit(jax.jacfwd(f))(x), jac, rtol=1e-5, atol=1e-7)
    assert np.allclose(jax.jacrev(f)(x), jac, rtol=1e-5, atol=1e-7)
    target = jnp.asarray(img) * 0.9
    loss = lambda x: jnp.mean((f(x) - target) ** 2)
    g = jax.grad(loss)(x)
    expected = 2 * np.mean((img - np.asarray(target))[..., None] * jac, axis=(0, 1, 2))
    assert np.allclose(g, expected, rtol=1e-4)


def test_inside_while_loop(renderer):
    f = jvp_function(renderer)
    target = jnp.asarray(renderer.primal(np.array([1.5, 0.8], np.float32)))
    loss = lambda x: jnp.mean((f(x) - target) ** 2)

    @jax.jit
    def descend(x):
        def body(c):
            i, x = c
            return i + 1, x - jnp.array([0.0, 0.5]) * jax.grad(loss)(x) / (jnp.mean(target ** 2) + 1e-6)
        return jax.lax.while_loop(lambda c: c[0] < 3, body, (0, x))[1]

    x = descend(jnp.asarray(X0))
    assert abs(float(x[1]) - 0.8) < abs(1.0 - 0.8)          # moved towards the target's scale
    assert float(x[0]) == pytest.approx(1.5)                # eta held (zero step)


def test_custom_vjp_matches_forward_mode(renderer):
    fv, fj = vjp_function(renderer), jvp_function(renderer)
    x = jnp.asarray(X0 - np.float32(0.02))
    target = jnp.asarray(renderer.primal(X0))
    loss = lambda f: (lambda x: jnp.sum((f(x) - target) ** 2))
    gv = jax.jit(jax.grad(loss(fv)))(x)
    gj = jax.grad(loss(fj))(x)
    assert np.allclose(gv, gj, rtol=1e-3, atol=1e-6)
    with pytest.raises(TypeError):
        jax.jacfwd(fv)(x)                                   # reverse mode only


def test_bad_keys_are_clear_errors(renderer):
    with pytest.raises(ReliefError, match="not in the scene"):
        DrJitRenderer(renderer.scene, ["glass.bsdf.etaa"])
    with pytest.raises(ReliefError, match="sensor.near_clip.*not differentiable"):
        DrJitRenderer(renderer.scene, ["sensor.near_clip"])
    builtin = mi.load_dict(scenes.build("glass", res=8, builtin=True))
    with pytest.raises(ReliefError, match="NonDifferentiable.*relief_dielectric"):
        DrJitRenderer(builtin, [ETA_KEY])
