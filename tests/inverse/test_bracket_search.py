"""inverse.bracket_search on analytic functions with the structure of the
fit_ior loss behind faceted glass (measured there: a false minimum of the
fine level a few hundredths from the truth, one broad basin at the coarse
levels): coarse to fine finds the true minimum to half of fit_ior's goal
(2.5e-3) within the render budget from random truths; the fine objective alone, from the same scan,
mostly ends in the false well."""
import numpy as np

from inverse.bracket_search import Evaluations, scan_and_refine


def _levels(truth, false_at, width=0.02):
    """x -> [fine, coarse]: the fine level has a narrow well at the truth and a
    wider, shallower false well at ``false_at``; the coarse level is one broad
    parabola at the truth."""
    def f(x):
        fine = 1.0 - np.exp(-((x - truth) / width) ** 2) - 0.8 * np.exp(-((x - false_at) / (3 * width)) ** 2)
        coarse = (x - truth) ** 2
        return [1.0 + fine, coarse]
    return f


def test_coarse_to_fine_finds_the_true_minimum_past_a_false_one():
    rng = np.random.default_rng(int(np.random.SeedSequence().entropy % 10_000))
    lo, hi, n = 1.0, 2.5, 9
    cell = (hi - lo) / (n - 1)
    fine_alone_missed = 0
    for _ in range(20):
        truth = float(rng.uniform(1.3, 1.9))
        # the false well sits on the scan point next to the truth, as in the CI case
        pts = np.linspace(lo, hi, n)
        k = int(np.argmin(np.abs(pts - truth)))
        false_at = float(pts[k - 1] if pts[k] > truth else pts[k + 1])
        false_at += float(rng.uniform(-0.2, 0.2)) * cell
        f = _levels(truth, false_at)
        grid = truth + np.linspace(-0.05, 0.05, 20001)
        best = float(grid[np.argmin(f(grid)[0])])    # the fine level's global minimum (the false well is shallower)
        assert abs(best - truth) < 0.01
        ev = Evaluations(f, budget=20)
        x, status, msg = scan_and_refine(ev, lo, hi, n, 1e-3,
                                         fine=lambda v: v[0], coarse=lambda v: v[1])
        # half fit_ior's goal of 5e-3 (20 evaluations leave Brent 4 after the scans)
        assert abs(x - best) < 2.5e-3, (truth, best, false_at, x, status, msg)
        assert len(ev.order) <= 20 and status in ("converged", "budget")
        # the fine objective alone, from the same scan, mostly ends in the false well
        ev_fine = Evaluations(f, budget=20)
        x_fine, _, _ = scan_and_refine(ev_fine, lo, hi, n, 1e-3, fine=lambda v: v[0])
        fine_alone_missed += abs(x_fine - best) > 1e-3
    # it succeeds only where a scan point happens to fall into the narrow true well
    assert fine_alone_missed >= 8, fine_alone_missed


def test_known_points_are_not_counted_again():
    f = _levels(1.6, 1.4)
    ev = Evaluations(f, budget=20)
    x, _, _ = scan_and_refine(ev, 1.0, 2.5, 9, 1e-3, fine=lambda v: v[0], coarse=lambda v: v[1])
    calls = []
    replay = Evaluations(lambda t: calls.append(t) or f(t), budget=20,
                         known=[(k, ev.known[k]) for k in ev.order])
    x2, _, _ = scan_and_refine(replay, 1.0, 2.5, 9, 1e-3, fine=lambda v: v[0], coarse=lambda v: v[1])
    assert x2 == x and calls == []


def test_a_point_next_to_another_makes_no_false_bracket():
    """fit_ior behind lettering (seed 150 of its generated scenes): the coarse
    parabola's vertex fell 1.3e-4 from a point of the fine grid, the fine
    loss's noise made that point the worse of the two, and Brent, bracketed by
    them, searched the wrong side of the basin (2.2e-2 off). The fine loss
    here is the measured one (a parabola of curvature 6e-3 with its minimum
    at 1.297) plus a frozen noise of 0.7 % of its value; the coarse level's
    vertex is the measured one. A neighbour closer than a sixteenth of a scan
    cell does not bracket: within fit_ior's goal of 5e-3 for every phase of
    the noise (without that, 29 of 64 phases missed it)."""
    rng = np.random.default_rng(int(np.random.SeedSequence().entropy % 10_000))
    xmin, vertex = 1.297, 1.28112
    for phase in rng.uniform(0, 2 * np.pi, 32):
        def f(x, phase=phase):
            fine = 1.366e-5 + 6.0e-3 * (x - xmin) ** 2 + 1e-7 * np.sin(2 * np.pi * x / 2e-4 + phase)
            return [fine, (x - vertex) ** 2]
        ev = Evaluations(f, budget=20)
        x, status, msg = scan_and_refine(ev, 1.0, 2.5, 9, 1e-3, fine=lambda v: v[0], coarse=lambda v: v[1])
        assert abs(x - xmin) <= 5e-3, (phase, x, status, msg)
        assert len(ev.order) <= 20


def test_a_minimum_beyond_the_range_is_stalled_on_its_bound_even_when_the_budget_runs_out():
    """The scan and its fine grid take most of 20 evaluations: a truth beyond
    the range ended on the bound as 'budget' (fit_ior: true eta 2.7 against
    bounds 1.0-2.5, 0.2 off), never telling the user to widen the range."""
    rng = np.random.default_rng(int(np.random.SeedSequence().entropy % 10_000))
    for _ in range(10):
        beyond = float(rng.choice([rng.uniform(0.6, 0.95), rng.uniform(2.6, 3.2)]))
        def f(x, t=beyond):                  # both levels fall towards the truth beyond the range
            return [1.0 + (x - t) ** 2, (x - t) ** 2]
        for budget in (12, 20, 60):
            ev = Evaluations(f, budget=budget)
            x, status, msg = scan_and_refine(ev, 1.0, 2.5, 9, 1e-3, fine=lambda v: v[0], coarse=lambda v: v[1])
            assert min(abs(x - 1.0), abs(x - 2.5)) < 1e-3, (beyond, budget, x)
            assert status == "stalled" and "widen it" in msg, (beyond, budget, status, msg)
