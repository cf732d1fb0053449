"""The command line in variants it cannot run in: one line and exit status 2,
not a traceback (each in a fresh process under RELIEF_VARIANT)."""
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

SCENE = """<scene version="3.0.0">
<sensor type="perspective"><transform name="to_world"><lookat origin="0,2,3.5" target="0,0,0" up="0,1,0"/></transform>
<film type="hdrfilm"><integer name="width" value="24"/><integer name="height" value="18"/></film></sensor>
<emitter type="point" id="bulb"><point name="position" x="0.5" y="3" z="0.5"/><rgb name="intensity" value="8"/></emitter>
<shape type="cube" id="box"><transform name="to_world"><scale value="0.3"/><translate y="0.3"/></transform></shape>
<shape type="rectangle" id="floor"><transform name="to_world"><rotate x="1" angle="-90"/><scale value="2"/></transform></shape>
</scene>
"""


def _relief(tmp_path, variant, *args):
    env = dict(os.environ, RELIEF_VARIANT=variant,
               PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "relief.cli", *args], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)


def _error_line(run):
    assert "Traceback" not in run.stderr, run.stderr[-3000:]
    lines = [l for l in run.stderr.splitlines() if "error:" in l]
    assert len(lines) == 1, run.stderr[-3000:]
    return lines[0]


def test_raster_commands_refuse_scalar_variant_in_one_line(tmp_path):
    """relief shadows went through raster.load, which had no variant check: a
    Dr.Jit traceback ('dtype.unravel(): input array size is not divisible...'),
    exit 1, where relief raster refused in one line."""
    (tmp_path / "s.xml").write_text(SCENE)
    for cmd, out in (("shadows", "areas.csv"), ("raster", "out.exr")):
        extra = ["--light", "0"] if cmd == "shadows" else []
        run = _relief(tmp_path, "scalar_rgb", cmd, "s.xml", *extra, "-o", out)
        line = _error_line(run)
        assert run.returncode == 2, (cmd, run.returncode, run.stderr[-3000:])
        assert line.startswith(f"relief {cmd}: error: raster: variant 'scalar_rgb' is not supported"), line
        assert not (tmp_path / out).exists()


def test_render_glass_in_scalar_variant_names_the_integrator(tmp_path):
    """The glass builder's integrator, relief_specular, renders in JIT variants
    only; Mitsuba stopped with 'set_samples_per_wavefront should not be used
    in scalar variants', which named neither."""
    run = _relief(tmp_path, "scalar_rgb", "render", "glass", "--spp", "1", "-o", "g.exr")
    line = _error_line(run)
    assert run.returncode == 2, run.stderr[-3000:]
    assert "integrator 'relief_specular'" in line and "scalar_rgb" in line and "JIT" in line, line
    assert not (tmp_path / "g.exr").exists()
