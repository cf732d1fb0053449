"""Write a scene builder's dict as a Mitsuba XML file (textures as EXR files
beside it), so the procedural scenes are also available as XML."""
from __future__ import annotations

import os

import mitsuba as mi
import numpy as np


def _externalize(node, folder: str, prefix: str, written: list):
    """Copy of the dict with every mi.Bitmap replaced by an EXR file reference."""
    if isinstance(node, dict):
        out = {}
        for key, value in node.items():
            if isinstance(value, mi.Bitmap):
                from relief.imageio import write_exr
                name = f"{prefix}{key}.exr".replace("/", "_")
                path = os.path.join(folder, "textures", name)
                write_exr(path, np.array(value))
                written.append(path)
                out["filename" if key == "bitmap" else key] = os.path.join("textures", name)
            else:
                out[key] = _externalize(value, folder, f"{prefix}{key}.", written)
        return out
    return node


def export_xml(scene_dict: dict, path: str) -> list[str]:
    """Write ``scene_dict`` to ``path`` (XML) plus its textures; returns the files written."""
    from relief.imageio import atomic_path
    folder = os.path.dirname(os.path.abspath(path))
    written: list[str] = []
    d = _externalize(scene_dict, folder, "", written)
    state = mi.parser.parse_dict(mi.parser.ParserConfig(mi.variant()), d)
    with atomic_path(path) as tmp:
        mi.parser.write_file(state, tmp)
    return written + [path]
