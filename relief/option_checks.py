"""Range checks of numeric command-line options.

Each subcommand checks its numbers before it loads a scene, so a bad value
is one line naming the option (exit status 2) instead of a traceback from
deep inside a render, or a fit that runs for minutes before it fails.
``argparse`` checks only that the text parses: it takes ``nan``, ``inf`` and
negative counts.
"""
from __future__ import annotations

import math

from mitsuba_plugins import ReliefError

# Mitsuba's samplers take a seed as a UInt32.
SEED_MAX = 2 ** 32 - 1


def _option(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def integer(args, dest: str, lo: int, hi: int | None = None, square: bool = False, odd: bool = False):
    """``args.<dest>`` (unless None) is an integer in [lo, hi]; a square or odd one if asked."""
    v = getattr(args, dest)
    if v is None:
        return
    what = "an odd integer" if odd else "a square number (1, 4, 9, ...)" if square else "an integer"
    ok = v >= lo and (hi is None or v <= hi)
    if square:
        ok = ok and math.isqrt(v) ** 2 == v
    if odd:
        ok = ok and v % 2 == 1
    if not ok:
        where = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise ReliefError(f"{_option(dest)}: expected {what} {where}, got {v}")


def number(args, dest: str, lo: float, strict: bool):
    """``args.<dest>`` (unless None) is a finite number > lo (``strict``) or >= lo."""
    v = getattr(args, dest)
    if v is None:
        return
    if not (math.isfinite(v) and (v > lo if strict else v >= lo)):
        raise ReliefError(f"{_option(dest)}: expected a finite number {'>' if strict else '>='} {lo:g}, got {v}")


def seed_option(args):
    integer(args, "seed", 0, SEED_MAX)


def bounds(args, dest: str = "bounds"):
    """Two finite numbers 0 < LO < HI."""
    lo, hi = getattr(args, dest)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise ReliefError(f"{_option(dest)}: expected two finite numbers 0 < LO < HI, got {lo} {hi}")
