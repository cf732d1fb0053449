"""Every numeric option of every subcommand is range-checked before anything
is loaded or rendered: one line naming the option and the expected range,
exit status 2, nothing written. The scene and target named here do not
exist, so a check that came after loading would report them instead."""
import pytest

from relief.cli import main

SCENE = "no_such_scene.xml"
FIT = ["--target", "no_such_target.exr", "--param", "glass.bsdf.eta"]
IOR = ["fit", "ior", SCENE, *FIT, "--init", "1.3"]
BUMP = ["fit", "bump", SCENE, *FIT]
FIT_SCENE = ["fit", "scene", SCENE, "--target", "no_such_target.exr", "--fit", "lamp.position=value"]

CASES = [
    (["render", SCENE, "--spp", "0"], "--spp: expected an integer >= 1, got 0"),
    (["render", SCENE, "--seed", "-1"], "--seed: expected an integer in [0, 4294967295], got -1"),
    (["demo", "--spp", "-4"], "--spp: expected an integer >= 1, got -4"),
    (["raster", SCENE, "--spp", "2"], "--spp: expected a square number (1, 4, 9, ...) >= 1, got 2"),
    (["raster", SCENE, "--sensor", "-1"], "--sensor: expected an integer >= 0, got -1"),
    (["raster", SCENE, "--cubemap-size", "0"], "--cubemap-size: expected an integer >= 1, got 0"),
    (["raster", SCENE, "--shadow-map-size", "0"], "--shadow-map-size: expected an integer in [1, "),
    (["raster", SCENE, "--pcf", "2"], "--pcf: expected an odd integer >= 1, got 2"),
    (["raster", SCENE, "--shadow-bias", "nan"], "--shadow-bias: expected a finite number >= 0, got nan"),
    (["shadows", SCENE, "--light", "-1"], "--light: expected an integer >= 0, got -1"),
    (IOR + ["--max-steps", "0"], "--max-steps: expected an integer >= 1, got 0"),
    (IOR + ["--max-steps", "-5"], "--max-steps: expected an integer >= 1, got -5"),
    (IOR + ["--xtol", "-1"], "--xtol: expected a finite number > 0, got -1.0"),
    (IOR + ["--method", "adam", "--lr", "-1"], "--lr: expected a finite number > 0, got -1.0"),
    (IOR + ["--spp", "0"], "--spp: expected an integer >= 1, got 0"),
    (IOR + ["--seed", "-3"], "--seed: expected an integer in [0, 4294967295], got -3"),
    (IOR + ["--max-depth", "0"], "--max-depth: expected an integer >= 1, got 0"),
    (IOR + ["--checkpoint-every", "-1"], "--checkpoint-every: expected an integer >= 0, got -1"),
    (IOR + ["--bounds", "1.0", "inf"], "--bounds: expected two finite numbers 0 < LO < HI, got 1.0 inf"),
    (["fit", "ior", SCENE, *FIT, "--init", "nan"], "--init: expected a finite number > 0, got nan"),
    (BUMP + ["--spp", "0"], "--spp: expected an integer >= 1, got 0"),
    (BUMP + ["--max-steps", "0"], "--max-steps: expected an integer >= 1, got 0"),
    (BUMP + ["--iterations", "0"], "--iterations: expected an integer >= 1, got 0"),
    (BUMP + ["--lr", "0"], "--lr: expected a finite number > 0, got 0.0"),
    (BUMP + ["--smoothness", "-1"], "--smoothness: expected a finite number >= 0, got -1.0"),
    (BUMP + ["--backend", "raster", "--raster-spp", "2"], "--raster-spp: expected a square number"),
    (FIT_SCENE + ["--iterations", "0"], "--iterations: expected an integer >= 1, got 0"),
    (FIT_SCENE + ["--lr", "-1"], "--lr: expected a finite number > 0, got -1.0"),
    (FIT_SCENE + ["--spp", "3"], "--spp: expected a square number (1, 4, 9, ...) >= 1, got 3"),
]


@pytest.mark.parametrize("argv, message", CASES, ids=[" ".join(a[:1] + a[-2:]) for a, _ in CASES])
def test_bad_number_is_one_line_before_loading(argv, message, tmp_path, capsys):
    out = tmp_path / "out"
    # -o is a file for render, raster and shadows, a folder for demo and the fits
    dest = {"render": out / "o.exr", "raster": out / "o.exr", "shadows": out / "o.csv"}.get(argv[0], out)
    assert main(argv + ["-o", str(dest)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"relief {argv[0]}: error: {message}"), err
    assert not out.exists()


def test_every_seed_in_range_renders(tmp_path):
    """The passes' seeds wrap at 2^32 (Mitsuba's UInt32) instead of overflowing."""
    out = tmp_path / "r.exr"
    assert main(["render", "glass", "--spp", "1", "--seed", "4294967295", "-o", str(out)]) == 0
    assert out.is_file()


@pytest.mark.parametrize("command", ["render", "raster"])
def test_bad_output_type_is_refused_before_loading(command, tmp_path, capsys):
    """An output that is neither .exr nor .png (render found it out after rendering)."""
    out = tmp_path / "x.txt"
    assert main([command, SCENE, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"relief {command}: error: {out}: expected an output file ending in .exr or .png"), err
