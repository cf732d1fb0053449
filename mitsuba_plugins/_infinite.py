"""Pieces shared by relief's infinitely distant emitters (``relief_envmap``,
``relief_cubemap``): the radiance image, the scene's bounding sphere and the
parts of the Emitter interface that do not depend on the map's layout.

The scene's bounding sphere
---------------------------
Mitsuba tells a built-in environment emitter the scene's bounding sphere by
calling ``set_scene`` once the scene is built; a Python emitter cannot
override ``set_scene`` (the trampoline does not forward it). The sphere is
used in two places, as in the built-in ``envmap``:

* ``sample_direction`` puts the shadow-ray end point at
  ``it.p + d * 2 max(R, |it.p - c|)``, beyond all geometry;
* ``sample_ray`` (light tracing) starts rays on a disk of radius ``R``
  perpendicular to the direction, ``R`` behind the scene, and weights them
  by ``pi R^2``.

:func:`attach_scene` (``mitsuba_plugins.attach_scene(scene)``) gives every
relief environment emitter of a scene that scene's sphere; relief calls it
wherever it loads a scene (the CLI, the fits, the rasterizer, the demo), and
code that loads scenes itself should call it after each load. Without it, the
emitter looks for the scene when Mitsuba *traces* those two methods: a render
started from Python (``mi.render``, ``integrator.render``) usually has the
scene in a local variable of a frame on the Python call stack. Each trace
looks again (nothing from an earlier lookup is reused), which costs nothing
per sample; the sphere enters the kernel as an opaque value (no
recompilation when it changes). When neither gives a scene, a warning names
the plugin (once per emitter), shadow rays end at a far point (distance
``2e6`` or twice the distance to the origin, the same visibility for scenes
smaller than that) and ``sample_ray`` uses the unit sphere, as the built-in
does before ``set_scene``.
"""
from __future__ import annotations

import sys
import warnings

import drjit as dr
import mitsuba as mi
import numpy as np

from ._props import fail, load_bitmap
from ._setup import ReliefError

# Radius used for shadow-ray end points when the scene is unknown.
FAR_RADIUS = 1.0e6

f32 = np.float32
# Constants rounded the way the built-in's float arithmetic rounds them.
PI_F = f32(np.pi)
INV_2PI2_F = f32(1.0) / (f32(2.0) * (PI_F * PI_F))   # 1 / (2 pi^2), envmap pdf
INV_2PI_F = f32(1.0 / (2.0 * np.pi))
INV_PI_F = f32(1.0 / np.pi)


def read_image(props: mi.Properties, plugin: str):
    """Linear float32 RGB pixels (H, W, 3) of ``props['bitmap']`` (an
    ``mi.Bitmap``) or of the image file ``props['filename']``."""
    if "bitmap" in props and "filename" in props:
        raise ReliefError(f"{plugin}: parameters 'bitmap' and 'filename': give one, not both")
    if "bitmap" in props:
        bmp = props["bitmap"]
        if not isinstance(bmp, mi.Bitmap):
            plain = isinstance(bmp, (str, int, float))
            raise fail(plugin, "bitmap", "an mi.Bitmap", bmp if plain else type(bmp).__name__, typed=plain)
        param = "bitmap"
    elif "filename" in props:
        bmp = load_bitmap(props["filename"], plugin, "filename")
        param = "filename"
    else:
        raise ReliefError(f"{plugin}: parameter 'filename' (an image file) or 'bitmap' (an mi.Bitmap) is required")
    return bitmap_to_rgb(bmp, plugin, param)


def bitmap_to_rgb(bmp: mi.Bitmap, plugin: str, param: str) -> np.ndarray:
    """Linear float32 RGB (H, W, 3), converted like the built-in envmap does
    (``convert(RGB, Float32, srgb_gamma=False)``: 8-bit sRGB files are linearised)."""
    if bmp.pixel_format() == mi.Bitmap.PixelFormat.MultiChannel and bmp.channel_count() not in (1, 3, 4):
        raise fail(plugin, param, "an image with 1 (Y), 3 (RGB) or 4 (RGBA) channels",
                   f"{bmp.channel_count()} channels")
    try:
        rgb = bmp.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, False)
    except Exception as e:
        raise fail(plugin, param, "an image convertible to RGB", str(e)) from e
    arr = np.array(rgb, dtype=np.float32, copy=True)
    if arr.ndim == 2:
        arr = arr[..., None]
    return np.ascontiguousarray(arr[..., :3])


def luminance_np(rgb: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance in float32, in the built-in's order of operations."""
    rgb = np.asarray(rgb, dtype=np.float32)
    return (rgb[..., 0] * f32(0.212671) + rgb[..., 1] * f32(0.715160)) + rgb[..., 2] * f32(0.072169)


def pixel_width() -> int:
    """Channels stored per texel: RGB, luminance x3 (mono), or sRGB-model
    coefficients + scale (spectral), as the built-in envmap stores them."""
    return 4 if mi.is_spectral else 3


def encode_pixels(rgb: np.ndarray) -> np.ndarray:
    """The per-texel data the active variant interpolates: RGB in RGB variants,
    luminance in all three channels in mono variants, and in spectral variants
    the sRGB upsampling model's coefficients of rgb / (2 max(rgb)) plus that
    scale (the built-in's encoding)."""
    rgb = np.asarray(rgb, dtype=np.float32)
    if mi.is_monochromatic:
        lum = luminance_np(rgb)
        return np.repeat(lum[..., None], 3, axis=-1)
    if mi.is_rgb:
        return rgb.copy()
    flat = rgb.reshape(-1, 3)
    out = np.empty((flat.shape[0], 4), np.float32)
    cache: dict[tuple, np.ndarray] = {}
    for i, c in enumerate(flat):
        key = tuple(c.tolist())
        if key not in cache:
            scale = f32(max(key)) * f32(2.0)
            norm = c / max(f32(1e-8), scale)
            cache[key] = np.array(list(mi.srgb_model_fetch(mi.ScalarColor3f(*norm.tolist()))) + [scale], np.float32)
        out[i] = cache[key]
    return out.reshape(rgb.shape[:-1] + (4,))


def texel_luminance(data: np.ndarray) -> np.ndarray:
    """Luminance of encoded texels (see :func:`encode_pixels`)."""
    if mi.is_monochromatic:
        return np.asarray(data[..., 0], np.float32)
    if mi.is_rgb:
        return luminance_np(data)
    flat = data.reshape(-1, 4)
    if dr.is_jit_v(mi.Float):
        mean = np.array(mi.srgb_model_mean(mi.Vector3f(flat[:, 0], flat[:, 1], flat[:, 2])), np.float32)
    else:   # scalar variants: one call per distinct coefficient triple
        coeffs, inverse = np.unique(flat[:, :3], axis=0, return_inverse=True)
        means = np.array([mi.srgb_model_mean(mi.Vector3f(*c.tolist())) for c in coeffs], np.float32)
        mean = means[inverse.reshape(-1)]
    return (mean * flat[:, 3]).reshape(data.shape[:-1])


def depolarized(value):
    """Emitted radiance as mi.Spectrum: in polarized variants an unpolarized
    Mueller matrix (the built-in's ``depolarizer``), else unchanged."""
    return mi.depolarizer(value) if mi.is_polarized else value


def as_spectrum(value):
    """mi.Spectrum of an unpolarized value the way C++ converts it implicitly
    (the built-in's eval_direction / sample_wavelengths)."""
    return mi.Spectrum(value) if mi.is_polarized else value


def sample_shifted(sample):
    """mi.Wavelength of ``sample`` shifted by i / n, wrapped to [0, 1]
    (Mitsuba's ``math::sample_shifted``, not bound in Python)."""
    wav_t = type(dr.zeros(mi.SurfaceInteraction3f).wavelengths)
    n = dr.size_v(wav_t)
    if n <= 0:
        return wav_t()
    vals = []
    for i in range(n):
        v = sample + float(np.float32(i) / np.float32(n))
        vals.append(dr.select(v > 1.0, v - 1.0, v))
    return wav_t(*vals)


class SceneSphere:
    """The scene's bounding sphere for one emitter (see the module docstring)."""

    def __init__(self, plugin: str):
        self.plugin = plugin
        self.attached = False      # set by attach_scene: no lookup
        self.warned = False
        self.known = False
        self._unit()

    def _unit(self) -> None:
        self.center = dr.opaque(mi.Point3f, 0.0)
        self.radius = dr.opaque(mi.Float, 1.0)

    def attach(self, scene: mi.Scene) -> None:
        self.set(*scene_bsphere(scene))
        self.attached = True

    def set(self, center, radius) -> None:
        self.center = mi.Point3f(*[float(x) for x in center])
        self.radius = mi.Float(float(radius))
        dr.make_opaque(self.center, self.radius)
        self.known = True

    def refresh(self, emitter) -> bool:
        """Called while Mitsuba traces the emitter: the attached sphere, else
        the scene found on the Python call stack; never an earlier lookup's."""
        if dr.flag(dr.JitFlag.FreezingScope):
            # the sphere is a Python-side lookup at trace time: a frozen replay
            # kept the recording's values (wrong images from the third call on,
            # measured 0.7 of a peak of 6.3; the built-in envmap replays right)
            raise ReliefError(f"{self.plugin}: cannot be traced inside dr.freeze (the scene's bounding "
                              "sphere is looked up while tracing); render it without dr.freeze")
        if self.attached:
            return True
        self.known = False
        scene = find_scene(emitter)
        if scene is not None:
            self.set(*scene_bsphere(scene))
            return True
        self._unit()
        if not self.warned:
            self.warned = True
            warnings.warn(
                f"{self.plugin}: the scene holding this emitter is not attached and was not found on "
                "the Python call stack; shadow rays end at a far point and sample_ray (light tracing) "
                "uses the unit bounding sphere. Call mitsuba_plugins.attach_scene(scene) after loading "
                "the scene.", RuntimeWarning, stacklevel=3)
        return False

    def ray_origin(self, d, sample2):
        """Where an emitted ray along the world direction ``d`` starts: a point
        of the sphere's disk perpendicular to ``d``, one radius behind the
        centre (the built-in takes the disk across the local direction, which
        differs under a rotation)."""
        offset = mi.warp.square_to_uniform_disk_concentric(sample2)
        perp = mi.Frame3f(-d).to_world(mi.Vector3f(offset.x, offset.y, 0.0))
        return self.center + (perp - d) * self.radius


def scene_bsphere(scene: mi.Scene):
    """(center, radius) as the built-in envmap's ``set_scene`` computes them."""
    eps = f32(mi.math.RayEpsilon)
    bbox = scene.bbox()
    if bbox.valid():
        sph = bbox.bounding_sphere()
        radius = max(eps, f32(sph.radius) * (f32(1.0) + eps))
        return [float(x) for x in sph.center], float(radius)
    return [0.0, 0.0, 0.0], float(eps)


def find_scene(emitter):
    """The mi.Scene holding ``emitter`` in a local variable of a Python frame
    on the call stack, or None."""
    f = sys._getframe(1)
    while f is not None:
        try:
            values = list(f.f_locals.values())
        except Exception:       # a frame whose locals cannot be read
            values = []
        for v in values:
            if isinstance(v, mi.Scene):
                try:
                    if any(e is emitter for e in v.emitters()):
                        return v
                except Exception:
                    pass
        f = f.f_back
    return None


def attach_scene(scene: mi.Scene) -> int:
    """Give every relief infinite emitter of ``scene`` the scene's bounding
    sphere explicitly (then no stack lookup happens). Call it after each load
    (and again after moving geometry). Returns how many emitters it set."""
    if not isinstance(scene, mi.Scene):
        raise ReliefError(f"attach_scene: expected an mi.Scene, got {type(scene).__name__}")
    n = 0
    for e in scene.emitters():
        sph = getattr(e, "_relief_sphere", None)
        if isinstance(sph, SceneSphere):
            sph.attach(scene)
            n += 1
    return n


def traverse_infinite(emitter, callback) -> None:
    """The ``mi.traverse`` keys shared by relief's environment emitters (as the built-in envmap)."""
    callback.put("scale", emitter.m_scale, mi.ParamFlags.Differentiable)
    callback.put("data", emitter.m_data, mi.ParamFlags.Differentiable | mi.ParamFlags.Discontinuous)
    callback.put("to_world", emitter.m_to_world, mi.ParamFlags.NonDifferentiable)


def infinite_parameters_changed(emitter, keys) -> None:
    """Rebuild what depends on the changed keys; values stay opaque so an update never recompiles."""
    if not keys or "data" in keys:
        emitter._rebuild()
    if not keys or "to_world" in keys:
        emitter.m_to_world = emitter.m_to_world.update()
        dr.make_opaque(emitter.m_to_world)
    if not keys or "scale" in keys:
        dr.make_opaque(emitter.m_scale)
