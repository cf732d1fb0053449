"""inverse.fit_ior: eta recovered from a target that Mitsuba's built-in
dielectric rendered (path tracer, another seed, more samples), checkpoint +
resume equal to an uninterrupted fit, and bad input refused before any
render."""
import mitsuba as mi
import numpy as np
import pytest

import inverse
import scenes
from inverse.jax_bridge import DrJitRenderer
from mitsuba_plugins import ReliefError
from scenes.glass import ETA_KEY

inverse.register()
TRUE_ETA = 1.52
RES = 32


@pytest.fixture(scope="module")
def target():
    ref = mi.load_dict(scenes.build("glass", res=RES, spp=256, eta=TRUE_ETA, builtin=True))
    return np.array(mi.render(ref, seed=11))


def _fit_scene(spp=32):
    return mi.load_dict(scenes.build("glass", res=RES, spp=spp, eta=1.3), optimize=False)


@pytest.mark.parametrize("method", ["lm", "bfgs"])
def test_recovers_eta_of_builtin_dielectric_target(target, method):
    r = inverse.fit_ior(_fit_scene(), target, ETA_KEY, init=1.3, method=method)
    assert abs(r.value - TRUE_ETA) < 0.005, r
    assert r.renders <= 20
    assert r.converged
    assert len(r.history) >= 2 and r.history[-1]["loss"] < 0.2 * r.history[0]["loss"]
    assert r.final_image.shape == target.shape


def test_adam_baseline_moves_towards_the_answer(target):
    r = inverse.fit_ior(_fit_scene(), target, ETA_KEY, init=1.3, method="adam", max_steps=8, lr=0.02)
    assert r.renders == 8 and len(r.history) == 8
    assert abs(r.value - TRUE_ETA) < abs(1.3 - TRUE_ETA) - 0.1


@pytest.mark.parametrize("method", ["bfgs", "adam"])
def test_checkpoint_and_resume_equal_an_uninterrupted_fit(target, tmp_path, method):
    scene = _fit_scene(spp=8)
    kw = dict(init=1.3, method=method, max_steps=6)
    full = inverse.fit_ior(scene, target, ETA_KEY, **kw)
    ck = str(tmp_path / "fit.npz")
    # "interrupted" after 3 steps (checkpoint every 2, and the last one at the end)
    part = inverse.fit_ior(scene, target, ETA_KEY, **{**kw, "max_steps": 3}, checkpoint=ck, checkpoint_every=2)
    assert len(part.history) == 3
    resumed = inverse.fit_ior(scene, target, ETA_KEY, **kw, checkpoint=ck, checkpoint_every=2, resume=True)
    assert resumed.value == full.value
    assert [h["value"] for h in resumed.history] == [h["value"] for h in full.history]
    assert [h["loss"] for h in resumed.history] == [h["loss"] for h in full.history]
    assert resumed.renders == full.renders


def test_resume_refuses_another_fit(target, tmp_path):
    ck = str(tmp_path / "fit.npz")
    inverse.fit_ior(_fit_scene(spp=8), target, ETA_KEY, init=1.3, method="adam", max_steps=1,
                    checkpoint=ck, checkpoint_every=1)
    with pytest.raises(ReliefError, match="checkpoint of another fit"):
        inverse.fit_ior(_fit_scene(spp=8), target, ETA_KEY, init=1.4, method="adam", max_steps=2,
                        checkpoint=ck, resume=True)


@pytest.fixture
def no_render(monkeypatch):
    def fail(*a, **k):
        raise AssertionError("rendered before the input was checked")
    for name in ("primal", "primal_and_jacobian", "vjp"):
        monkeypatch.setattr(DrJitRenderer, name, fail)


def _bad(target):
    nan = target.copy()
    nan[3, 4, 1] = np.nan
    inf = target.copy()
    inf[0, 0, 0] = np.inf
    return [
        (dict(target=target[:, :-1]), r"target: expected an image of shape \(32, 32, 3\)"),
        (dict(target=target[..., :2]), r"target: expected an image of shape \(32, 32, 3\).*3 channels"),
        (dict(target=nan), r"target: 1 values are NaN or inf \(first at pixel \(3, 4\)\)"),
        (dict(target=inf), "target: 1 values are NaN or inf"),
        (dict(param="glass.bsdf.etta"), "not in the scene"),
        (dict(param="env.data"), "expected a single scalar"),
        (dict(param="sensor.near_clip"), "not differentiable"),
        (dict(method="newton"), "method 'newton': expected one of lm, bfgs, adam"),
        (dict(init=-1.0), "init: expected an eta > 0"),
        (dict(init=float("nan")), "init: expected an eta > 0"),
        (dict(resume=True), "checkpoint path is needed"),
    ]


def test_bad_input_is_refused_before_any_render(target, no_render):
    scene = _fit_scene(spp=4)
    for change, match in _bad(target):
        kw = dict(target=target, param=ETA_KEY, init=1.3, method="lm") | change
        with pytest.raises(ReliefError, match=match):
            inverse.fit_ior(scene, kw.pop("target"), kw.pop("param"), **kw)


def test_builtin_dielectric_eta_is_refused(target, no_render):
    builtin = mi.load_dict(scenes.build("glass", res=RES, builtin=True))
    with pytest.raises(ReliefError, match="not differentiable.*relief_dielectric"):
        inverse.fit_ior(builtin, target, ETA_KEY, init=1.3)
