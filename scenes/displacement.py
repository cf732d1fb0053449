"""Bump mapping versus displacement mapping of one displacement map D (the
lecture's "Position or normal vector | UV | Bump mapping or displacement
mapping"): two tiles side by side under a low light, the left one flat with
a bump map h = scale * D, the right one displaced by
:func:`mitsuba_plugins.maps.displace` with the same D and scale. Their
interiors shade alike; only the displaced tile has a bumpy silhouette and
casts bumpy shadows.

The displaced mesh is written as a PLY file (content-addressed, in the
system's temporary folder) so that the dict and its XML export
(``relief scene displacement``) load the same shape."""
from __future__ import annotations

import hashlib
import os
import tempfile

import mitsuba as mi
import numpy as np

from mitsuba_plugins import maps

from .common import T, camera, ground
from .textures import bumps


def grid_mesh(name: str, cells: int, to_world=None, bsdf=None) -> mi.Mesh:
    """A square of 2 x 2 world units ([-1, 1]^2 at z = 0, like Mitsuba's
    ``rectangle``), ``cells`` x ``cells`` quads of two triangles each, uv in
    [0, 1]^2 (u along +x, v along +y), normals +z, then ``to_world``."""
    n = cells + 1
    v, u = np.mgrid[0:n, 0:n] / cells
    p = np.stack([2 * u - 1, 2 * v - 1, np.zeros_like(u)], -1).reshape(-1, 3)
    nrm = np.tile([0.0, 0.0, 1.0], (n * n, 1))
    if to_world is not None:
        m = np.array(to_world.matrix, np.float64)
        p = p @ m[:3, :3].T + m[:3, 3]
        nrm = nrm @ np.linalg.inv(m[:3, :3])
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    i = np.arange(cells)
    a = (i[:, None] * n + i[None, :]).ravel()       # lower-left corner of each quad
    faces = np.concatenate([np.stack([a, a + 1, a + n + 1], 1), np.stack([a, a + n + 1, a + n], 1)])
    props = mi.Properties()
    if bsdf is not None:
        props["bsdf"] = mi.load_dict(bsdf) if isinstance(bsdf, dict) else bsdf
    mesh = mi.Mesh(name, n * n, len(faces), props=props, has_vertex_normals=True, has_vertex_texcoords=True)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(p.astype(np.float32).ravel())
    params["vertex_normals"] = mi.Float(nrm.astype(np.float32).ravel())
    params["vertex_texcoords"] = mi.Float(np.stack([u, v], -1).reshape(-1).astype(np.float32))
    params["faces"] = mi.UInt32(faces.astype(np.uint32).ravel())
    params.update()
    return mesh


def displaced_ply(D, scale: float, subdivisions: int, cells: int, to_world=None) -> str:
    """Path of a PLY file of ``grid_mesh`` displaced by D (written once per
    distinct input, atomically)."""
    D = np.ascontiguousarray(maps.displacement_array(D), np.float32)
    m = np.array(to_world.matrix, np.float32) if to_world is not None else np.eye(4, dtype=np.float32)
    key = hashlib.sha1(D.tobytes() + m.tobytes() + repr((D.shape, float(scale), int(subdivisions),
                                                          int(cells))).encode()).hexdigest()[:16]
    folder = os.path.join(tempfile.gettempdir(), "relief-meshes")
    path = os.path.join(folder, f"displaced-{key}.ply")
    if not os.path.exists(path):
        os.makedirs(folder, exist_ok=True)
        mesh = maps.displace(grid_mesh("tile", cells, to_world), D, scale, subdivisions)
        tmp = f"{path}.{os.getpid()}.tmp.ply"
        mesh.write_ply(tmp)
        os.replace(tmp, path)
    return path


def scene(res=(320, 160), spp=64, D=None, scale=0.25, subdivisions=3, cells=16):
    """Left: bump-mapped tile; right: displaced tile; the same D and scale."""
    D = bumps(res=64, count=6, height=1.0, seed=3) if D is None else D
    D = maps.displacement_array(D)
    material = {"type": "roughplastic", "alpha": 0.3,
                "diffuse_reflectance": {"type": "rgb", "value": [0.55, 0.35, 0.2]}}
    height = {"type": "bitmap", "bitmap": mi.Bitmap(np.asarray(D, np.float32)[..., None]), "raw": True}
    # Tiles lie on the ground (y up), each 1.6 wide; u along +x, v along -z.
    place = lambda x: T().translate([x, 0.2, 0]).rotate([1, 0, 0], -90).scale(0.8)
    return {
        "type": "scene",
        "integrator": {"type": "direct"},
        "sensor": camera(origin=(0, 2.0, 4.0), target=(0, 0.0, 0), fov=40, res=res, spp=spp),
        # Low light from the left and behind: long shadows on the ground.
        "light": {"type": "directional", "direction": [0.8, -0.45, 0.35],
                  "irradiance": {"type": "rgb", "value": 3.0}},
        # a weak fill from the camera side (a delta light: one shadow map in the rasterizer)
        "fill": {"type": "directional", "direction": [-0.2, -0.6, -1.0],
                 "irradiance": {"type": "rgb", "value": 0.4}},
        "floor": ground(albedo=0.45),
        "bumped": {"type": "ply", "filename": displaced_ply(np.full_like(D, 0.5), 0.0, 0, cells, place(-0.9)),
                   "bsdf": {"type": "bumpmap", "height": height, "scale": float(scale), "bsdf": material}},
        "displaced": {"type": "ply", "filename": displaced_ply(D, scale, subdivisions, cells, place(0.9)),
                      "bsdf": material},
    }
