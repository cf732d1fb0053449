"""An animated camera compiles nothing new: after a change of the sensor's
near_clip or x_fov (mi.traverse + update), the next frame's kernels are all
in Dr.Jit's kernel cache (the camera's constants enter them as opaque values,
not literals), for the plain frame, shadow maps and both volume methods.
The values are drawn at random each run, so the on-disk kernel cache cannot
hold a kernel baked for them; the second of two changes is checked (the
first runs the scene import's refresh path, whose kernels a cold cache
compiles once)."""
import random

import drjit as dr
import mitsuba as mi
import pytest

import raster

from _rayref import T, diffuse, scene, sensor
from _shadowref import point

FRAMES = {"plain": {}, "map": {"shadows": "map"}, "zpass": {"shadows": "volume-zpass"},
          "zfail": {"shadows": "volume-zfail"}}


def _scene():
    return scene({"floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(2),
                            "bsdf": diffuse((0.7,) * 3)},
                  "box": {"type": "cube", "to_world": T().translate([0, 0.3, 0]).scale(0.3),
                          "bsdf": diffuse((0.6, 0.4, 0.3))},
                  "light": point((1.0, 3.0, 1.5), 12.0)},
                 sensor(origin=(0.5, 1.5, 3.0), target=(0, 0.2, 0), res=(32, 24)))


def _compiled(fn):
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
        dr.kernel_history()
        dr.eval(fn().color)
        return [k for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT and not k["cache_hit"]]


def _compiled_after_second_change(sc, frame, key, draw):
    """(value, kernels compiled by the frame after the second of two changes
    of ``key`` to values ``draw()`` gives)."""
    params = mi.traverse(sc)
    render = lambda: raster.render(sc, **FRAMES[frame])
    dr.eval(render().color)
    for _ in range(2):      # the first change runs the import's refresh path once (its own kernels)
        value = draw()
        params[key] = value
        params.update()
        dr.eval()          # Mitsuba's own update of the sensor compiles a kernel of its own
        new = _compiled(render)
    return value, new


def _near():
    return random.uniform(0.011, 0.05)


@pytest.mark.parametrize("frame", list(FRAMES))
@pytest.mark.parametrize("key", ["sensor.near_clip", "sensor.x_fov"])
def test_a_camera_change_compiles_nothing(frame, key):
    draw = _near if key.endswith("near_clip") else (lambda: random.uniform(35.0, 50.0))
    value, new = _compiled_after_second_change(_scene(), frame, key, draw)
    assert not new, f"{frame}: {key} = {value}: {len(new)} kernels compiled " \
                    f"(sizes {[k['size'] for k in new]})"


@pytest.mark.parametrize("frame", ["plain", "map"])
def test_an_orthographic_near_change_compiles_nothing(frame):
    ortho = {"type": "orthographic",
             "to_world": T().look_at(origin=[0.5, 1.5, 3.0], target=[0, 0.2, 0], up=[0, 1, 0]).scale([1.5, 1.5, 1]),
             "film": {"type": "hdrfilm", "width": 32, "height": 24, "rfilter": {"type": "box"}},
             "sampler": {"type": "independent", "sample_count": 4}}
    sc = scene({"floor": {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(2),
                          "bsdf": diffuse((0.7,) * 3)},
                "light": point((1.0, 3.0, 1.5), 12.0)}, ortho)
    _, new = _compiled_after_second_change(sc, frame, "sensor.near_clip", _near)
    assert not new
