"""raster.core.streams.evaluate: dr.eval of many arrays in kernels that write
at most WRITE_STREAMS arrays each, with the values of one dr.eval (numpy
computes the reference)."""
import drjit as dr
import mitsuba as mi
import numpy as np

from raster.core import streams


def _kernels():
    return [k for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]


def test_many_outputs_are_split_and_keep_their_values():
    rng = np.random.default_rng(7)
    a_np, b_np = rng.random(5000, np.float32), rng.random(5000, np.float32)
    a, b = mi.Float(a_np), mi.Float(b_np)
    dr.eval(a, b)
    p = mi.Point3f(a * 2.0, b - a, a * b)
    q = mi.Point3f(p.x + 1.0, p.y * p.z, -p.x)
    r = mi.Point3f(q.x * a, q.y + b, q.z - 3.0)
    extra = [p.x + q.y, r.z * 0.5, dr.sqrt(a + b)]
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
        dr.kernel_history()
        streams.evaluate(p, q, [r, extra])
        ks = _kernels()
    leaves = [p.x, p.y, p.z, q.x, q.y, q.z, r.x, r.y, r.z, *extra]
    assert all(v.state == dr.VarState.Evaluated for v in leaves)
    assert len(ks) >= 2 and max(k["output_count"] for k in ks) <= streams.WRITE_STREAMS
    px, py, pz = a_np * 2, b_np - a_np, a_np * b_np
    qx, qy, qz = px + 1, py * pz, -px
    ref = [px, py, pz, qx, qy, qz, qx * a_np, qy + b_np, qz - 3, px + qy, (qz - 3) * 0.5, np.sqrt(a_np + b_np)]
    for got, want in zip(leaves, ref):
        assert np.array_equal(np.asarray(got), want.astype(np.float32))


def test_few_outputs_are_one_kernel():
    a = dr.arange(mi.Float, 1000)
    dr.eval(a)
    outs = [a * k + 1.0 for k in range(2, 2 + streams.WRITE_STREAMS)]
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
        dr.kernel_history()
        streams.evaluate(*outs)
        ks = _kernels()
    assert len(ks) == 1 and ks[0]["output_count"] == streams.WRITE_STREAMS
