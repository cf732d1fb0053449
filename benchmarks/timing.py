"""Side-by-side timing helpers for the benchmarks."""
from __future__ import annotations

import contextlib
import time


@contextlib.contextmanager
def thread_count_restored():
    """Leave Dr.Jit's thread count as it was after a benchmark that sets its own."""
    import drjit as dr
    before = dr.thread_count()
    try:
        yield
    finally:
        dr.set_thread_count(before)


def best_of(fn, repeat: int = 5, warmup: int = 2) -> float:
    """Best wall time of ``fn()`` over ``repeat`` runs after ``warmup`` runs (seconds)."""
    for _ in range(warmup):
        fn()
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def interleaved(fn_a, fn_b, repeat: int = 7, warmup: int = 2) -> tuple[float, float]:
    """Best times of two functions measured alternately, so drift in machine load
    hits both alike."""
    for _ in range(warmup):
        fn_a(); fn_b()
    ta = tb = float("inf")
    for _ in range(repeat):
        t = time.perf_counter(); fn_a(); ta = min(ta, time.perf_counter() - t)
        t = time.perf_counter(); fn_b(); tb = min(tb, time.perf_counter() - t)
    return ta, tb


def render_timer(scene, seed: int = 0):
    """A function that renders ``scene`` with Mitsuba and waits for the result."""
    import drjit as dr
    import mitsuba as mi

    def go():
        dr.eval(mi.render(scene, seed=seed))
        dr.sync_thread()
    return go


def raster_timer(data, **kwargs):
    """A function that rasterizes ``data`` with ``raster.render(data, **kwargs)``
    and waits for the frame."""
    import drjit as dr

    import raster

    def go():
        f = raster.render(data, **kwargs)
        dr.eval(f.color, f.depth)
        dr.sync_thread()
    return go
