"""What of a Mitsuba scene the rasterizer can represent, said before drawing it.

:func:`check` walks a scene once and sorts what it cannot draw into two lists:

* *refused*: objects the rasterizer cannot draw at all (curves, SDF grids,
  ellipsoids, nested instances, ...): :class:`ReliefError` naming every one of
  them, by id and type (an unnamed one by type and index in its list);
* *dropped*: parts of the scene it draws without (participating media on a
  shape or the sensor, an unknown reconstruction filter): one warning per
  scene naming each object and what is dropped, or with ``strict=True`` a
  :class:`ReliefError` instead.
"""
from __future__ import annotations

import warnings

import mitsuba as mi

from mitsuba_plugins import ReliefError

# shape classes the importer draws (raster.core.scene): meshes are recognised by is_mesh()
DRAWN = ("Sphere", "Disk", "Cylinder", "Instance")
GROUP = "ShapeGroup"
FILTERS = ("BoxFilter", "TentFilter", "GaussianFilter")
# emitter classes the shading handles (relief's Python emitters, relief_envmap
# and relief_cubemap, are recognised by their module)
LIT_BY = ("PointLight", "SpotLight", "DirectionalEmitter", "AreaLight", "EnvironmentMapEmitter",
          "ConstantBackgroundEmitter")


class RasterWarning(UserWarning):
    """A part of the scene the rasterizer draws without (see :mod:`raster.core.support`)."""


def name(obj, kind: str, index: int) -> str:
    """``'id' (Class)``, or ``Class #index`` among the scene's ``kind`` when it has no id."""
    ident = obj.id() if hasattr(obj, "id") else ""
    if ident and not ident.startswith("object_"):
        return f"{kind} {ident!r} ({obj.class_name()})"
    return f"{kind} #{index} ({obj.class_name()}, no id)"


def _group_children(group):
    found = []

    class Collect(mi.TraversalCallback):
        def put(self, n, value, *rest):
            if isinstance(value, mi.Shape):
                found.append(value)

    group.traverse(Collect())
    return found


def _shape_refusal(shape) -> str | None:
    cls = shape.class_name()
    if shape.is_mesh() or cls in DRAWN or cls.startswith(GROUP):
        return None
    return f"the rasterizer draws meshes, spheres, disks, cylinders and instances, not {cls}"


def _thin_dielectric(bsdf) -> bool:
    """A thindielectric, also inside twosided / normal-map / bump-map wrappers."""
    for _ in range(4):
        if bsdf is None:
            return False
        if bsdf.class_name() == "ThinDielectric":
            return True
        found = {}

        class Collect(mi.TraversalCallback):
            def put(self, n, value, *rest):
                if isinstance(value, mi.BSDF) and n in ("nested_bsdf", "brdf_0"):
                    found.setdefault("bsdf", value)

        bsdf.traverse(Collect())
        bsdf = found.get("bsdf")
    return False


def check(scene, sensor, strict: bool = False):
    """Raise :class:`ReliefError` for what cannot be drawn; warn once per scene
    (or raise with ``strict``) for what is dropped.  Returns the dropped list."""
    refused, dropped = [], []
    for k, shape in enumerate(scene.shapes()):
        where = name(shape, "shape", k)
        why = _shape_refusal(shape)
        if why:
            refused.append(f"{where}: {why}")
        if shape.class_name().startswith(GROUP):
            for j, child in enumerate(_group_children(shape)):
                why = _shape_refusal(child) or (
                    "nested instances are not supported" if child.class_name() == "Instance" else None)
                if why:
                    refused.append(f"{where} child {name(child, 'shape', j)}: {why}")
        if _thin_dielectric(shape.bsdf()):
            dropped.append(f"{where}: its thindielectric is drawn as a smooth dielectric solid of the "
                           "same eta (the environment refracted through it; no thin-sheet transmission, "
                           "nothing behind it seen)")
        for side in ("interior", "exterior"):
            m = getattr(shape, f"{side}_medium")()
            if m is not None:
                dropped.append(f"{where}: its {side} medium ({m.class_name()}) is ignored (the rasterizer "
                               "draws surfaces only; no absorption or scattering)")
    for k, emitter in enumerate(scene.emitters()):
        if emitter.class_name() not in LIT_BY and not type(emitter).__module__.startswith("mitsuba_plugins"):
            # e.g. a projector was shaded as a point light, a sunsky's sun missed (0.23x)
            refused.append(f"{name(emitter, 'emitter', k)}: the rasterizer lights with point, spot, "
                           f"directional, area, envmap, constant, relief_envmap and relief_cubemap "
                           f"emitters, not {emitter.class_name()}")
    med = sensor.get_medium() if hasattr(sensor, "get_medium") else None
    if med is not None:
        dropped.append(f"{name(sensor, 'sensor', 0)}: its medium ({med.class_name()}) is ignored")
    rf = sensor.film().rfilter()
    if rf is not None and rf.class_name() not in FILTERS:
        dropped.append(f"{name(sensor, 'sensor', 0)}: film reconstruction filter {rf.class_name()} is "
                       f"replaced by a box filter (supported: box, tent, gaussian)")
    if refused:
        raise ReliefError("raster: cannot draw " + "; ".join(refused))
    if dropped:
        msg = "raster: " + "; ".join(dropped)
        if strict:
            raise ReliefError(msg + " (strict=True)")
        _warn_once(scene, msg)
    return dropped


_WARNED: dict = {}


def _warn_once(scene, msg):
    key = id(scene)
    seen = _WARNED.get(key)
    if seen is not None and seen[0] is scene and msg in seen[1]:
        return
    if seen is None or seen[0] is not scene:
        if len(_WARNED) > 256:
            _WARNED.clear()
        seen = _WARNED[key] = (scene, set())    # the scene pinned: its id is not reused
    seen[1].add(msg)
    warnings.warn(msg, RasterWarning, stacklevel=4)


def check_shading(scene, data, shading: str, strict: bool = False):
    """Surface detail that only ``shading='bsdf'`` draws (Mitsuba's own wrapper):
    bump maps, constant or procedural normal maps. The other modes shade such a
    part without it: one warning per scene naming each, an error with ``strict``."""
    if shading in ("bsdf", "albedo"):
        return
    dropped = []
    for k, part in enumerate(data.parts):
        m = part.material
        if m is not None and m.bsdf_only:
            dropped.append(f"{name(part.shape, 'shape', part.scene_index)}: {m.bsdf_only} is drawn with "
                           f"shading='bsdf' only; shading={shading!r} shades it without")
    if dropped:
        msg = "raster: " + "; ".join(dict.fromkeys(dropped))
        if strict:
            raise ReliefError(msg + " (strict=True)")
        _warn_once(scene, msg)

