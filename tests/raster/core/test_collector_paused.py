"""A frame whose lights each call the BSDF, traced while an earlier scene's
BSDF becomes garbage that only Python's cyclic collector frees.  Under Dr.Jit
1.5 a collection in the middle of the trace changes the number of live BSDF
instances between the lights' calls, which emits one target function twice and
aborts the process (mitsuba_plugins.tracing); raster.render pauses the
collector while it traces.  Run in a fresh process: the failure is an abort."""
import os
import subprocess
import sys

import mitsuba_plugins

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

CODE = r'''
import gc, sys
import numpy as np, mitsuba as mi, mitsuba_plugins
mitsuba_plugins.register(sys.argv[1])
sys.path.insert(0, sys.argv[2])
import raster
from _envref import direct_at_centres
rng = np.random.default_rng(int(sys.argv[3]))
def bsdf():
    return {"type": "principled", "base_color": {"type": "rgb", "value": rng.uniform(0.2, 0.9, 3).tolist()},
            "roughness": float(rng.uniform(0.2, 0.8)), "metallic": float(rng.uniform(0, 1))}
bulb = rng.uniform([-2, 0.5, 2], [2, 2, 4]).tolist()
light = lambda: {"type": "point", "position": bulb, "intensity": {"type": "rgb", "value": 3.0}}
sc = mi.load_dict({"type": "scene", "integrator": {"type": "direct"},
    "sensor": {"type": "perspective", "fov": 30,
               "to_world": mi.ScalarTransform4f().look_at([0, 0, 4], [0, 0, 0], [0, 1, 0]),
               "film": {"type": "hdrfilm", "width": 12, "height": 10, "rfilter": {"type": "box"}}},
    "ball": {"type": "sphere", "bsdf": bsdf()},
    "l0": light(), "l1": light()})     # one place: Mitsuba's choice of light is then exact
old = [mi.load_dict(bsdf())]
old.append(old)                        # garbage only the cyclic collector frees
calls = []
def visibility(light, k, si, ds):      # called while the frame is traced, between the lights
    global old
    calls.append(k)
    if len(calls) == 1:
        old = None
        gc.set_threshold(1)
        garbage = [[] for _ in range(1000)]    # allocations: the collector would run now
    return mi.Float(1.0)
ours = np.asarray(raster.render(sc, shading="bsdf", visibility=visibility).color)
gc.set_threshold(700)
ref = direct_at_centres(sc, spp=1)
scale = max(float(ref.max()), 1e-3)
print("ERR", float(np.abs(ours - ref).max() / scale), len(calls))
'''


def test_frame_traced_while_an_earlier_bsdf_becomes_garbage():
    variant = mitsuba_plugins.requested_variant()
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    seed = int.from_bytes(os.urandom(2), "little")
    r = subprocess.run([sys.executable, "-c", CODE, variant, os.path.join(ROOT, "tests", "raster"), str(seed)],
                       cwd=ROOT, env=env, capture_output=True, text=True)
    assert r.returncode == 0, (seed, r.returncode, r.stderr[-600:])
    err, calls = r.stdout.split("ERR")[1].split()
    assert int(calls) == 2, calls
    assert float(err) <= 1e-5, (seed, err)
