"""inverse.fit_bump: the fit with its defaults against targets rendered by
Mitsuba from the true map, on scenes generated at random
(scenes.bump_fit.generated: height, tilt and normal maps, slopes up to 50°,
1-3 point or area lights, 2-4 views with background around the plane,
roughness 0.1-0.5), scored on a view held out of the fit against the true
map's own score; its gradient against central finite differences;
checkpoint + resume against an uninterrupted run; bad input; the ``relief
fit bump`` command.

Generated case (CI time): 48² images, a 16² map, targets at 1024 spp, the
held-out view scored at 256 spp.
"""
import os

import mitsuba as mi
import numpy as np
import pytest

import inverse
from inverse.fit_bump import Objective, Level, interp_matrix, psnr, smoothness_term
from mitsuba_plugins import ReliefError
from scenes import bump_fit as bf

RES, HRES, TILES = 32, 16, 3
PARAM = bf.PARAM
GEN_RES, GEN_HRES, EVAL_SPP = 48, 16, 256


def _scene(heights, bsdf="relief_bumpmap", **kw):
    return mi.load_dict(bf.bump_fit(res=RES, height_res=HRES, heights=heights, tiles=TILES, bsdf=bsdf, **kw))


@pytest.fixture(scope="module")
def targets():
    truth = _scene("smooth")
    return bf.render_targets(truth, spp=1024)


def _generated_case(kind, seed):
    """A random scene of scenes.bump_fit.generated at test size: the truth
    scene (targets, 1024 spp) and the fit's scene starting flat."""
    truth_scene, start, _, targets = bf.generated_case(seed, kind, res=GEN_RES, height_res=GEN_HRES)
    return truth_scene, start, targets, len(targets)


def test_default_fit_on_generated_scenes():
    """Defaults only, scored on the held-out view against the true map's own
    PSNR (same seed, same spp). The issue's goal (within 1.5 dB of the true
    map) is NOT reached yet (README: measured gaps, 14 dB on the issue's case;
    a tilt map at this size moved 26.5 -> 27.9 dB of 41.6, and a normal map
    with seed 1331 went from 27.7 to 26.8 dB: the held-out view does not
    always improve); this checks only what holds: the fit lowers its own
    training loss, the held-out view stays below the true map's, and the
    result says that it ran its budget.  One case per run (CI time): the map
    kind (height, tilt, normal) is drawn with the scene."""
    seed = int(np.random.SeedSequence().entropy % 10_000)
    kind = bf.MAP_KINDS[seed % len(bf.MAP_KINDS)]
    truth_scene, scene, targets, n = _generated_case(kind, seed)
    param = bf.param_of(kind)

    def held_out(s):
        return psnr(np.array(mi.render(s, sensor=n - 1, spp=EVAL_SPP, seed=77)), targets[-1])
    start = held_out(scene)
    result = inverse.fit_bump(scene, targets[:-1], param, sensors=list(range(n - 1)))
    ceiling, got = held_out(truth_scene), held_out(scene)
    assert got < ceiling + 1.0, (kind, seed, start, got, ceiling, result.message)
    assert result.history[-1]["loss"] < result.history[0]["loss"], (kind, seed, result.message)
    assert result.status == "budget" and not result.converged
    assert len(result.history) == 200 and result.renders == 200 * (n - 1)
    # the fitted texture is left in the scene
    assert np.allclose(np.array(mi.traverse(scene)[param]), result.value)


@pytest.mark.parametrize("backend", ["mitsuba", "raster"])
def test_gradient_matches_central_differences(targets, backend):
    scene = _scene("flat")
    truth = bf.smooth_heights(HRES)[..., None]
    h = (0.6 * truth + 0.2 * np.roll(truth, 3, axis=1)).astype(np.float32)
    obj = Objective(scene, PARAM, targets[:2], [0, 1], backend=backend, spp=16, same_seed=True, raster_spp=4)
    _, g, _ = obj.evaluate(h, iteration=3)
    eps = 2e-3
    for flat_index in np.argsort(-np.abs(g).ravel())[:2]:
        idx = np.unravel_index(flat_index, g.shape)
        hp, hm = h.copy(), h.copy()
        hp[idx] += eps
        hm[idx] -= eps
        fd = (obj.evaluate(hp, 3, grad=False)[0] - obj.evaluate(hm, 3, grad=False)[0]) / (2 * eps)
        assert abs(g[idx] - fd) <= 0.02 * abs(fd), (idx, g[idx], fd)   # measured: 0.02 %


@pytest.mark.parametrize("kind, backend", [("tilt", "mitsuba"), ("normal", "mitsuba"), ("tilt", "raster")])
def test_gradient_of_every_view_reaches_three_channel_maps(kind, backend):
    """The fit's gradient over all its views (one backward pass per view)
    against central differences of the same loss, along a random direction:
    Dr.Jit pads 3-channel texture data once per update, and a backward pass
    cut that copy from the texels, so every view after the first added
    nothing (the 3-view gradient was the first view's over 3)."""
    seed = int(np.random.SeedSequence().entropy % 10_000)
    rng = np.random.default_rng(seed)
    truth_dict, truth = bf.generated(seed, kind, res=GEN_RES, height_res=GEN_HRES, views=3)
    scene = mi.load_dict(truth_dict, optimize=False)
    targets = [np.array(mi.render(scene, sensor=i, spp=16, seed=1000 + i)) for i in range(3)]
    obj = Objective(scene, bf.param_of(kind), targets, [0, 1, 2], backend=backend, spp=16, same_seed=True)
    x = 0.5 * (truth + bf.flat_texture(kind, GEN_HRES)).astype(np.float64)
    d = rng.standard_normal(x.shape)
    if kind == "tilt":
        d[..., 2] = 0.0       # relief_bumpmap reads r and g only
    _, g, _ = obj.evaluate(x.astype(np.float32), iteration=1)
    eps = 1e-3
    fd = (obj.evaluate((x + eps * d).astype(np.float32), 1, grad=False)[0]
          - obj.evaluate((x - eps * d).astype(np.float32), 1, grad=False)[0]) / (2 * eps)
    # Measured against the sum of |g_i d_i| (the directional derivative's
    # size without cancellation; relative to |fd| a direction nearly across the
    # gradient failed at 2 %: seed 5364, fd 1.5e-6, 26 % off, 1e-4 of that
    # sum): at most 1e-4 of it over 6 seeds x 3 cases; without the fix
    # 7e-3 to 0.18 (9 cases, 3 seeds)
    gd, size = np.sum(g * d), np.sum(np.abs(g * d))
    assert abs(gd - fd) <= 2e-3 * size, (kind, backend, seed, gd, fd, size)


def test_parametrisation_adjoint_and_smoothness_gradient():
    rng = np.random.default_rng(0)
    lvl = Level((5, 7), (16, 12), lam=3.0)
    z = rng.standard_normal((5, 7, 2))
    g = rng.standard_normal((16, 12, 2))
    # <M z, g> = <z, M^T g>
    assert np.isclose(np.sum(lvl.forward(z) * g), np.sum(z * lvl.adjoint(g)))
    assert np.allclose(lvl.coarse_of(lvl.latent_of(z)), z)
    # upsampling reproduces constants and linear ramps between texel centres
    A = interp_matrix(16, 4)
    assert np.allclose(A.sum(1), 1.0)
    h = rng.standard_normal((6, 5, 1))
    v, gr = smoothness_term(h)
    e = np.zeros_like(h)
    e[2, 3, 0] = 1e-6
    fd = (smoothness_term(h + e)[0] - smoothness_term(h - e)[0]) / 2e-6
    assert np.isclose(gr[2, 3, 0], fd, rtol=1e-5)


def test_checkpoint_resume_equals_uninterrupted(tmp_path, targets):
    kw = dict(sensors=[0, 1], iterations=6, lr=0.1, levels=2, spp=8)
    full = inverse.fit_bump(_scene("flat"), targets[:2], PARAM, **kw)
    ck = str(tmp_path / "bump.npz")

    class Interrupt(Exception):
        pass

    def stop(entry):
        if entry["step"] == 4:
            raise Interrupt

    # the checkpoint of step 3 lies on the stage boundary (3 + 3 iterations)
    with pytest.raises(Interrupt):
        inverse.fit_bump(_scene("flat"), targets[:2], PARAM, checkpoint=ck, checkpoint_every=3,
                         on_step=stop, **kw)
    resumed = inverse.fit_bump(_scene("flat"), targets[:2], PARAM, checkpoint=ck, checkpoint_every=3,
                               resume=True, **kw)
    assert len(resumed.history) == 6
    assert resumed.renders == full.renders
    scale = float(np.abs(full.value).max())
    assert np.allclose(resumed.value, full.value, rtol=0, atol=1e-4 * scale)
    assert np.allclose([h["loss"] for h in resumed.history], [h["loss"] for h in full.history], rtol=1e-4)
    # a checkpoint of another fit is refused
    with pytest.raises(ReliefError, match="another fit"):
        inverse.fit_bump(_scene("flat"), targets[:2], PARAM, checkpoint=ck, resume=True,
                         **{**kw, "lr": 0.2})


@pytest.fixture(scope="module")
def small_scene():
    return _scene("flat", views=2, held_out=False)


def _bad(scene, targets, param=PARAM, match=None, **kw):
    before = np.array(mi.traverse(scene)[PARAM]).copy()
    with pytest.raises(ReliefError, match=match):
        inverse.fit_bump(scene, targets, param, iterations=2, **kw)
    # nothing was written into the scene (no work done)
    assert np.array_equal(np.array(mi.traverse(scene)[PARAM]), before)


def test_bad_input(small_scene):
    ok = [np.zeros((RES, RES, 3), np.float32)] * 2
    _bad(small_scene, [np.zeros((RES, RES + 1, 3), np.float32)] * 2, match="shape")
    _bad(small_scene, [np.zeros((RES, RES, 4), np.float32)] * 2, match="3 channels")
    nan = np.zeros((RES, RES, 3), np.float32)
    nan[3, 4, 1] = np.nan
    _bad(small_scene, [ok[0], nan], match=r"target 1: 1 values are NaN or inf \(first at pixel \(3, 4\)\)")
    inf = np.zeros((RES, RES, 3), np.float32)
    inf[0, 0, 0] = np.inf
    _bad(small_scene, [inf, ok[0]], match="NaN or inf")
    _bad(small_scene, ok[:1], match="one image per sensor")
    _bad(small_scene, ok, param="plane.bsdf.nested_texture.nope", match="not in the scene's mi.traverse keys")
    _bad(small_scene, ok, param="plane.bsdf.scale", match="not differentiable")
    _bad(small_scene, ok, param="plane.bsdf.nested_bsdf.reflectance.value",
         match="not a differentiable float texture data array")
    _bad(small_scene, ok, param="plane.to_world", match="not a differentiable float texture data array")
    _bad(small_scene, ok, match="backend", backend="opengl")
    _bad(small_scene, ok, match="lr", lr=-1.0)
    _bad(small_scene, ok, match="sensors", sensors=[0, 5])
    _bad(small_scene, ok, match="init", init=np.zeros((3, 3)))
    _bad(small_scene, ok, match="init .nope.: expected one of current, search", init="nope")
    _bad(small_scene, ok, match="checkpoint path", checkpoint_every=2)


def test_cli_fit_bump(tmp_path, targets):
    from relief.cli import main
    from mitsuba_plugins.imageio import read_exr, write_exr
    from scenes.export import export_xml
    xml = str(tmp_path / "scene.xml")
    export_xml(bf.bump_fit(res=RES, height_res=HRES, heights="flat", tiles=TILES, views=2, held_out=False), xml)
    paths = []
    for k in range(2):
        paths += ["--target", str(tmp_path / f"v{k}.exr")]
        write_exr(paths[-1], targets[k])
    out = str(tmp_path / "out")
    argv = ["fit", "bump", xml, *paths, "--param", PARAM, "--iterations", "4", "--lr", "0.1",
            "--levels", "2", "-o", out, "--checkpoint-every", "2"]
    assert main(argv) == 0
    tex = read_exr(os.path.join(out, "texture.exr"))
    assert tex.shape == (HRES, HRES, 1) and np.isfinite(tex).all() and np.abs(tex).max() > 0
    for name in ("loss.png", "results.json", "view0.exr", "view1.png", "checkpoint.npz"):
        assert os.path.isfile(os.path.join(out, name)), name
    # resuming a finished fit changes nothing
    assert main(argv + ["--resume"]) == 0
    assert np.array_equal(read_exr(os.path.join(out, "texture.exr")), tex)
    # bad input: a target of the wrong size, before any work
    write_exr(str(tmp_path / "small.exr"), np.zeros((8, 8, 3), np.float32))
    bad = ["fit", "bump", xml, "--target", str(tmp_path / "small.exr"), "--target", paths[1],
           "--param", PARAM, "-o", str(tmp_path / "bad")]
    assert main(bad) == 2
    assert not os.path.exists(os.path.join(str(tmp_path / "bad"), "texture.exr"))
