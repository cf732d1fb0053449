"""The shadow passes of a frame: S_i of the lecture's illumination model,
per light (and per light sample), for :func:`raster.render.render`.

    I = Ia Ka Od + sum_i S_i fatt_i Ip_i [kd Od (N.L) + Ks Os (N.H)^n]

``shadows`` selects the technique:

================= ==============================================================
``none``          S_i = 1
``map``           two-pass z-buffer shadows (:mod:`raster.shadows.shadow_map`)
``volume-zpass``  stencil shadow volumes, depth pass (:mod:`raster.shadows.volume`)
``volume-zfail``  depth fail (Carmack's reverse, capped volumes)
``volume-xor``    exclusive or (parity)
``polygons``      lit polygons of the object-precision model drawn as decals
                  (Atherton, Weiler & Greenberg 1978; :mod:`raster.shadows.shadow_decals`)
``scanline``      shadow polygons compared per scan-line span (Appel 1968,
                  Bouknight & Kelley 1970; :mod:`raster.shadows.scanline_shadows`)
================= ==============================================================

The two object-precision modes take point, spot and directional lights; S is
1 where the light reaches the visible point (either side of its face).

Transparent layers (shaded by other passes) get S from shadow maps of delta
lights; under shadow volumes, and from area or environment emitters, they
count as lit.

Lights: point, spot and directional lights give hard shadows (a spot's map is
a perspective view of its cone, a point light's a cube map, a directional
light's an orthographic view of the scene bounds).  Area and environment
emitters get soft shadows by accumulation (:mod:`raster.shadows.soft_shadow`): the
shading pass draws the same ``light_samples`` points of an area emitter (the
median-cut directions of an environment, :mod:`raster.surface.environment_light`)
for every pixel, and each of them casts a hard shadow.  The emitter's
own shape never shadows its light.

The lecture's three-pass stencil frame (render as if in shadow, build the
mask per light, add the lit pass where the stencil is 0) is, in this deferred
renderer, the shading pass with S_i = [stencil_i == 0]: the ambient term is
the "as if in shadow" pass, and light i's term is added where its mask is 0.

The shading pass asks for S through ``visibility(light, k, si, ds)``; the
light point of sample ``k`` is read from ``ds`` (it is the same in every lane,
which is checked).
"""
from __future__ import annotations

import dataclasses
import math

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError

from ..core.gradient_barrier import barrier
from . import moment_shadow_map as _moments
from . import scanline_shadows as _scanline
from . import shadow_map as _map
from . import shadow_decals as _decals
from . import volume as _volume
from . import volume_mask as _mask

SHADOWS = ("none", "map", "volume-zpass", "volume-zfail", "volume-xor", "polygons", "scanline")


def check(shadows):
    if shadows not in SHADOWS:
        raise ReliefError(f"raster: shadows: expected one of {', '.join(SHADOWS)}, got {shadows!r}")


def emitter_parts(data, emitter):
    """Parts whose shape carries ``emitter`` (an area light's own geometry)."""
    return tuple(i for i, p in enumerate(data.parts) if p.shape.emitter() is emitter)


def _spot(emitter):
    """(frame columns x, y, axis; cutoff radians) of a Mitsuba spot light, or None."""
    if emitter.class_name() != "SpotLight":
        return None
    params = mi.traverse(emitter)
    M = np.array(params["to_world"].matrix, dtype=np.float64).reshape(4, 4)[:3, :3]
    frame = M / np.linalg.norm(M, axis=0, keepdims=True)
    cutoff = math.radians(float(np.array(params["cutoff_angle"]).ravel()[0]))
    return frame, cutoff


class ShadowPass:
    """S_i for one frame: call :meth:`visibility` from the shading pass, read
    :meth:`lit` (H, W, L) and :attr:`stencil` afterwards.

    ``data``: SceneData; ``target``: the sample grid; ``zbuf``: the depth pass;
    ``gb``: its G-buffer; ``shadows``: see :data:`SHADOWS`; ``settings``:
    :class:`raster.shadow_map.Settings` (maps); ``stencil_bits``: stencil
    width of the volume passes; ``face_offsets``: UInt32 per triangle, the
    depth offsets the depth pass used (decal priorities), or None."""

    def __init__(self, data, target, zbuf, gb, shadows="map", settings=None, *, c=None,
                 stencil_bits: int = 8, face_offsets=None, moment_map=None):
        check(shadows)
        if shadows.startswith("volume") and data.camera.orthographic:
            # the stencil counts start at the eye; an orthographic eye is at infinity
            raise ReliefError(f"raster: shadows={shadows!r} needs a perspective sensor (an orthographic "
                              "view has its eye at infinity); use shadows='map', 'polygons' or 'scanline'")
        self.data, self.target, self.zbuf, self.gb = data, target, zbuf, gb
        self.shadows = shadows
        self.settings = settings or _map.Settings()
        self.settings.check()
        self.c = c or data.camera.opaque()
        self.bits = stencil_bits
        self.face_offsets = face_offsets
        self.moment_map = moment_map      # raster.shadows.moment_shadow_map.Settings: the gradient of S
        self.stencil = None
        self._lit = {}
        self._first = None
        self._excl = {id(l.emitter): emitter_parts(data, l.emitter) for l in data.lights}

    @property
    def sample_index(self):
        """For the shading pass: one sample index for all pixels, so that sample k
        of an area light is the same point everywhere (None: shading's own)."""
        if self.shadows == "none" or not any(l.samples > 1 for l in self.data.lights):
            return None
        return dr.zeros(mi.UInt32, self.target.size)

    def combined(self, user=None):
        """The visibility callback for the shading pass of this pass's own
        G-buffer (a :class:`PassVisibility` of role 'opaque'), times ``user``'s
        S if given; ``user`` itself when shadows are 'none'."""
        if self.shadows == "none":
            return user
        return PassVisibility(self, "opaque", user)

    def for_buffers(self, zbuf, gb) -> "ShadowPass":
        """The same shadows for another opaque pass of the frame (e.g. the
        opaque surfaces re-shaded behind transparent ones): its own depth
        buffer and G-buffer, the same lights, settings and offsets; its S is
        not counted in this pass's :meth:`lit`."""
        return ShadowPass(self.data, self.target, zbuf, gb, self.shadows, self.settings, c=self.c,
                          stencil_bits=self.bits, face_offsets=self.face_offsets)

    # -- the light sample as a hard light --------------------------------------------
    def _first_valid(self):
        if self._first is None:
            v = np.flatnonzero(np.array(self.gb.valid))
            self._first = int(v[0]) if len(v) else -1
        return self._first

    def hard_light(self, light, k, ds, active):
        """(kind, position or direction towards the light) of sample ``k`` of
        ``light``, read from ``ds``; the first sample of an area or environment
        emitter is checked to be the same in every lane."""
        known = _delta_light(light)
        if known is not None:
            return known                  # from the emitter's parameters: no read-back
        i = self._first_valid()
        if i < 0:
            return None
        directional = light.kind in ("directional", "infinite")
        src = ds.d if directional else ds.p
        v = np.array(dr.gather(mi.Point3f, mi.Point3f(src), mi.UInt32(i)), dtype=np.float64).reshape(3)
        if light.kind in ("area", "infinite") and k == 0:
            dev = dr.max(dr.select(active, dr.norm(src - mi.Vector3f(*[dr.opaque(mi.Float, float(x)) for x in v])), 0.0))
            scale = 1.0 if directional else max(1.0, float(np.abs(v).max()))
            if float(dev[0]) > 1e-4 * scale:
                raise ReliefError(
                    f"raster: shadows: emitter {light.emitter.id()!r} ({light.emitter.class_name()} on "
                    f"{_shape_name(self.data, light.emitter)}): its samples depend on the shading point "
                    "(e.g. a sphere's cone sampling), so a sample has no single light point to cast a hard "
                    "shadow from; use a mesh, rectangle, disk or sphere emitter")
        if directional:
            return "directional", v / max(np.linalg.norm(v), 1e-30)
        return "point", v

    # -- S for one light sample ------------------------------------------------------
    def visibility(self, light, k, si, ds, role: str = "opaque"):
        """S of sample ``k`` of ``light`` at ``si``.  ``role`` says what the
        shading pass is: 'opaque' (the samples of this pass's G-buffer, in its
        order) or 'layer' (any other points: transparent layers)."""
        if self.shadows == "none":
            return mi.Float(1.0)
        if role not in ("opaque", "layer"):
            raise ReliefError(f"raster: shadows: role: expected 'opaque' or 'layer', got {role!r}")
        opaque = role == "opaque"
        if opaque and dr.width(si.p[0]) != dr.width(self.gb.p[0]):
            raise ReliefError(f"raster: shadows: an opaque pass of {dr.width(si.p[0])} samples asked for the "
                              f"shadows of a G-buffer of {dr.width(self.gb.p[0])}")
        if opaque:
            hl = self.hard_light(light, k, ds, self.gb.valid & (ds.pdf > 0))
        else:
            # other passes (transparent layers): delta lights through maps;
            # their area/environment samples are not the frame's light points
            hl = _delta_light(light) if self.shadows == "map" else None
            if hl is None:
                return dr.full(mi.Float, 1.0, dr.width(si.p[0]))
        if hl is None:
            return mi.Float(1.0)
        kind, v = hl
        excl = self._excl.get(id(light.emitter), ())
        if self.shadows == "map":
            S = self._map(light, kind, v, si, excl, opaque)
        elif not opaque:
            S = dr.full(mi.Float, 1.0, dr.width(si.p))
        elif self.shadows in ("polygons", "scanline"):
            S = self._object_precision(light)
        else:
            method = self.shadows.split("-")[1]
            hard = _volume.HardLight.point(v) if kind == "point" else _volume.HardLight.directional(v)
            m = _mask.mask(self.data, self.target, self.zbuf, hard, method, c=self.c, exclude_parts=excl,
                             bits=self.bits, face_offsets=self.face_offsets)
            self.stencil = m.stencil
            S = dr.select(m.shadowed, 0.0, 1.0)
        S = self._with_gradient(light, kind, dr.detach(S), si, ds, excl, opaque)
        # One term per delta light: S stays symbolic, computed in the shading
        # kernel from the same G-buffer values (evaluating it first made a
        # kernel of its own that recomputed the G-buffer).  Sampled lights
        # accumulate one evaluated term per sample.
        single = light.samples == 1 and opaque
        if not single:
            dr.eval(S)
        if opaque:
            key = light.index
            acc = self._lit.get(key)
            w = 1.0 / light.samples
            self._lit[key] = S * w if acc is None else acc + S * w
            if not single:
                dr.eval(self._lit[key])
        return S

    def _with_gradient(self, light, kind, S, si, ds, excl, opaque):
        """``S`` with the gradient of the light's moment shadow map
        (:mod:`raster.shadows.moment_shadow_map`) where anything it depends on
        carries gradients: point, spot and directional lights from their own
        parameters; an area light's sample as a point light at ``ds.p``
        (on the AD graph of the emitter shape's ``to_world`` / vertices)."""
        if not opaque:
            return S
        if light.kind == "area" and kind == "point":
            p = dr.gather(mi.Point3f, ds.p, mi.UInt32(self._first_valid()))
            pose = _moments.PosedLight("point", p)
        else:
            pose = _moments.posed_light(light.emitter) if light.samples == 1 else None
        if pose is None or not _moments.differentiable(self.data, pose, si.p):
            return S
        if light.samples == 1:
            soft = _moments.visibility(self.data, pose, si.p, self.gb.valid, self.moment_map, excl)
            return dr.replace_grad(S, soft)
        # one of many light samples: its derivative in kernels of its own, the
        # same for every sample (one compile, not one giant kernel)
        data = dataclasses.replace(self.data, positions=barrier(self.data.positions))
        pose.position = barrier(pose.position)
        soft = _moments.visibility(data, pose, barrier(si.p), self.gb.valid, self.moment_map, excl)
        return dr.replace_grad(S, barrier(soft))

    def _map(self, light, kind, v, si, excl, opaque):
        if kind == "directional":
            ml = _map.Light("directional", direction=v)
        else:
            spot = _spot(light.emitter) if light.kind == "point" else None
            if spot is not None:
                ml = _map.Light("spot", position=v, frame=spot[0], cutoff=spot[1])
            else:
                ml = _map.Light("point", position=v)
        pts_active = self.gb.valid if opaque else None
        smap = _map.build(self.data, ml, self.settings, exclude_parts=excl, points=si.p, active=pts_active)
        return _map.lookup(smap, si.p, si.n, self.settings)

    def _object_precision(self, light):
        if light.kind not in ("point", "directional"):
            raise ReliefError(f"raster: shadows={self.shadows!r}: emitter {light.emitter.id()!r} "
                              f"({light.emitter.class_name()}) is not a point, spot or directional light")
        if self.shadows == "polygons":
            return _decals.lit_samples(self.data, self.target, self.zbuf, light, c=self.c,
                                         face_offsets=self.face_offsets)
        return _scanline.lit_samples(self.data, self.target, self.zbuf, light, c=self.c)

    # -- outputs ------------------------------------------------------------------------
    def lit(self):
        """(H, W, L) mi.TensorXf: per light the fraction of its samples reaching
        the visible point, box-filtered over the pixel's samples (1 on background)."""
        # a per-pixel fraction: the pixel's own samples, whatever the film's filter
        t = dataclasses.replace(self.target, rfilter=None)
        H, W, L = t.height, t.width, len(self.data.lights)
        if L and not any(light.index in self._lit for light in self.data.lights):
            # no light has a shadow value: S = 1 everywhere (the box filter's
            # float32 result for spp ones, spp * (1 / spp), kept bit for bit)
            one = float(np.float32(t.spp) * np.float32(1.0 / t.spp)) if t.spp > 1 else 1.0
            return mi.TensorXf(dr.full(mi.Float, one, H * W * L), shape=(H, W, L))
        cols = []
        for light in self.data.lights:
            s = self._lit.get(light.index)
            if s is None:
                s = dr.full(mi.Float, 1.0, t.size)
            cols.append(t.resolve(dr.select(self.gb.valid, s, 1.0)))
        if L == 0:
            return mi.TensorXf(dr.zeros(mi.Float, 0), shape=(H, W, 0))
        if L == 1:      # (H, W, 1) is the column itself: no scatter into a buffer
            return mi.TensorXf(cols[0], shape=(H, W, 1))
        # interleave to (H, W, L)
        n = H * W
        out = dr.zeros(mi.Float, n * L)
        for j, col in enumerate(cols):
            dr.scatter(out, col, dr.arange(mi.UInt32, n) * L + j)
        return mi.TensorXf(out, shape=(H, W, L))

    def stencil_image(self):
        """(H, W) mi.TensorXu: the stencil of the last volume pass at each pixel's
        representative sample (zeros when no volume pass ran)."""
        t = self.target
        rep = t.representative_samples()
        s = self.stencil if self.stencil is not None else dr.zeros(mi.UInt32, t.size)
        return mi.TensorXu(dr.gather(mi.UInt32, s, rep), shape=(t.height, t.width))


class PassVisibility:
    """The visibility callback ``(light, k, si, ds) -> S`` of one shading pass,
    which knows what that pass is (``role`` 'opaque': the G-buffer of its
    :class:`ShadowPass`; 'layer': transparent layers), times ``user``'s S.
    :meth:`for_layers` and :meth:`for_buffers` give the callbacks of the
    frame's other passes."""

    def __init__(self, shadow_pass: ShadowPass, role: str, user=None):
        self.shadow_pass, self.role, self.user = shadow_pass, role, user

    def __call__(self, light, k, si, ds):
        S = self.shadow_pass.visibility(light, k, si, ds, role=self.role)
        return S if self.user is None else self.user(light, k, si, ds) * S

    @property
    def sample_index(self):
        """The shading pass's light-sample index (see :attr:`ShadowPass.sample_index`)."""
        return self.shadow_pass.sample_index if self.role == "opaque" else None

    def for_layers(self) -> "PassVisibility":
        return PassVisibility(self.shadow_pass, "layer", self.user)

    def for_buffers(self, zbuf, gb) -> "PassVisibility":
        return PassVisibility(self.shadow_pass.for_buffers(zbuf, gb), "opaque", self.user)


def _delta_light(light):
    """(kind, vector) of a point, spot or directional emitter from its own
    parameters (no shading-pass arrays to evaluate), else None."""
    e = light.emitter
    name = e.class_name()
    if name not in ("PointLight", "SpotLight", "DirectionalEmitter"):
        return None
    params = mi.traverse(e)
    if name == "PointLight" and "position" in params:
        return "point", np.array(params["position"], dtype=np.float64).reshape(3)
    if "to_world" not in params:
        return None
    M = np.array(params["to_world"].matrix, dtype=np.float64).reshape(4, 4)
    if name == "DirectionalEmitter":
        d = M[:3, :3] @ np.array([0.0, 0.0, 1.0])          # the direction the light travels
        return "directional", -d / np.linalg.norm(d)
    return "point", M[:3, 3].copy()


def _shape_name(data, emitter):
    for p in data.parts:
        if p.shape.emitter() is emitter:
            return f"shape {p.shape.id()!r} ({p.shape.class_name()})"
    return "its shape"
