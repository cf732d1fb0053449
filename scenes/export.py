"""Write a scene builder's dict as a Mitsuba XML file (textures as EXR files
beside it), so the procedural scenes are also available as XML."""
from __future__ import annotations

import contextlib
import os
import shutil

import mitsuba as mi
import numpy as np


def _externalize(node, folder: str, prefix: str, pending: list):
    """Copy of the dict with every mi.Bitmap replaced by an EXR file reference
    and generated PLY meshes referenced beside the XML; ``pending`` gets
    (path, writer(tmp)) for each of those files, written once the XML text
    exists (so a scene that cannot be written leaves no file)."""
    if isinstance(node, dict):
        out = {}
        for key, value in node.items():
            if key == "filename" and node.get("type") == "ply" and os.path.isabs(value):
                # generated meshes (scenes.displacement) travel with the XML
                name = f"{prefix}ply".replace("/", "_")
                pending.append((os.path.join(folder, "meshes", name),
                                lambda tmp, src=value: shutil.copyfile(src, tmp)))
                out[key] = os.path.join("meshes", name)
            elif isinstance(value, mi.Bitmap):
                from mitsuba_plugins.imageio import write_exr
                name = f"{prefix}{key}.exr".replace("/", "_")
                pending.append((os.path.join(folder, "textures", name),
                                lambda tmp, px=np.array(value): write_exr(tmp, px)))
                out["filename" if key == "bitmap" else key] = os.path.join("textures", name)
            else:
                out[key] = _externalize(value, folder, f"{prefix}{key}.", pending)
        return out
    return node


# Mitsuba's XML writer finds a node's tag (bsdf, emitter, ...) from the
# plugin registry of its C++ plugins and does not know Python plugins: such a
# node is written as a built-in of the same kind, marked, and renamed after.
_STAND_INS = {"bsdf": "diffuse", "emitter": "constant", "texture": "uniform", "integrator": "path"}
_MARK = "relief_python_plugin"


def _stand_in(node):
    from mitsuba_plugins import _registry, plugin_names
    # inverse's relief_specular (the glass scene's integrator) is declared on import
    import inverse  # noqa: F401
    if isinstance(node, dict):
        out = {k: _stand_in(v) for k, v in node.items()}
        if out.get("type") in plugin_names():
            kind = _registry._BUILDERS[out["type"]][0]
            out[_MARK] = out["type"]
            out["type"] = _STAND_INS[kind]
        return out
    return node


def _restore_python_plugins(xml: str) -> str:
    import xml.etree.ElementTree as ET
    root = ET.fromstring(xml)
    for parent in root.iter():
        for child in list(parent):
            if child.tag == "string" and child.get("name") == _MARK:
                parent.set("type", child.get("value"))
                parent.remove(child)
    # top-level objects are named by ``id`` in XML (their traverse prefix),
    # the writer gives them the dict key as ``name``
    for child in root:
        if child.get("name") is not None and child.tag not in ("default", "integer", "float", "string",
                                                               "boolean", "rgb", "vector", "point",
                                                               "transform"):
            child.set("id", child.attrib.pop("name"))
    ET.indent(root, space="    ")
    return ET.tostring(root, encoding="unicode") + "\n"


def export_xml(scene_dict: dict, path: str) -> list[str]:
    """Write ``scene_dict`` to ``path`` (XML) plus its textures; returns the
    files written. If any of them cannot be written, none is (each goes to
    a temporary file, all renamed at the end) and the folders it made go."""
    from mitsuba_plugins.imageio import atomic_path
    folder = os.path.dirname(os.path.abspath(path))
    pending: list = []
    # files named after the XML too: two scenes exported into one folder (the
    # CLI's default out/) would otherwise overwrite each other's env.bitmap.exr
    stem = os.path.splitext(os.path.basename(path))[0]
    d = _stand_in(_externalize(scene_dict, folder, f"{stem}.", pending))
    state = mi.parser.parse_dict(mi.parser.ParserConfig(mi.variant()), d)
    text = _restore_python_plugins(mi.parser.write_string(state))

    def write_xml(tmp):
        with open(tmp, "w") as f:
            f.write(text)
    textures = [p for p, _ in pending]
    # the stack renames in reverse: the XML, first in, lands last
    pending.insert(0, (os.path.abspath(path), write_xml))
    made = _missing_folders([os.path.dirname(p) for p, _ in pending])
    try:
        with contextlib.ExitStack() as stack:
            for p, write in pending:
                write(stack.enter_context(atomic_path(p)))
    except BaseException:
        for f in sorted(made, key=len, reverse=True):
            with contextlib.suppress(OSError):
                os.rmdir(f)
        raise
    return textures + [path]


def _missing_folders(folders) -> set[str]:
    """The folders, and their parents, that do not exist yet."""
    out = set()
    for f in folders:
        while f and not os.path.exists(f):
            out.add(f)
            f = os.path.dirname(f)
    return out
