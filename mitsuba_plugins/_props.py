"""Reading plugin parameters the way Mitsuba's built-ins do, with errors that
name the plugin, the parameter and what was expected."""
from __future__ import annotations

import os

import mitsuba as mi

from ._setup import ReliefError


def nested_load(d: dict):
    """``mi.load_dict`` for a plugin a plugin's constructor makes, on one thread:
    the constructor itself may be running on a worker of Mitsuba's parallel
    scene loader, which Python plugins are not safe to re-enter (Mitsuba
    issue #457)."""
    return mi.load_dict(d, parallel=False)


_KIND = {bool: "boolean", int: "integer", float: "float", str: "string"}


def fail(plugin: str, param: str, expected: str, got=None, typed: bool = False) -> ReliefError:
    """The error for a bad parameter. ``typed``: say what kind of value was
    given, as the built-ins do ("got string 'false'"), where the value alone
    would not show it."""
    msg = f"{plugin}: parameter '{param}': expected {expected}"
    if got is not None:
        msg += ", got "
        if typed:
            msg += _KIND.get(type(got), type(got).__name__) + " "
        if isinstance(got, float):
            msg += f"{got:.7g}"     # XML values arrive as float32: -1.2, not -1.2000000476837158
        else:
            msg += repr(got)
    return ReliefError(msg)


def boolean(props: mi.Properties, name: str, default: bool, plugin: str) -> bool:
    """A boolean parameter. Like the built-ins, anything else is an error:
    ``bool()`` would read the string 'false' as True and a float 0 as False."""
    if name not in props:
        return default
    value = props[name]
    if not isinstance(value, bool):
        raise fail(plugin, name, "a boolean (true or false)", value, typed=True)
    return value


def number(props: mi.Properties, name: str, default: float, plugin: str) -> float:
    """A float parameter. Integers are accepted, as the built-ins accept them;
    booleans and strings are not, which ``float()`` alone would take."""
    if name not in props:
        return float(default)
    value = props[name]
    if not isinstance(value, (bool, str)):
        try:
            return float(value)
        except (TypeError, ValueError):
            pass
    raise fail(plugin, name, "a number", value, typed=True)


def nested_bsdf(props: mi.Properties, plugin: str, required: bool = True):
    """The nested BSDF, under whatever name it was given (as built-ins accept it)."""
    found = [(k, props[k]) for k in props.keys() if isinstance(props[k], mi.BSDF)]
    if len(found) > 1:
        raise fail(plugin, found[1][0], "exactly one nested BSDF", [k for k, _ in found])
    if not found:
        if required:
            raise fail(plugin, "bsdf", "a nested BSDF")
        return None
    return found[0][1]


def _in_range(v: float, lo, hi) -> bool:
    return (lo is None or v >= lo) and (hi is None or v <= hi)


def _range_text(lo, hi) -> str:
    return f"[{lo}, {hi}]" if lo is not None and hi is not None else (
        f">= {lo}" if lo is not None else f"<= {hi}")


def texture(props: mi.Properties, name: str, plugin: str, default=None, lo=None, hi=None):
    """A texture parameter given as a texture, a number or an RGB value; ``default``
    (a number/RGB) when absent, or an error if ``default`` is None. A number or
    RGB value outside [``lo``, ``hi``] is an error (a texture is not checked)."""
    if name not in props:
        if default is None:
            raise fail(plugin, name, "a texture")
        value = default
    else:
        value = props[name]
    if isinstance(value, mi.Texture):
        return value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if not _in_range(float(value), lo, hi):
            raise fail(plugin, name, f"a value in {_range_text(lo, hi)}", float(value))
        return nested_load({"type": "uniform", "value": float(value)})
    rgb = None
    if not isinstance(value, (bool, str)):
        try:
            rgb = mi.ScalarColor3f(value)
        except Exception:
            pass
    if rgb is None:
        raise fail(plugin, name, "a texture, a number or an RGB value", value, typed=True)
    components = [float(c) for c in rgb]
    shown = [float(f"{c:.7g}") for c in components]
    if not all(_in_range(c, lo, hi) for c in components):
        raise fail(plugin, name, f"RGB values in {_range_text(lo, hi)}", shown)
    try:
        return nested_load({"type": "rgb", "value": rgb})
    except Exception as e:
        # Mitsuba's rgb texture takes reflectances, in [0, 1]; its message
        # names neither the plugin nor the parameter.
        raise fail(plugin, name, f"RGB values in {_range_text(0.0, 1.0)}", shown) from e


def ior(props: mi.Properties, name: str, default: str | float, plugin: str) -> float:
    """An index of refraction given as a float or a Mitsuba material name.
    Integers are refused, as the built-in dielectric refuses them."""
    expected = "a float or a material name (e.g. 'bk7', 'water', 'air')"
    if name in props and (isinstance(props[name], bool) or not isinstance(props[name], (float, str))):
        raise fail(plugin, name, expected, props[name], typed=True)
    try:
        value = float(mi.lookup_ior(props, name, default))
    except Exception as e:
        raise fail(plugin, name, expected, props[name] if name in props else default) from e
    if not value > 0:
        raise fail(plugin, name, "an index of refraction > 0", value)
    return value


def choice(props: mi.Properties, name: str, options: tuple[str, ...], default: str, plugin: str) -> str:
    value = props.get(name, default)
    if value not in options:
        raise fail(plugin, name, "one of " + ", ".join(repr(o) for o in options), value)
    return value


def load_bitmap(path: str, plugin: str, param: str = "filename") -> mi.Bitmap:
    """Read an image file Mitsuba can read, resolving it like Mitsuba (file resolver)."""
    if not isinstance(path, str):
        raise fail(plugin, param, "a file name string", path, typed=True)
    resolved = str(mi.file_resolver().resolve(path))
    if not os.path.isfile(resolved):
        raise fail(plugin, param, "an existing image file", path)
    try:
        return mi.Bitmap(resolved)
    except Exception as e:
        raise ReliefError(f"{plugin}: parameter '{param}': cannot read image file {path!r}: {e}") from e


def indent(obj) -> str:
    """``str(obj)`` indented to nest inside another plugin's ``to_string``."""
    return str(obj).replace("\n", "\n  ")
