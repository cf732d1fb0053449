"""Evaluation in kernels that write few arrays each.

On the 2-core AMD EPYC (AVX2) the benchmarks run on, an LLVM kernel that
writes more than about 8 arrays ran several times slower per array than one
that writes fewer: at 200k elements 8 outputs took 0.41 ms, 9 took 2.9 ms,
12 took 3.6-3.8 ms, and the same 12 as two kernels of 6 took 0.44 ms
(reading 16 arrays in one kernel: 0.35 ms).  Where the step falls moves with
the allocation history; its cause is not established (docs/field-notes.md).
:func:`evaluate` splits such an evaluation: later groups read what earlier
ones wrote and recompute only what is not among them.  Used where it
measured faster: the rasterizer's camera-space corners and depth planes (12
arrays; that kernel 3.9 -> 1.5 ms at 200k triangles, the 200k-triangle 512²
shaded frame 24.6 -> 22.4 ms on one thread).  Not for scatters: they are
per-lane stores on AVX2 whatever the grouping (the homogeneous clipper's 13
scatters as four kernels of at most 8 took longer than as two).
"""
from __future__ import annotations

import drjit as dr

WRITE_STREAMS = 8       # arrays written per kernel at most


def _leaves(value, out):
    if dr.is_array_v(value) and dr.depth_v(value) > 1:
        for i in range(len(value)):
            _leaves(value[i], out)
    elif dr.is_array_v(value):
        out.append(value)
    elif isinstance(value, (tuple, list)):
        for v in value:
            _leaves(v, out)
    return out


def evaluate(*values):
    """``dr.eval(*values)`` in kernels that write at most :data:`WRITE_STREAMS`
    arrays each, in the order given (put what the others are computed from
    first)."""
    pending, seen = [], set()
    for v in _leaves(values, []):
        if dr.is_jit_v(v) and v.state == dr.VarState.Unevaluated and v.index not in seen:
            seen.add(v.index)
            pending.append(v)
    if len(pending) <= WRITE_STREAMS:
        dr.eval(values)
        return
    for i in range(0, len(pending), WRITE_STREAMS):
        dr.eval(*pending[i:i + WRITE_STREAMS])
