"""Derivative-free minimisation of a 1-D function that is costly to
evaluate (a render per value) and has several minima: a coarse scan, then a
coarse-to-fine continuation with Brent's method (parabolic interpolation
with golden-section steps; Brent 1973, ch. 5, via
``scipy.optimize.minimize_scalar``).

Each evaluation returns a vector of losses, one per level of a blurred image
pyramid. A periodic backdrop (a checkerboard) seen through glass gives the
fine levels false minima wherever the pattern realigns by a whole period;
the coarse levels, where the pattern is washed out, keep only the
non-periodic structure (silhouettes, facets, the backdrop's extent) and have
one broad basin. So the coarse objective picks the scan cell; the fine
objective is then scanned at a quarter of a cell across the cells next to it
(its basins are about a backdrop realignment wide: Brent alone, local, was
measured to stop in a false one), plus the vertex of the coarse
objective's parabola through the scan's three values, and Brent
refines the best of them, starting from a bracket of points already
evaluated (free).

The function is called through :class:`Evaluations`, which remembers every
value: a resumed fit replays the same deterministic sequence of points from
the remembered values without rendering them again.
"""
from __future__ import annotations

import numpy as np


class BudgetSpent(Exception):
    """Raised by :class:`Evaluations` when a new point would exceed the budget."""


class Evaluations:
    """``f`` (x -> vector of losses) with memory and a budget of new
    evaluations: ``known`` maps x -> f(x) (e.g. from a checkpoint; used
    without counting), ``budget`` counts every evaluation of the whole search
    (known ones included)."""

    def __init__(self, f, budget: int, known=None):
        self.f, self.budget = f, int(budget)
        self.known = {float(x): np.atleast_1d(np.asarray(v, np.float64)) for x, v in (known or [])}
        self.order = []                    # points in the order the search asked for them

    def __call__(self, x) -> np.ndarray:
        x = float(np.asarray(x).ravel()[0])
        if x in self.known:
            if x not in self.order:
                self.order.append(x)
            return self.known[x]
        if len(self.order) >= self.budget:
            raise BudgetSpent
        value = np.atleast_1d(np.asarray(self.f(x), np.float64))
        self.known[x] = value
        self.order.append(x)
        return value

    def objective(self, reduce):
        """x -> reduce(f(x)), a scalar function for ``minimize_scalar``."""
        return lambda x: float(reduce(self(x)))

    def best(self, reduce, lo=-np.inf, hi=np.inf):
        """(x, reduce(f(x))) of the lowest value asked for so far in [lo, hi]."""
        pts = [k for k in self.order if lo <= k <= hi] or list(self.order)
        x = min(pts, key=lambda k: reduce(self.known[k]))
        return x, float(reduce(self.known[x]))

    def bracket(self, reduce, lo, hi, min_gap: float = 0.0):
        """(a, b, c) of evaluated points in [lo, hi] with b the best and a < b < c
        its nearest evaluated neighbours at least ``min_gap`` from b, when both
        are worse; else None.  (A neighbour closer than the loss's noise can
        resolve is worse or better by noise alone: it makes a false bracket.)"""
        pts = sorted(k for k in self.order if lo <= k <= hi)
        if len(pts) < 3:
            return None
        vals = {k: float(reduce(self.known[k])) for k in pts}
        b = min(pts, key=vals.get)
        left = [k for k in pts if k <= b - min_gap and k < b]
        right = [k for k in pts if k >= b + min_gap and k > b]
        if not left or not right:
            return None
        a, c = left[-1], right[0]
        if vals[a] <= vals[b] or vals[c] <= vals[b]:
            return None
        return a, b, c


def scan_points(lo: float, hi: float, n: int) -> list[float]:
    """``n`` evenly spaced points from ``lo`` to ``hi``, ends included."""
    return [float(x) for x in np.linspace(lo, hi, int(n))]


def _refine(ev, reduce, lo, hi, xtol, min_gap=0.0):
    """Brent on ``reduce(f)`` in [lo, hi]: from a bracket of evaluated points
    (neighbours at least ``min_gap`` apart) when one exists (no new
    evaluations to start), else bounded Brent. Returns scipy's success flag
    and message."""
    from scipy.optimize import minimize_scalar
    f = ev.objective(reduce)
    br = ev.bracket(reduce, lo, hi, min_gap)
    if br is not None:
        # Brent's stopping test: |x - mid| <= 2 tol |x| - (b - a) / 2, i.e. a bracket of about 4 tol |x|
        tol = xtol / (4.0 * max(abs(br[1]), 1e-12))
        r = minimize_scalar(f, bracket=br, method="brent", options={"xtol": tol, "maxiter": 100})
    else:
        r = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": xtol / 2})
    return bool(r.success), str(getattr(r, "message", ""))


def _vertex(a, b, c, fa, fb, fc):
    """The vertex of the parabola through (a, fa), (b, fb), (c, fc) when it is a
    minimum inside (a, c); else None (Brent's parabolic step)."""
    if not (a < b < c):
        return None
    p = (b - a) ** 2 * (fb - fc) - (b - c) ** 2 * (fb - fa)
    q = (b - a) * (fb - fc) - (b - c) * (fb - fa)
    if q == 0:
        return None
    x = b - 0.5 * p / q
    curv = (fa - fb) / (a - b) - (fc - fb) / (c - b)
    return float(x) if a < x < c and curv < 0 else None


def scan_and_refine(ev: Evaluations, lo: float, hi: float, n_scan: int, xtol: float,
                    fine=np.mean, coarse=None):
    """Minimise ``fine(f)`` on [lo, hi], guided by ``coarse(f)`` (default: the
    fine objective alone). Returns ``(x, status, message)`` with status
    ``converged`` (bracket narrower than ``xtol`` around an interior
    minimum), ``stalled`` (the minimum lies on a bound of [lo, hi]: the range
    should be widened) or ``budget`` (evaluations ran out first; x is the best
    point seen under the fine objective near the coarse minimum)."""
    coarse = fine if coarse is None else coarse
    xs = scan_points(lo, hi, n_scan)
    cell = (hi - lo) / (n_scan - 1)
    # Points closer than a quarter of the fine grid's step differ in loss by
    # about its noise: the coarse parabola's vertex was rendered 1.3e-4 from a
    # grid point and, worse by noise, bracketed Brent on the wrong side of the
    # basin (2.2e-2 off behind lettering). Such a neighbour does not bracket.
    min_gap = cell / 16
    window = (lo, hi)
    try:
        vals = [float(coarse(ev(x))) for x in xs]
        i = int(np.argmin(vals))
        a, c = xs[max(i - 1, 0)], xs[min(i + 1, n_scan - 1)]
        window = (a, c)
        if coarse is not fine:
            # the fine objective's basins inside the coarse bracket: a scan at a
            # quarter of a cell (its basins are about a backdrop realignment
            # wide), then Brent in the best one's neighbourhood
            grid = [x for x in scan_points(a, c, int(round((c - a) / cell)) * 4 + 1)
                    if min(abs(x - k) for k in ev.order) > 1e-9 * cell]
            # and the coarse parabola's vertex (free: three known values), so a
            # fine basin narrower than the grid is still found where the coarse
            # levels point
            xc = _vertex(a, xs[i], c, *(float(coarse(ev(x))) for x in (a, xs[i], c)))
            if xc is not None and min(abs(x - xc) for x in grid + xs) > 1e-9 * cell:
                grid.append(xc)
            for x in grid:
                ev(x)
            xb = ev.best(fine, a, c)[0]
            window = (max(a, xb - cell / 4), min(c, xb + cell / 4))
        ok, msg = _refine(ev, fine, window[0], window[1], xtol, min_gap if coarse is not fine else 0.0)
        x = ev.best(fine, *window)[0]
        if min(abs(x - lo), abs(x - hi)) < xtol:
            return x, "stalled", f"minimum on the bound of the range [{lo:g}, {hi:g}]: widen it"
        if not ok:
            return x, "stalled", msg
        return x, "converged", f"scan of {n_scan} points, then Brent to a bracket of {xtol:g}"
    except BudgetSpent:
        x = ev.best(fine, *window)[0]
        if min(abs(x - lo), abs(x - hi)) < xtol:
            # the scan's grid spends most of a small budget: the bound test comes
            # first (a truth beyond the range ended on it, reported as 'budget')
            return x, "stalled", (f"minimum on the bound of the range [{lo:g}, {hi:g}]: widen it "
                                  f"(budget of {ev.budget} renders spent)")
        return x, "budget", f"budget of {ev.budget} renders spent before the bracket reached {xtol:g}"
