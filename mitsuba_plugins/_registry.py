"""Plugin classes are built per variant and registered with Mitsuba.

A Python plugin class is tied to the variant active when it was created
(its base ``mi.BSDF`` is that variant's), so each plugin module declares a
*builder* that creates the class, and :func:`register` runs the builders again
whenever the active variant changes.
"""
from __future__ import annotations

from typing import Callable

import mitsuba as mi

# kind -> Mitsuba registration function name
_KINDS = {"bsdf": "register_bsdf", "emitter": "register_emitter",
          "texture": "register_texture", "integrator": "register_integrator"}

_BUILDERS: dict[str, tuple[str, Callable[[], type]]] = {}
_CLASSES: dict[tuple[str, str], type] = {}   # (variant, name) -> class
# Mitsuba keeps one plugin registry for all variants: what it holds now was
# registered for this (variant, plugin count); anything else re-registers.
_LAST: list = [None]


def plugin(kind: str, name: str):
    """Decorator for a function that builds (and returns) a plugin class."""
    if kind not in _KINDS:
        raise ValueError(f"unknown plugin kind {kind!r}")

    def deco(builder):
        _BUILDERS[name] = (kind, builder)
        return builder
    return deco


def plugin_class(name: str) -> type:
    """The class of plugin ``name`` for the active variant (built on demand)."""
    key = (mi.variant(), name)
    if key not in _CLASSES:
        _CLASSES[key] = _BUILDERS[name][1]()
    return _CLASSES[key]


def register_all() -> None:
    state = (mi.variant(), len(_BUILDERS))
    if _LAST[0] == state:
        return
    for name, (kind, _) in _BUILDERS.items():
        cls = plugin_class(name)
        getattr(mi, _KINDS[kind])(name, lambda props, cls=cls: cls(props))
    _LAST[0] = state


def plugin_names() -> list[str]:
    return sorted(_BUILDERS)
