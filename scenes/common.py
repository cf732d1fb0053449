"""Pieces shared by the scene builders."""
from __future__ import annotations

import mitsuba as mi
import numpy as np


def T() -> "mi.ScalarTransform4f":
    """An identity transform of the active variant (looked up at call time, so
    the builders import before a variant is set)."""
    return mi.ScalarTransform4f()


def camera(origin=(0, 1.5, 4.5), target=(0, 0.4, 0), up=(0, 1, 0), fov=40.0, res=(256, 192), spp=16):
    return {
        "type": "perspective", "fov": fov,
        "to_world": mi.ScalarTransform4f().look_at(origin=list(origin), target=list(target), up=list(up)),
        "film": {"type": "hdrfilm", "width": res[0], "height": res[1], "rfilter": {"type": "box"}},
        "sampler": {"type": "independent", "sample_count": spp},
    }


def ground(size=6.0, albedo=0.5, bsdf=None):
    return {"type": "rectangle",
            "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale([size, size, 1]),
            "bsdf": bsdf or {"type": "diffuse", "reflectance": {"type": "rgb", "value": albedo}}}


# -- small builders for tests and benchmarks ----------------------------------------

def sensor(origin=(1.0, 2.0, 5.0), target=(0, 0, 0), up=(0, 1, 0), fov=40.0, res=(48, 36),
           spp=4, **extra):
    """A perspective sensor dict (box filter, independent sampler); ``film``
    in ``extra`` adds film properties, the rest goes to the sensor."""
    film = {"type": "hdrfilm", "width": res[0], "height": res[1], "rfilter": {"type": "box"},
            **extra.pop("film", {})}
    return {"type": "perspective", "fov": fov,
            "to_world": mi.ScalarTransform4f().look_at(origin=list(origin), target=list(target), up=list(up)),
            "film": film, "sampler": {"type": "independent", "sample_count": spp}, **extra}


def diffuse(rgb):
    """A ``diffuse`` BSDF dict of an RGB reflectance."""
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(rgb)}}


def scene(shapes: dict, sensor_dict=None, integrator="direct", **more):
    """``mi.load_dict`` of ``shapes`` (and lights, in any entry), the sensor and
    an integrator of that type (``optimize=False``: meshes keep their vertices)."""
    d = {"type": "scene", "integrator": {"type": integrator}, "sensor": sensor_dict or sensor()}
    d.update(shapes)
    d.update(more)
    return mi.load_dict(d, optimize=False)


def mesh(name, positions, faces, normals=None, uvs=None, bsdf=None):
    """An mi.Mesh built from numpy arrays (V x 3 positions, F x 3 faces)."""
    positions = np.asarray(positions, np.float32)
    faces = np.asarray(faces, np.uint32)
    m = mi.Mesh(name, len(positions), len(faces), has_vertex_normals=normals is not None,
                has_vertex_texcoords=uvs is not None, props=_props(bsdf))
    p = mi.traverse(m)
    p["vertex_positions"] = mi.Float(positions.ravel())
    p["faces"] = mi.UInt32(faces.ravel())
    if normals is not None:
        p["vertex_normals"] = mi.Float(np.asarray(normals, np.float32).ravel())
    if uvs is not None:
        p["vertex_texcoords"] = mi.Float(np.asarray(uvs, np.float32).ravel())
    p.update()
    return m


def _props(bsdf):
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf or diffuse((0.5, 0.5, 0.5)))
    return props
