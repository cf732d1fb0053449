"""``relief fit ior``: outputs (results, plot, fitted render), checkpoint and
resume from the command line, clear errors."""
import json
import os

import mitsuba as mi
import numpy as np
import pytest

import inverse
import scenes
from inverse.fit_ior import METHODS
from relief import cmd_fit
from mitsuba_plugins import imageio
from relief.cli import main
from scenes.glass import ETA_KEY

inverse.register()


@pytest.fixture(scope="module")
def target_file(tmp_path_factory):
    img = np.array(mi.render(mi.load_dict(scenes.build("glass", res=32, spp=64, eta=1.5, builtin=True)), seed=9))
    path = str(tmp_path_factory.mktemp("t") / "target.exr")
    imageio.write_exr(path, img)
    return path


def _args(target, out, *extra):
    return ["fit", "ior", "glass", "--target", target, "--param", ETA_KEY, "--init", "1.3",
            "--spp", "4", "-o", out, *extra]


def test_fit_writes_results_plot_and_render_and_resumes(target_file, tmp_path, capsys):
    out = str(tmp_path / "fit")
    assert main(_args(target_file, out, "--method", "bfgs", "--max-steps", "2", "--checkpoint-every", "1")) == 0
    assert sorted(os.listdir(out)) == ["checkpoint.npz", "fit.exr", "fit.png", "loss.png", "results.json"]
    first = json.load(open(os.path.join(out, "results.json")))
    assert len(first["history"]) == 2 and first["method"] == "bfgs"
    assert imageio.read_exr(os.path.join(out, "fit.exr")).shape == (32, 32, 3)
    assert main(_args(target_file, out, "--method", "bfgs", "--max-steps", "4", "--checkpoint-every", "1",
                      "--resume")) == 0
    resumed = json.load(open(os.path.join(out, "results.json")))
    assert len(resumed["history"]) == 4
    assert resumed["history"][:2] == first["history"]
    assert "fit ior: glass.bsdf.eta = " in capsys.readouterr().out


def test_bad_target_is_a_clear_error(tmp_path, capsys):
    bad = str(tmp_path / "small.exr")
    imageio.write_exr(bad, np.zeros((8, 8, 3), np.float32))
    assert main(_args(bad, str(tmp_path / "o"))) == 2
    assert "target: expected an image of shape (32, 32, 3)" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "o")


def test_resume_without_checkpoint_is_a_clear_error(target_file, tmp_path, capsys):
    assert main(_args(target_file, str(tmp_path / "o"), "--resume")) == 2
    assert "no checkpoint to resume from" in capsys.readouterr().err


def test_cli_methods_are_the_fit_methods():
    assert cmd_fit.IOR_METHODS == METHODS


def test_cli_default_fit_equals_the_api_and_prints_its_status(target_file, tmp_path, capsys):
    out = str(tmp_path / "scan")
    assert main(["fit", "ior", "glass", "--target", target_file, "--param", ETA_KEY, "--init", "1.3",
                 "--spp", "4", "--max-steps", "5", "-o", out]) == 0
    printed = capsys.readouterr().out
    cli = json.load(open(os.path.join(out, "results.json")))
    api = inverse.fit_ior(mi.load_dict(scenes.build("glass")), imageio.read_exr(target_file), ETA_KEY,
                          init=1.3, spp=4, max_steps=5)
    assert cli["method"] == "scan" and cli["value"] == api.value
    assert cli["status"] == api.status == "budget" and "[budget]" in printed
    assert [h["value"] for h in cli["history"]] == [h["value"] for h in api.history]
    # the loss reported is that of the value, not of the last render
    assert cli["value"] != cli["history"][-1]["value"]
    assert cli["loss"] == [h["loss"] for h in cli["history"] if h["value"] == cli["value"]][-1]
    assert printed.rstrip().endswith(f"loss {cli['loss']:.4e} at {cli['value']:.6f})")


def test_loss_at_value_without_a_step_there_is_the_render_s_error():
    """Adam's value is one step past its last render: the error of the render there."""
    hist = [{"step": 1, "loss": 0.5, "value": 1.3}, {"step": 2, "loss": 0.1, "value": 1.5},
            {"step": 3, "loss": 0.4, "value": 1.7}]
    target = np.zeros((2, 2, 3), np.float32)
    at_step = inverse.FitResult(value=1.5, history=hist, final_image=np.full((2, 2, 3), 9.0))
    assert cmd_fit.loss_at_value(at_step, target) == 0.1
    past = inverse.FitResult(value=1.55, history=hist, final_image=np.full((2, 2, 3), 0.5, np.float32))
    assert cmd_fit.loss_at_value(past, target) == 0.25
