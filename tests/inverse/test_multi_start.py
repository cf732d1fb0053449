"""inverse.fit_bump_starts: fit_bump from each start, the one whose training
images match best (an unbiased two-render score) kept.  On a generated scene
with the true map among the starts, the kept fit is the one from the truth,
identical to a plain fit_bump from it (same seeds), and its held-out view
beats the flat start's (Mitsuba renders against Mitsuba targets)."""
import numpy as np
import mitsuba as mi
import pytest

import inverse
from inverse.fit_bump import psnr
from mitsuba_plugins import ReliefError
from scenes import bump_fit as bf

ITER = 30


def test_the_start_with_the_lowest_training_loss_is_kept():
    seed = int(np.random.SeedSequence().entropy % 10_000)
    kind = bf.MAP_KINDS[seed % len(bf.MAP_KINDS)]
    truth_scene, scene, truth, targets = bf.generated_case(seed, kind, res=32, height_res=16, target_spp=256)
    n, key = len(targets), bf.param_of(kind)
    sensors = list(range(n - 1))
    flat = np.array(mi.traverse(scene)[key])
    r = inverse.fit_bump_starts(scene, targets[:-1], key, starts=("current", truth), sensors=sensors,
                                iterations=ITER)
    kept = np.array(mi.traverse(scene)[key])
    # the same fits, one by one
    _, alone, _, _ = bf.generated_case(seed, kind, res=32, height_res=16, target_spp=1)
    from_truth = inverse.fit_bump(alone, targets[:-1], key, sensors=sensors, iterations=ITER, init=truth)
    truth_fit = np.array(mi.traverse(alone)[key])
    _, alone2, _, _ = bf.generated_case(seed, kind, res=32, height_res=16, target_spp=1)
    from_flat = inverse.fit_bump(alone2, targets[:-1], key, sensors=sensors, iterations=ITER)
    assert np.array_equal(np.array(mi.traverse(alone2)[key]).shape, flat.shape)
    assert np.allclose(kept, truth_fit, rtol=0, atol=1e-5), (kind, seed)      # float rounding between scenes
    assert r.renders == from_truth.renders + from_flat.renders + 2 * 2 * len(sensors)   # + the scoring renders
    assert "kept the start 'array 1'" in r.message
    held = lambda s: psnr(np.array(mi.render(s, sensor=n - 1, spp=64, seed=7)), targets[-1])
    assert held(scene) > held(alone2), (kind, seed)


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
