"""inverse.fit_bump_starts: fit_bump from each start, the one whose training
images match best (an unbiased two-render score) kept.  On a generated scene
with the true map among the starts (flat and truth), the kept texture is one
of the two plain fit_bump results (same seeds) and the one whose training
views match the targets best by 256-spp Mitsuba renders (Mitsuba targets)."""
import os

import numpy as np
import mitsuba as mi
import pytest

import inverse
from mitsuba_plugins import ReliefError
from scenes import bump_fit as bf

ITER = 30


def _emitter_order(scene):
    return [tuple(np.round(np.array(e.get_shape().bbox().center()), 4)) if e.get_shape() is not None
            else e.id() for e in scene.emitters()]


def _load_like(scene, seed, kind):
    """Another load of the fit's start scene with its emitters in ``scene``'s
    order: Mitsuba 3.9.1 orders three or more area lights differently from one
    load to the next (5 of 60 loads), which changes the noise and so the fit
    (docs/field-notes.md)."""
    for _ in range(50):
        _, alone, _, _ = bf.generated_case(seed, kind, res=32, height_res=16, target_spp=1)
        if _emitter_order(alone) == _emitter_order(scene):
            return alone
    raise AssertionError(f"seed {seed}: no load in 50 had the emitters' order of the first")


def test_the_start_that_fits_best_is_kept():
    seed = int(np.random.SeedSequence().entropy % 10_000)
    kind = bf.MAP_KINDS[seed % len(bf.MAP_KINDS)]
    truth_scene, scene, truth, targets = bf.generated_case(seed, kind, res=32, height_res=16, target_spp=256)
    n, key = len(targets), bf.param_of(kind)
    sensors = list(range(n - 1))
    r = inverse.fit_bump_starts(scene, targets[:-1], key, starts=("current", truth), sensors=sensors,
                                iterations=ITER)
    kept = np.array(mi.traverse(scene)[key])
    # the same fits, one by one
    fits = []
    for init in (None, truth):
        alone = _load_like(scene, seed, kind)
        fits.append((inverse.fit_bump(alone, targets[:-1], key, sensors=sensors, iterations=ITER, init=init),
                     alone, np.array(mi.traverse(alone)[key])))
    # the kept texture is one of the two fits (float rounding between scenes) ...
    assert any(np.allclose(kept, tex, rtol=0, atol=1e-5) for _, _, tex in fits), (kind, seed)
    assert r.renders == sum(f.renders for f, _, _ in fits) + 2 * 2 * len(sensors)   # + the scoring renders
    assert "kept the start" in r.message
    # ... and the one whose training views match the targets best, by 256-spp
    # Mitsuba renders at another seed (10 %: where the flat start reaches the
    # truth's basin the two nearly tie, and the score's renders at the fit's
    # spp cannot tell them apart: seed 3336 scored 8.37e-5 against 8.38e-5,
    # 5.6 % apart at 256 spp; 16 other random seeds: the better one each time).
    # Not the held-out view: at this size a fit from the truth can drift off
    # it there while matching the training views better (seed 7046: 31.36
    # against the flat start's 31.76 dB)
    def train_mse(s):
        return np.mean([np.mean((np.array(mi.render(s, sensor=i, spp=256, seed=11)) - targets[i]) ** 2)
                        for i in sensors])
    best = min(train_mse(alone) for _, alone, _ in fits)
    assert train_mse(scene) <= 1.10 * best, (kind, seed, train_mse(scene), best)


def test_bad_arguments_are_refused():
    _, scene, _, targets = bf.generated_case(3, "height", res=16, height_res=8, target_spp=4)
    key = bf.param_of("height")
    with pytest.raises(ReliefError, match="init"):
        inverse.fit_bump_starts(scene, targets, key, init="search")
    with pytest.raises(ReliefError, match="checkpoint"):
        inverse.fit_bump_starts(scene, targets, key, checkpoint="x.npz")
    with pytest.raises(ReliefError, match="starts"):
        inverse.fit_bump_starts(scene, targets, key, starts=())
    with pytest.raises(ReliefError, match="param"):
        inverse.fit_bump_starts(scene, targets, "plane.bsdf.nope", starts=("current",))


def test_cli_starts_equal_the_api(tmp_path, capsys):
    """``relief fit bump --starts current,search,START.exr`` gives the texture
    inverse.fit_bump_starts gives on the same scene, and says which start it
    kept; --starts with --resume is a clear error."""
    from relief.cli import main
    from mitsuba_plugins.imageio import read_exr, write_exr
    from scenes.export import export_xml
    seed = int(np.random.SeedSequence().entropy % 10_000)
    # one or two lights: the CLI and the API each load the file, and Mitsuba
    # 3.9.1 orders three or more area lights differently from one load to the
    # next (other noise, another fit: seed 934 failed so; docs/field-notes.md)
    lights = 1 + seed % 2
    d, truth = bf.generated(seed, "height", res=24, height_res=8, views=2, lights=lights)
    start_dict, _ = bf.generated(seed, "height", res=24, height_res=8, views=2, lights=lights,
                                 texture=bf.flat_texture("height", 8))
    truth_scene = mi.load_dict(d, optimize=False)
    targets = bf.render_targets(truth_scene, spp=64)[:2]
    xml = str(tmp_path / "scene.xml")
    export_xml(start_dict, xml)
    args = []
    for k in range(2):
        args += ["--target", str(tmp_path / f"v{k}.exr")]
        write_exr(args[-1], targets[k])
    start_file = str(tmp_path / "start.exr")
    write_exr(start_file, np.asarray(truth, np.float32))
    key = bf.param_of("height")
    out = str(tmp_path / "out")
    argv = ["fit", "bump", xml, *args, "--param", key, "--iterations", "6", "--sensors", "0,1",
            "--starts", f"current,search,{start_file}", "-o", out]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "kept the start" in printed
    got = read_exr(os.path.join(out, "texture.exr"))
    # loaded as the CLI loads it (relief.scene_args: Mitsuba's shape merging off;
    # merged, another scene: seed 8731 fitted another texture)
    scene = mi.load_file(xml, optimize=False)
    r = inverse.fit_bump_starts(scene, targets, key, starts=("current", "search", read_exr(start_file)),
                                iterations=6, sensors=[0, 1])
    assert np.allclose(got, r.value, rtol=0, atol=1e-5), seed
    assert main(argv + ["--resume"]) == 2
    assert "--starts" in capsys.readouterr().err
