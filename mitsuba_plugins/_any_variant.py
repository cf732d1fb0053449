"""Array operations that behave alike in every Mitsuba variant.

In scalar variants ``mi.Float`` is a Python ``float`` and ``mi.Bool`` a Python
``bool``: ``~mask`` is then integer negation (``~True == -2``), Dr.Jit has no
gather of a Python float or a static vector, ``dr.epsilon(mi.Float)`` refuses
the type, and a tensor's storage is a dynamic ``drjit.scalar.ArrayXf``.
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

# dr.epsilon(mi.Float) of the JIT variants: 2^-24, half an ulp of 1 in float32.
EPSILON = float(np.ldexp(1.0, -24))


def mask_not(mask):
    """Logical negation of a mask (a Dr.Jit Bool array or a Python bool)."""
    return (not mask) if isinstance(mask, bool) else ~mask


def flat_types():
    """(flat float array, flat index array) types of the active variant."""
    flat = type(mi.TensorXf(np.zeros(1, np.float32)).array)
    return flat, dr.uint32_array_t(flat)


def fetch(dtype, source, index, active=True):
    """``dr.gather(dtype, source, index, active)``, also in scalar variants."""
    if dr.is_jit_v(mi.Float):
        return dr.gather(dtype, source, index, active)
    n = dr.size_v(dtype)
    if n <= 0:           # mi.Float
        return source[index] if active else 0.0
    return dtype(*[source[index * n + k] for k in range(n)]) if active else dtype(0.0)


def zeros(dtype):
    """``dr.zeros(dtype)``; scalar ``mi.DirectionSample3f`` refuses it (its
    ``delta`` field is a bool), so there the default-constructed value is
    used and every field must be set by the caller."""
    try:
        return dr.zeros(dtype)
    except RuntimeError:
        if dr.is_jit_v(mi.Float):
            raise
        return dtype()


def emitter_ptr(emitter):
    """``mi.EmitterPtr(emitter)``; scalar variants store the emitter itself.
    Decided by the active variant: ``mi.EmitterPtr`` stays an attribute of
    ``mitsuba`` after a switch from a JIT variant to a scalar one, where it
    refuses the scalar emitter."""
    return mi.EmitterPtr(emitter) if dr.is_jit_v(mi.Float) else emitter


def float_param(value: float, opaque: bool = True):
    """A Float a plugin exposes through ``traverse``. ``SceneParameters``
    writes a new value into the object it was given (``mi.set_property``),
    which must be a nanobind object: in scalar variants ``mi.Float`` is a
    Python float, so there the parameter is a one-element array (float32, as
    the built-ins store it). Read it in kernels with :func:`float_value`.
    ``opaque``: a literal would be baked into (and recompile) every kernel."""
    if dr.is_jit_v(mi.Float):
        return dr.opaque(mi.Float, value) if opaque else mi.Float(value)
    return dr.scalar.Array1f(value)


def float_value(param):
    """The value kernels compute with: a copy of the parameter in JIT
    variants (the same variable, its AD graph included), a Python float in
    scalar ones. Read at each call, so a value written by ``SceneParameters``
    takes effect at once.  A copy, because Dr.Jit 1.5 widens a literal 0 of
    width 1 in place when it multiplies a wider array (``a * b`` left ``a``
    with ``b``'s width): ``scale=0`` then became a per-lane array of the
    first render's size and the next call failed."""
    return type(param)(param) if dr.is_jit_v(mi.Float) else float(param[0])
