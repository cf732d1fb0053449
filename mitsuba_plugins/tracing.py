"""Tracing a kernel while Mitsuba objects may be freed.

Dr.Jit 1.5 records a virtual call (``bsdf.eval`` through ``mi.BSDFPtr``) over
every instance of its class alive when the call is traced, and names each
target function by the hash of its body.  A body traced once in a call with
several live instances (an indirect callable) and again, after the others were
freed, in a call with one (a direct callable) is emitted twice under one name:
LLVM rejects the kernel ("invalid redefinition of function") and the process
aborts.  Instances of an earlier scene are often freed by Python's cyclic
collector, which runs whenever relief's Python code allocates, so a frame whose
lights each call the BSDF could abort at random.  Tracing with the collector
paused keeps the set of instances fixed for the whole trace.
"""
from __future__ import annotations

import contextlib
import functools
import gc


@contextlib.contextmanager
def collector_paused():
    """Pause Python's cyclic garbage collector for the block (nestable); freed
    objects are collected once it is resumed."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def paused_collector(fn):
    """``fn`` run with the collector paused: a function that traces kernels (an
    integrator's ``sample`` that unrolls its bounces, each calling the BSDF)."""
    @functools.wraps(fn)
    def paused(*args, **kwargs):
        with collector_paused():
            return fn(*args, **kwargs)
    return paused
