"""OpenGL's stencil buffer (and the depth/colour write masks around it) over
fragment streams.

A *draw* takes a fragment stream (:class:`raster.core.rasterize.Fragments`: sample,
triangle id, camera-space depth, facing), a :class:`State` and the two
per-sample buffers, and returns the new buffers plus, per fragment, whether it
passed both tests (where a colour write would happen).  The semantics are
OpenGL 4.6's (section 17.3.3 "Stencil Test", 17.3.4 "Depth Buffer Test"):

* stencil test ``(ref & mask) FUNC (stencil & mask)`` with FUNC one of
  ``never less lequal greater gequal equal notequal always`` (the *reference*
  is on the left: ``less`` passes when ref < stencil);
* on stencil fail ``sfail``, on stencil pass + depth fail ``dpfail``, on both
  pass ``dppass``, each one of ``keep zero replace incr decr invert incr_wrap
  decr_wrap`` (``incr``/``decr`` saturate at 0 and 2^bits - 1);
* the stored value is ``(old & ~write_mask) | (new & write_mask)``;
* separate state for front- and back-facing fragments (glStencilFuncSeparate,
  glStencilOpSeparate, glStencilMaskSeparate); ``cull`` drops a facing first;
* stencil test disabled: it passes and the buffer is not modified; depth test
  disabled: it passes and depth is not written; ``depth_write`` /
  ``color_write`` are glDepthMask / glColorMask.

Order: within a draw, GL processes the fragments of one sample in primitive
order.  Here primitive order is the order of triangle ids (``Fragments.tri``),
ties broken by position in the stream.  Where the result cannot depend on that
order the draw is a handful of vectorized passes: counting ops (``keep``,
``incr_wrap``, ``decr_wrap`` under a test that does not read the stencil) are
one ``dr.scatter_reduce(Add)`` of +-1 in wrapping UInt32 (then masked to
``bits``), ``invert`` is the parity of such a count, ``replace``/``zero``
alone and saturating ``incr`` alone (or ``decr`` alone) are counts too, and
a draw that leaves the stencil alone tests every fragment against the buffer
it started from.  Everything else (REPLACE mixed with counting, saturating
ops in both directions, a stencil test reading a value the same draw
modifies, depth writes combined with stencil writes) runs the exact sequential
engine: fragments sorted by (sample, primitive order) with ``dr.argsort``, then
one vectorized round per depth-complexity level, each round applying GL's
rules to the next fragment of every sample.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import drjit as dr
import mitsuba as mi

from mitsuba_plugins import ReliefError

from ..core import rasterize

FUNCS = ("never", "less", "lequal", "greater", "gequal", "equal", "notequal", "always")
OPS = ("keep", "zero", "replace", "incr", "decr", "invert", "incr_wrap", "decr_wrap")
ALL_ONES = 0xFFFFFFFF


def _check(name, value, allowed):
    if value not in allowed:
        raise ReliefError(f"raster.shadows.stencil: {name}: expected one of {', '.join(allowed)}, got {value!r}")


@dataclass(frozen=True)
class Face:
    """Stencil state of one facing: glStencilFuncSeparate(func, ref, mask),
    glStencilOpSeparate(sfail, dpfail, dppass), glStencilMaskSeparate(write_mask).

    ============== ============================================================
    ``func``       stencil test function (see :data:`FUNCS`), default 'always'
    ``ref``        reference value, clamped to [0, 2^bits - 1] as GL does
    ``mask``       value mask ANDed with ref and stored value before comparing
    ``sfail``      op when the stencil test fails (see :data:`OPS`)
    ``dpfail``     op when the stencil test passes and the depth test fails
    ``dppass``     op when both pass
    ``write_mask`` bits of the stencil that ops may change
    ============== ============================================================
    """
    func: str = "always"
    ref: int = 0
    mask: int = ALL_ONES
    sfail: str = "keep"
    dpfail: str = "keep"
    dppass: str = "keep"
    write_mask: int = ALL_ONES

    def check(self):
        _check("func", self.func, FUNCS)
        for k in ("sfail", "dpfail", "dppass"):
            _check(k, getattr(self, k), OPS)
        for k in ("ref", "mask", "write_mask"):
            v = getattr(self, k)
            if not isinstance(v, int) or v < 0:
                raise ReliefError(f"raster.shadows.stencil: {k}: expected an integer >= 0, got {v!r}")

    def ops(self):
        return (self.sfail, self.dpfail, self.dppass)


@dataclass(frozen=True)
class State:
    """Per-draw pipeline state (the GL enables and masks the lecture's passes toggle).

    ================ ==========================================================
    ``stencil_test`` glEnable(GL_STENCIL_TEST); default False
    ``front``        :class:`Face` for front-facing fragments
    ``back``         :class:`Face` for back-facing fragments (default: same as
                     ``front`` when built with :meth:`both`)
    ``depth_test``   glEnable(GL_DEPTH_TEST); default True
    ``depth_func``   glDepthFunc, one of :data:`FUNCS`; default 'less'
    ``depth_write``  glDepthMask; default True
    ``color_write``  glColorMask (all channels); default True
    ``cull``         None, 'back' or 'front' (glCullFace with GL_CULL_FACE)
    ``bits``         stencil bits, 1 to 32; default 8 (GL_DEPTH24_STENCIL8)
    ================ ==========================================================
    """
    stencil_test: bool = False
    front: Face = field(default_factory=Face)
    back: Face = field(default_factory=Face)
    depth_test: bool = True
    depth_func: str = "less"
    depth_write: bool = True
    color_write: bool = True
    cull: str | None = None
    bits: int = 8

    @classmethod
    def both(cls, face: Face | None = None, **kw) -> "State":
        """A state with the same stencil face for both facings."""
        face = face or Face()
        return cls(front=face, back=face, **kw)

    @property
    def max_value(self) -> int:
        return (1 << self.bits) - 1

    def check(self):
        if not isinstance(self.bits, int) or not 1 <= self.bits <= 32:
            raise ReliefError(f"raster.shadows.stencil: bits: expected an integer in [1, 32], got {self.bits!r}")
        _check("depth_func", self.depth_func, FUNCS)
        if self.cull not in (None, "back", "front"):
            raise ReliefError(f"raster.shadows.stencil: cull: expected None, 'back' or 'front', got {self.cull!r}")
        self.front.check()
        self.back.check()


@dataclass
class Result:
    """Output of :func:`draw`.

    =========== ==============================================================
    ``depth``   UInt64 depth buffer (raster.core.rasterize key format)
    ``stencil`` UInt32 stencil buffer, values in [0, 2^bits)
    ``passed``  Bool per fragment of the (culled) input stream: stencil and
                depth test passed when GL processed it, i.e. a colour write
                happened (also when colour writes are masked); None if not
                requested for a draw whose depth writes make it order-dependent
    ``color``   ``passed & color_write`` (None like ``passed``)
    ``frags``   the fragments after culling (``passed`` refers to these)
    ``exact_order`` True when the sequential engine ran
    =========== ==============================================================
    """
    depth: mi.UInt64
    stencil: mi.UInt32
    passed: object
    color: object
    frags: object
    exact_order: bool


def clear(size: int, value: int = 0) -> mi.UInt32:
    """A stencil buffer of ``size`` samples set to ``value`` (glClear with glClearStencil)."""
    return dr.full(mi.UInt32, int(value), int(size))


# -- the GL rules, vectorized ------------------------------------------------------

def _u32(v):
    return dr.opaque(mi.UInt32, int(v) & ALL_ONES)


def _compare(func, a, b):
    """GL comparison ``a FUNC b`` (a is the reference / incoming value)."""
    if func == "never":
        return dr.zeros(mi.Bool, dr.width(a) if dr.width(a) > 1 else dr.width(b))
    if func == "always":
        return dr.full(mi.Bool, True, dr.width(a) if dr.width(a) > 1 else dr.width(b))
    return {"less": lambda: a < b, "lequal": lambda: a <= b, "greater": lambda: a > b,
            "gequal": lambda: a >= b, "equal": lambda: a == b, "notequal": lambda: a != b}[func]()


def _stencil_test(face: Face, s, maxv):
    ref = min(face.ref, maxv)
    m = face.mask & ALL_ONES
    return _compare(face.func, dr.zeros(mi.UInt32, dr.width(s)) + _u32(ref & m), s & _u32(m))


def _apply_op(op, s, face: Face, maxv):
    if op == "keep":
        new = s
    elif op == "zero":
        new = dr.zeros(mi.UInt32, dr.width(s))
    elif op == "replace":
        new = dr.zeros(mi.UInt32, dr.width(s)) + _u32(min(face.ref, maxv))
    elif op == "incr":
        new = dr.select(s < _u32(maxv), s + 1, s)
    elif op == "decr":
        new = dr.select(s > 0, s - 1, s)
    elif op == "invert":
        new = ~s
    elif op == "incr_wrap":
        new = s + 1
    else:  # decr_wrap
        new = s - 1
    wm = face.write_mask & maxv
    return (s & _u32(~wm & maxv)) | (new & _u32(wm))


def _apply_ops(face: Face, s, spass, dpass, maxv):
    out = _apply_op(face.dppass, s, face, maxv)
    out = dr.select(spass & ~dpass, _apply_op(face.dpfail, s, face, maxv), out)
    return dr.select(~spass, _apply_op(face.sfail, s, face, maxv), out)


def _depth_test(state: State, frag_depth, stored_depth):
    if not state.depth_test:
        return dr.full(mi.Bool, True, dr.width(frag_depth))
    return _compare(state.depth_func, frag_depth, stored_depth)


def _stored_depth(zbuf, samples):
    return rasterize.depth_of(zbuf, samples)


def _cull(frags, cull):
    if cull is None or len(frags) == 0:
        return frags
    return frags.subset(frags.front if cull == "back" else ~frags.front)


# -- order-independence --------------------------------------------------------

def _possible_ops(face: Face):
    """Ops that can happen for this face's fragments."""
    if face.func == "always":
        return {face.dpfail, face.dppass}
    if face.func == "never":
        return {face.sfail}
    return {face.sfail, face.dpfail, face.dppass}


def _modifies(face: Face, state: State):
    return state.stencil_test and (face.write_mask & state.max_value) != 0 and \
        any(op != "keep" for op in _possible_ops(face))


def _low_mask(wm, maxv):
    """wm restricted to the stencil is 2^k - 1 (counting modulo 2^k stays exact)."""
    w = wm & maxv
    return w != 0 and (w & (w + 1)) == 0


def _commutative_kind(state: State, faces):
    """The order-independent kind of stencil update of this draw, or None."""
    mods = [f for f in faces if _modifies(f, state)]
    if not mods:
        return "none"
    if any(f.func not in ("always", "never") for f in faces):
        return None    # a test that reads a value this draw changes
    if state.depth_write and state.depth_test:
        return None    # dpfail / dppass would depend on earlier fragments' depths
    ops = set().union(*(_possible_ops(f) for f in mods)) - {"keep"}
    wms = {f.write_mask & state.max_value for f in mods}
    if ops <= {"incr_wrap", "decr_wrap"}:
        return "add" if len(wms) == 1 and _low_mask(next(iter(wms)), state.max_value) else None
    if ops == {"invert"}:
        return "xor"
    if ops == {"incr"} or ops == {"decr"}:
        return "sat" if all(_low_mask(f.write_mask, state.max_value) and
                            (f.write_mask & state.max_value) == state.max_value for f in mods) else None
    if ops <= {"replace", "zero"}:
        # all setting ops must write the same bits with the same value
        vals = set()
        for f in mods:
            for op in _possible_ops(f) - {"keep"}:
                vals.add((0 if op == "zero" else min(f.ref, state.max_value)) & f.write_mask & state.max_value)
        return "set" if len(wms) == 1 and len(vals) == 1 else None
    return None


# -- draw ------------------------------------------------------------------------

def draw(frags, state: State, depth: mi.UInt64, stencil: mi.UInt32, *, need_passed: bool = True) -> Result:
    """Run one draw of ``frags`` under ``state`` over the buffers ``depth``
    (UInt64 keys as :func:`raster.core.rasterize.clear_depth`) and ``stencil``
    (UInt32, one per sample).  The inputs are not modified.  ``need_passed``:
    compute the per-fragment outcome also when depth writes make it order-
    dependent (costs the sequential engine)."""
    state.check()
    frags = _cull(frags, state.cull)
    depth = mi.UInt64(depth)
    stencil = mi.UInt32(stencil)
    if len(frags) == 0:
        empty = dr.zeros(mi.Bool, 0)
        return Result(depth, stencil, empty, empty, frags, False)
    faces = (state.front, state.back)
    kind = _commutative_kind(state, faces)
    depth_writes = state.depth_test and state.depth_write
    if kind is None or (depth_writes and kind != "none") or \
            (depth_writes and need_passed) or (depth_writes and state.depth_func not in ("less", "lequal")):
        return _sequential(frags, state, depth, stencil)
    return _parallel(frags, state, depth, stencil, kind)


def _face_select(front, a, b):
    return dr.select(front, a, b)


def _tests(frags, state, stencil, depth):
    s0 = dr.gather(mi.UInt32, stencil, frags.sample)
    maxv = state.max_value
    if state.stencil_test:
        spass = _face_select(frags.front, _stencil_test(state.front, s0, maxv),
                             _stencil_test(state.back, s0, maxv))
    else:
        spass = dr.full(mi.Bool, True, len(frags))
    dpass = _depth_test(state, frags.depth, _stored_depth(depth, frags.sample))
    return s0, spass, dpass


def _parallel(frags, state: State, depth, stencil, kind):
    maxv = state.max_value
    s0, spass, dpass = _tests(frags, state, stencil, depth)
    passed = spass & dpass
    if kind != "none":
        ops_front = _outcome_op(state.front, spass, dpass)
        ops_back = _outcome_op(state.back, spass, dpass)
        if kind in ("add", "xor"):
            def delta(face, op_idx):
                d = mi.UInt32(0)
                for k, op in enumerate(face.ops()):
                    if op == "incr_wrap" or op == "invert":
                        d = dr.select(op_idx == k, 1, d)
                    elif op == "decr_wrap":
                        d = dr.select(op_idx == k, ALL_ONES, d)
                return d
            dl = _face_select(frags.front, delta(state.front, ops_front), delta(state.back, ops_back))
            count = dr.zeros(mi.UInt32, dr.width(stencil))
            dr.scatter_reduce(dr.ReduceOp.Add, count, dl, frags.sample, dl != 0, mode=rasterize.BUFFER_REDUCE)
            if kind == "add":
                wm = next(f.write_mask for f in (state.front, state.back) if _modifies(f, state)) & maxv
                stencil = (stencil & _u32(~wm & maxv)) | ((stencil + count) & _u32(wm))
            else:
                wm_front, wm_back = state.front.write_mask & maxv, state.back.write_mask & maxv
                # invert toggles each write-masked bit once per fragment: parity per facing
                cf = dr.zeros(mi.UInt32, dr.width(stencil))
                dr.scatter_reduce(dr.ReduceOp.Add, cf, dl, frags.sample, (dl != 0) & frags.front,
                                  mode=rasterize.BUFFER_REDUCE)
                cb = count - cf
                stencil = stencil ^ (dr.select((cf & 1) == 1, _u32(wm_front), 0) ^
                                     dr.select((cb & 1) == 1, _u32(wm_back), 0))
        else:
            def hit(face, op_idx):
                h = mi.Bool(False)
                for k, op in enumerate(face.ops()):
                    if op != "keep":
                        h |= op_idx == k
                return h
            h = _face_select(frags.front, hit(state.front, ops_front), hit(state.back, ops_back))
            count = dr.zeros(mi.UInt32, dr.width(stencil))
            dr.scatter_reduce(dr.ReduceOp.Add, count, mi.UInt32(1), frags.sample, h, mode=rasterize.BUFFER_REDUCE)
            mod = next(f for f in (state.front, state.back) if _modifies(f, state))
            if kind == "sat":
                op = next(iter(_possible_ops(mod) - {"keep"}))
                if op == "incr":
                    stencil = dr.select(count >= _u32(maxv) - stencil, _u32(maxv), stencil + count)
                else:
                    stencil = dr.select(count >= stencil, 0, stencil - count)
            else:  # set: replace / zero, one value
                wm = mod.write_mask & maxv
                op = next(iter(_possible_ops(mod) - {"keep"}))
                val = 0 if op == "zero" else min(mod.ref, maxv)
                stencil = dr.select(count > 0, (stencil & _u32(~wm & maxv)) | _u32(val & wm), stencil)
    if state.depth_test and state.depth_write:
        # Stencil untouched here: the nearest fragment passing the stencil test wins.
        out = mi.UInt64(depth)
        key = rasterize.depth_keys(frags)
        # (lequal: of equal depths GL keeps the last; the key keeps the lowest id)
        dr.scatter_reduce(dr.ReduceOp.Min, out, key, frags.sample, spass,
                          mode=rasterize.BUFFER_REDUCE)
        depth = out
        passed = None
    dr.eval(stencil, depth)
    color = None if passed is None else (passed & state.color_write)
    return Result(depth, stencil, passed, color, frags, False)


def _outcome_op(face: Face, spass, dpass):
    """Index into face.ops(): 0 sfail, 1 dpfail, 2 dppass."""
    return mi.UInt32(dr.select(~spass, 0, dr.select(~dpass, 1, 2)))


def _sequential(frags, state: State, depth, stencil):
    """GL's per-sample fragment order, exactly: sort by (sample, triangle, stream
    position), then one round per rank within a sample."""
    n = len(frags)
    maxv = state.max_value
    pos = dr.arange(mi.UInt32, n)
    # primitive order: triangle id, then stream position
    order = dr.argsort((mi.UInt64(frags.tri) << 32) | mi.UInt64(pos))
    by_sample = dr.argsort(dr.gather(mi.UInt32, frags.sample, order))   # stable
    perm = dr.gather(mi.UInt32, order, by_sample)
    sample_sorted = dr.gather(mi.UInt32, frags.sample, perm)
    # rank within the sample's run: index minus the run's start
    idx = dr.arange(mi.UInt32, n)
    prev = dr.gather(mi.UInt32, sample_sorted, mi.UInt32(dr.maximum(mi.Int32(idx) - 1, 0)))
    start = dr.select((idx == 0) | (prev != sample_sorted), idx, 0)
    start = dr.prefix_reduce(dr.ReduceOp.Max, start, exclusive=False)
    rank = idx - start
    by_rank = dr.argsort(rank)                                  # stable: samples stay unique per round
    frag_of = dr.gather(mi.UInt32, perm, by_rank)
    rank_sorted = dr.gather(mi.UInt32, rank, by_rank)
    dr.eval(frag_of, rank_sorted)
    rounds = int(dr.max(rank_sorted)[0]) + 1
    hist = dr.zeros(mi.UInt32, rounds)
    dr.scatter_reduce(dr.ReduceOp.Add, hist, mi.UInt32(1), rank_sorted)
    hist = [int(v) for v in hist.numpy()]
    passed = dr.zeros(mi.Bool, n)
    stencil = mi.UInt32(stencil)
    depth = mi.UInt64(depth)
    keys = rasterize.depth_keys(frags)
    begin = 0
    for r in range(rounds):
        cnt = hist[r]
        sel = dr.gather(mi.UInt32, frag_of, dr.arange(mi.UInt32, cnt) + begin)
        begin += cnt
        smp = dr.gather(mi.UInt32, frags.sample, sel)
        front = dr.gather(mi.Bool, frags.front, sel)
        fdepth = dr.gather(mi.Float, frags.depth, sel)
        s, spass, dpass = _tests(rasterize.Fragments(smp, None, fdepth, front), state, stencil, depth)
        if state.stencil_test:
            new = dr.select(front, _apply_ops(state.front, s, spass, dpass, maxv),
                            _apply_ops(state.back, s, spass, dpass, maxv))
            dr.scatter(stencil, new, smp)
        ok = spass & dpass
        if state.depth_test and state.depth_write:
            dr.scatter(depth, dr.gather(mi.UInt64, keys, sel), smp, ok)
        dr.scatter(passed, ok, sel)
        dr.eval(stencil, depth, passed)
    return Result(depth, stencil, passed, passed & state.color_write, frags, True)
