"""The import of an ``mi.Scene`` kept with the scene, so that
``raster.render(mi_scene)`` in a loop costs what rendering a prepared
:class:`raster.core.scene.SceneData` costs.

:func:`scene_data` returns the :class:`SceneData` of an earlier call for the
same scene and import options, refreshed by what changed since (``mi.traverse``
updates and ``params.update()``):

=============== ==================================================================
shape           ``vertex_positions``, ``faces``, normals, uvs, ``to_world`` of a
parameters      sphere, disk or instance: the geometry is imported anew (a new
                SceneData: what was derived from the old geometry goes with it),
                the parts' materials (decoded textures) are kept
sensor          ``to_world``, ``x_fov``, clip planes, film: a new camera, all else kept
anything else   BSDFs, textures, emitters: nothing to rebuild; the rasterizer
                evaluates them through Mitsuba every frame
                (:meth:`raster.core.scene.Material.texture` keys its own decoding on
                the texture's values)
=============== ==================================================================

A change is a parameter whose Dr.Jit variables (JIT and AD ids, as Mitsuba's
own ``SceneParameters`` compares them) differ from the last call; the values
of the last call are held, so that their ids cannot be reused by new values.

``mi.Scene`` takes no weak references (nanobind), so the cache holds the
scenes it serves: the :data:`SCENES` most recently used, and a scene nothing
else refers to any more is dropped at the next call.
"""
from __future__ import annotations

import functools
import sys
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError

from . import scene as _scene
from .camera import Camera

SCENES = 4      # scenes whose imports are kept


@dataclass
class _Entry:
    scene: object                 # the mi.Scene (held: see the module docstring)
    data: _scene.SceneData
    sensor: object                # the mi.Sensor of the import
    geometry: tuple               # (key, values) of the shapes' parameters
    camera: tuple                 # (key, values) of the sensor's parameters


_entries: dict = {}               # (id(scene), options) -> _Entry, least recently used first


_IMPORT_DEFAULTS = {"sensor": 0, "sphere_segments": _scene.DEFAULT_SPHERE_SEGMENTS,
                    "disk_segments": _scene.DEFAULT_DISK_SEGMENTS, "light_samples": _scene.DEFAULT_LIGHT_SAMPLES}


def scene_data(scene, *, sensor=None, sphere_segments: int | None = None, disk_segments: int | None = None,
               light_samples: int | None = None, strict: bool = False) -> _scene.SceneData:
    """:func:`raster.load` of ``scene`` with these options (None: load's
    default), kept and refreshed as the module docstring says; a
    :class:`SceneData` passes through unchanged, and an option given for it
    must be the one it was imported with (it was ignored before)."""
    given = {"sensor": sensor, "sphere_segments": sphere_segments, "disk_segments": disk_segments,
             "light_samples": light_samples}
    if isinstance(scene, _scene.SceneData):
        _check_import_options(scene, given)
        return scene
    sensor, sphere_segments, disk_segments, light_samples = (
        _IMPORT_DEFAULTS[k] if v is None else v for k, v in given.items())
    opts = dict(sensor=sensor, sphere_segments=sphere_segments, disk_segments=disk_segments,
                light_samples=light_samples, strict=strict)
    if not isinstance(scene, mi.Scene) or not _hashable(sensor):
        return _scene.load(scene, **opts)
    _forget_unreferenced()
    key = (id(scene), mi.variant(), sensor if not isinstance(sensor, mi.Sensor) else id(sensor),
           sphere_segments, disk_segments, light_samples, strict)
    entry = _entries.pop(key, None)
    if entry is not None and entry.scene is not scene:
        entry = None
    if entry is None:
        data = _scene.load(scene, **opts)
        sens = sensor if isinstance(sensor, mi.Sensor) else scene.sensors()[sensor]
        entry = _Entry(scene, data, sens, _geometry_state(scene), _sensor_state(sens))
    else:
        _refresh(entry, opts)
    _entries[key] = entry
    while len(_entries) > SCENES:
        del _entries[next(iter(_entries))]
    return entry.data


def forget():
    """Drop every kept import (the scenes are no longer held)."""
    _entries.clear()


def _refresh(entry: _Entry, opts: dict):
    geometry = _geometry_state(entry.scene)
    camera = _sensor_state(entry.sensor)
    if geometry[0] != entry.geometry[0]:
        materials = {p.shape: p.material for p in entry.data.parts}
        entry.data = _scene.load(entry.scene, materials=materials, **opts)
    elif camera[0] != entry.camera[0]:
        # nothing kept on a SceneData derives from its camera
        entry.data.camera = Camera.from_sensor(entry.sensor)
    entry.geometry, entry.camera = geometry, camera


def _geometry_state(scene):
    """(key, values) of the parameters of the scene's shapes (shape groups and
    instances included), not of their BSDFs' or emitters' parameters, and
    of which BSDF each shape has (``set_bsdf``: materials, two-sidedness)."""
    values = []
    # the scene's own children that are shapes: its shapes and shape groups
    scene.traverse(_parameters(scene, "", values, {scene}, lambda obj: isinstance(obj, mi.Shape), own=False))
    key, values = _state(values)
    bsdfs = [s.bsdf() for s in scene.shapes()]      # held: their ids stay theirs
    return key + tuple(id(b) for b in bsdfs), values + bsdfs


def _sensor_state(sensor):
    values = []
    _collect(sensor, "", values, set(), lambda obj: True)
    return _state(values)


def _parameters(node, prefix, out, seen, follow, own=True):
    """A ``TraversalCallback`` that collects the parameter values one node's
    ``traverse`` reports, and those of its children that ``follow`` accepts
    (``mi.traverse`` of the whole scene visits every BSDF, texture and
    emitter too: 0.5 ms a frame); ``own`` False: only the children's values."""
    return _callback_class()(node, prefix, out, seen, follow, own)


@functools.cache
def _callback_class():
    # mi.TraversalCallback cannot be reached before a variant is set (one
    # class serves every variant), and ``import raster`` must not need one:
    # the subclass is made when first used
    class _Parameters(mi.TraversalCallback):
        def __init__(self, node, prefix, out, seen, follow, own):
            mi.TraversalCallback.__init__(self)
            self.node, self.prefix, self.out, self.seen, self.follow, self.own = \
                node, prefix, out, seen, follow, own

        def put(self, name, value, flags, cpptype=None):
            if isinstance(value, mi.Object):
                if self.follow(value):
                    _collect(value, f"{self.prefix}{name}.", self.out, self.seen, self.follow)
                return
            if not self.own:
                return
            if cpptype is not None:
                value = mi.get_property(value, cpptype, self.node)
            self.out.append((self.prefix + name, value))
    return _Parameters


def _collect(node, prefix, out, seen, follow):
    if node in seen:
        return
    seen.add(node)
    node.traverse(_parameters(node, prefix, out, seen, follow))


def _state(named):
    # held as copies: a mesh's buffer value refers to the shape's member,
    # which the next assignment replaces, so holding it would not keep the
    # old ids from being reused (a stale import with an old AD graph)
    values = [_held(v) for _, v in named]
    return tuple((k, _ids(v)) for (k, _), v in zip(named, values)), values


def _held(value):
    """A reference of its own to a parameter's Dr.Jit variables."""
    return type(value)(value) if dr.is_array_v(value) or isinstance(value, (mi.Transform4f, mi.ScalarTransform4f)) \
        else value


def _ids(value):
    """The Dr.Jit variables of a parameter value, or the value itself when it
    has none (a scalar variant's float or transform)."""
    ids = dr.detail.collect_indices(value)
    return tuple(ids) if ids else repr(value)


def _check_import_options(data, given):
    """A SceneData keeps what raster.load derived (its camera, tessellation,
    light samples): an option given again must be what it was loaded with."""
    loaded = data.import_options
    for name, value in given.items():
        if value is None or name not in loaded or _same_option(value, loaded[name]):
            continue
        if name == "sensor" and isinstance(value, mi.Sensor) and value is loaded.get("sensor_object"):
            continue        # the sensor object the index chose
        raise ReliefError(f"raster: {name}={_shown(value)}: this SceneData was imported with {name}="
                          f"{_shown(loaded[name])}; pass import options to raster.load(scene, {name}=...) "
                          "or render the mi.Scene itself")


def _shown(v) -> str:
    """One line: a sensor by its class and id (its repr spans many lines)."""
    if isinstance(v, mi.Sensor):
        return f"<{v.class_name()} {v.id()!r}>"
    return repr(v)


def _same_option(a, b) -> bool:
    if isinstance(a, mi.Sensor) or isinstance(b, mi.Sensor):
        return a is b
    return not isinstance(a, bool) and not isinstance(b, bool) and a == b


def _hashable(sensor) -> bool:
    return isinstance(sensor, (mi.Sensor, int, np.integer))


def _forget_unreferenced():
    # A scene held only by its entry (its key, the entry's field, this
    # function's argument to getrefcount) is not used by anyone else.
    for key in [k for k, e in _entries.items() if sys.getrefcount(e.scene) <= 2]:
        del _entries[key]
