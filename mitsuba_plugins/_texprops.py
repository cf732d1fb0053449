"""Texture parameters of the surface-detail plugins: nested textures under any
name, image files named by a string, channel-count checks; errors name the
plugin and the parameter."""
from __future__ import annotations

import mitsuba as mi

from . import _props
from ._setup import ReliefError


def channel_count(tex) -> int | None:
    """Channels of a bitmap-like texture (its ``data`` tensor), None when the
    texture exposes no data (procedural textures)."""
    try:
        params = mi.traverse(tex)
    except Exception:
        return None
    if "data" not in params.keys():
        return None
    shape = params["data"].shape
    return int(shape[-1]) if len(shape) == 3 else 1


def _describe(counts) -> str:
    return " or ".join(str(c) for c in counts) + f" channel{'s' if counts != (1,) else ''}"


def check_channels(tex, plugin: str, param: str, counts: tuple[int, ...], what: str):
    n = channel_count(tex)
    if n is not None and n not in counts:
        raise ReliefError(f"{plugin}: parameter '{param}': expected {what} with {_describe(counts)}, "
                          f"got a texture with {n} channel{'s' if n != 1 else ''}")
    return tex


def bitmap_texture_from_file(path: str, plugin: str, param: str, counts: tuple[int, ...], what: str):
    """A raw (linear, no sRGB decoding) bilinear bitmap texture read from ``path``."""
    bmp = _props.load_bitmap(path, plugin, param)
    n = bmp.channel_count()
    # RGBA images are read as RGB by Mitsuba's bitmap texture (alpha dropped).
    effective = 3 if n == 4 else n
    if effective not in counts:
        raise ReliefError(f"{plugin}: parameter '{param}': expected {what} with {_describe(counts)}, "
                          f"got {path!r} with {n} channel{'s' if n != 1 else ''}")
    if n == 4:
        bmp = bmp.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, srgb_gamma=False)
    try:
        return _props.nested_load({"type": "bitmap", "bitmap": bmp, "raw": True})
    except Exception as e:
        raise ReliefError(f"{plugin}: parameter '{param}': cannot use image file {path!r}: {e}") from e


def _is_colour(value) -> bool:
    return type(value).__name__ in ("ScalarColor3f", "ScalarColor3d")


def named_texture(props: mi.Properties, name: str, plugin: str, counts, what: str):
    """Parameter ``name``: a texture, an RGB value (a constant ``srgb``
    texture, as the built-ins make of ``<rgb name=...>``), or a string naming
    an image file."""
    expected = what + " (a texture, an RGB value or an image file name)"
    if name not in props:
        raise _props.fail(plugin, name, expected)
    value = props[name]
    if isinstance(value, str):
        return bitmap_texture_from_file(value, plugin, name, counts, what)
    if _is_colour(value) and 3 in counts:
        rgb = [float(c) for c in value]
        try:
            return _props.nested_load({"type": "rgb", "value": rgb})
        except Exception as e:      # the built-in's reflectance check (values in [0, 1])
            raise _props.fail(plugin, name, "RGB values in [0, 1]", [float(f"{c:.7g}") for c in rgb]) from e
    if isinstance(value, mi.Texture):
        return check_channels(value, plugin, name, counts, what)
    raise _props.fail(plugin, name, expected, value, typed=True)


def nested_texture(props: mi.Properties, plugin: str, param: str, counts, what: str,
                   filename_param: str = "filename"):
    """The single nested texture (any name), or an image file named by
    ``filename_param``. Returns ``(texture, name used)``."""
    found = [k for k in props.keys() if isinstance(props[k], mi.Texture)]
    has_file = filename_param in props
    if len(found) + has_file > 1:
        given = found + ([filename_param] if has_file else [])
        raise _props.fail(plugin, param, f"{what}: exactly one nested texture or '{filename_param}'",
                          given)
    if has_file:
        value = props[filename_param]
        return bitmap_texture_from_file(value, plugin, filename_param, counts, what), filename_param
    if not found:
        raise _props.fail(plugin, param, f"{what}: a nested texture (any name) or '{filename_param}'")
    return check_channels(props[found[0]], plugin, found[0], counts, what), found[0]
