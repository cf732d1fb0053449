"""Type tests of values users pass, shared by every layer: a count or an
index is an integer (numpy's too) and never a bool; a number is an integer or
a float (numpy's too) and never a bool (``True`` is an int to Python)."""
from __future__ import annotations

import math

import numpy as np


def is_integer(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def is_real(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def square_root(v) -> int:
    """n where ``v`` is a square n * n >= 1 (an n x n grid of samples), else 0."""
    if not is_integer(v) or v < 1:
        return 0
    n = math.isqrt(int(v))
    return n if n * n == v else 0
