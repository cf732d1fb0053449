"""mi.Scene -> flat arrays the rasterizer's passes work on.

:func:`load` reads a loaded Mitsuba scene once and returns a :class:`SceneData`:
one indexed triangle soup in world space for all shapes, a per-*part* table
(a part is one Mitsuba shape that contributes triangles; an ``instance``
contributes one part per shape of its shape group), the camera and the
emitters.  Nothing is copied to the host: vertex buffers are Mitsuba's own
Dr.Jit arrays (or Dr.Jit expressions of a shape's ``to_world``), so gradients
attached to them survive.

Supported shapes
================ ===========================================================
``obj``, ``ply``,  their vertex buffers (Mitsuba bakes ``to_world`` into them);
``serialized``,    vertex normals when present, else flat face normals
``cube``,          (Mitsuba's rule); uv when present; ``flip_normals``
``rectangle``,
``mesh`` (any mi.Mesh)
``sphere``         tessellated: ``sphere_segments`` around (phi) x
                   ``sphere_segments // 2`` rings (theta), Mitsuba's uv
                   (phi / 2pi, theta / pi); shading refines each pixel
                   analytically (exact ray-sphere depth, normal, uv), so only
                   the silhouette is polygonal: it lies within
                   radius * (1 - cos(pi / sphere_segments)) of the sphere.
``disk``           tessellated as a fan of ``disk_segments`` triangles, refined
                   analytically like the sphere (uv = (r, phi / 2pi))
``cylinder``       tessellated as ``sphere_segments`` quads around its axis,
                   refined analytically like the sphere (uv = (phi / 2pi, z))
``instance``       the shapes of its ``shapegroup`` (meshes, spheres, disks)
                   under the instance's ``to_world``
================ ===========================================================

Any other shape type (curves, SDF grids, ellipsoids) raises
:class:`ReliefError` naming every such shape (:mod:`raster.core.support`), and what
the rasterizer draws without (participating media) is named in a warning.

Emitters: every Mitsuba emitter is used through its own
``sample_direction``/``eval`` (exact units and conventions): delta-position
lights (point, spot, projector), delta-direction lights (directional), area
emitters (``light_samples`` fixed stratified samples each) and infinite
emitters (envmap, constant, relief_envmap, relief_cubemap: background and
``light_samples`` samples for lighting).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import drjit as dr
import mitsuba as mi
import numpy as np

from mitsuba_plugins import ReliefError, attach_scene

from ..surface.texture import Texture
from . import support as _support
from .camera import Camera
from .frame import check_variant
from .tessellation import cylinder_arrays, disk_arrays, opaque_transform, sphere_arrays

# Part kinds: how the shading pass refines the interpolated attributes.
MESH, SPHERE, DISK, CYLINDER = 0, 1, 2, 3

DEFAULT_SPHERE_SEGMENTS = 64
DEFAULT_DISK_SEGMENTS = 64
CYLINDER_RINGS = 1           # a cylinder is refined per pixel along its axis too: one ring of quads
DEFAULT_LIGHT_SAMPLES = 64     # hard shadows accumulated per area/environment emitter (issue 4)


@dataclass
class Part:
    """Host-side description of one part (for messages and AOV lookups)."""
    scene_index: int       # index into scene.shapes() (the instance for instanced parts)
    shape: object          # the mi.Shape whose BSDF/emitter shades it
    kind: int
    first_triangle: int
    triangle_count: int
    first_vertex: int = 0
    vertex_count: int = 0
    material: "Material | None" = None


@dataclass
class Material:
    """What the rasterizer reads from a part's BSDF itself (everything else is
    evaluated by Mitsuba): the bitmap of its diffuse reflectance (for mipmapped
    lookups) and the texture of a ``normalmap``/``relief_normalmap`` wrapper.
    ``reflectance_modes``: (filter_type, wrap_mode) of that bitmap."""
    reflectance: object = None
    reflectance_modes: tuple = None
    normal_map: object = None
    normal_map_modes: tuple = None
    bsdf_only: str | None = None    # surface detail only mode 'bsdf' draws (Mitsuba's wrapper), named
    # a twosided wraps the normal map (twosided(normalmap(...))): its back side
    # mirrors wi and wo about the tangent plane, not the perturbed normal
    two_sided_outer: bool = False

    def texture(self, slot: str):
        """The :class:`raster.surface.texture.Texture` of ``slot`` ('reflectance' or
        'normal_map').  Kept while the Mitsuba texture's parameters are the same
        values and carry no gradients, so that neither the 8-bit decoding
        choice nor the mip pyramid is redone every frame; with gradients it is
        built anew, each frame on its own AD graph."""
        src = getattr(self, slot)
        params = mi.traverse(src)
        values = [params[k] for k in params.keys()]
        def build():
            tex = Texture.from_mitsuba(src, *getattr(self, slot + "_modes"))
            # mono variants: a diffuse reflectance is the luminance of its RGB
            # texels (what Mitsuba's bitmap.eval returns there); a normal map
            # keeps its three channels (Mitsuba's normalmap reads eval_3)
            return tex.luminance() if slot == "reflectance" and not mi.is_rgb else tex
        if any(dr.grad_enabled(v) for v in values if dr.is_array_v(v)):
            return build()
        key = tuple(_value_key(v) for v in values)
        cache = self.__dict__.setdefault("_relief_textures", {})
        hit = cache.get(slot)
        if hit is None or hit[0] != key:
            # the pinned values keep their variable ids from being reused
            hit = cache[slot] = (key, build(), values)
        return hit[1]


def part_mask(data, parts) -> mi.Bool:
    """Bool per part of ``data``: True for the part indices in ``parts``."""
    m = np.zeros(len(data.parts), bool)
    m[list(parts)] = True
    return mi.Bool(m)


def _value_key(v):
    """A parameter value's identity: the Dr.Jit variable of an array, the
    entries of a scalar transform or number."""
    if dr.is_tensor_v(v):
        return ("var", v.array.index)
    if hasattr(v, "matrix"):
        return ("mat", np.asarray(v.matrix, np.float64).tobytes())
    if dr.is_array_v(v) and dr.depth_v(v) == 1 and dr.is_jit_v(v):
        return ("var", v.index)
    if dr.is_array_v(v):
        return ("arr", tuple(_value_key(v[i]) for i in range(len(v))))
    return ("val", repr(v))


@dataclass
class Light:
    """One emitter of the scene as the shading pass uses it.

    ``kind``: 'point' (delta position: point, spot, projector), 'directional'
    (delta direction), 'area' (a shape's emitter) or 'infinite' (environment).
    ``samples``: fixed samples per shading point (1 for delta lights).
    """
    index: int
    emitter: object
    kind: str
    samples: int


@dataclass
class SceneData:
    """Flat arrays of one scene for one sensor (see the module docstring).

    ================== ============================================================
    ``camera``         :class:`raster.core.camera.Camera`
    ``positions``      mi.Point3f, world-space vertices of all parts
    ``normals``        mi.Vector3f, vertex normals (zero for flat-shaded parts)
    ``uvs``            mi.Point2f, vertex uv (zero where a part has none)
    ``faces``          three mi.UInt32 arrays (global vertex indices) per triangle
    ``face_part``      mi.UInt32, the part of each triangle
    ``part_*``         per-part arrays: ``scene_index`` (Int32), ``shape``
                       (mi.ShapePtr), ``smooth``/``flip``/``two_sided``/``has_uv`` (Bool), ``kind``
                       (UInt32), ``to_world``/``to_object`` (mi.Matrix4f)
    ``lights``         list of :class:`Light` (scene.emitters() order)
    ``environment``    the scene's infinite emitter drawn as background, or None
    ``parts``          list of :class:`Part`
    ================== ============================================================
    """
    camera: Camera
    positions: mi.Point3f
    normals: mi.Vector3f
    uvs: mi.Point2f
    faces: tuple
    face_part: mi.UInt32
    part_scene_index: mi.Int32
    part_shape: object
    part_smooth: mi.Bool
    part_flip: mi.Bool
    part_kind: mi.UInt32
    part_to_world: mi.Matrix4f
    part_to_object: mi.Matrix4f
    part_two_sided: mi.Bool = None
    part_has_uv: mi.Bool = None
    lights: list = field(default_factory=list)
    environment: object = None
    parts: list = field(default_factory=list)
    has_surface_emitters: bool = False
    # what raster.core.topology derives from the geometry, keyed on it; shared by
    # the copies dataclasses.replace makes (other cameras, mirrored geometry)
    geometry_cache: dict = field(default_factory=dict, repr=False, compare=False)
    # the options raster.load was given (sensor, tessellation, light samples):
    # raster.render of a SceneData refuses others instead of ignoring them
    import_options: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def triangle_count(self) -> int:
        return dr.width(self.face_part) if self.parts else 0


def _child_list(obj) -> list:
    """(name, object) of every child object of a Mitsuba object, in traversal
    order, duplicates kept: the children of a shape group all report the name
    "shape" unless they have an id, so a dict keyed by name would drop them."""
    found = []

    class Collect(mi.TraversalCallback):    # built per call: bound to the active variant
        def put(self, name, value, *rest):
            if isinstance(value, mi.Object):
                found.append((name, value))

    obj.traverse(Collect())
    return found


def _children(obj) -> dict:
    """Child objects of a Mitsuba object by name, for named slots (a BSDF's
    ``reflectance``, a scene's shape groups); see :func:`_child_list`."""
    return dict(_child_list(obj))


def _describe(shape) -> str:
    return f"shape {shape.id()!r} ({shape.class_name()})"


def _matrix(t) -> np.ndarray:
    return np.array(t.matrix, dtype=np.float64).reshape(4, 4)


class _Builder:
    def __init__(self, materials=None):
        self.materials = materials or {}
        self.px, self.py, self.pz = [], [], []
        self.nx, self.ny, self.nz = [], [], []
        self.u, self.v = [], []
        self.f0, self.f1, self.f2 = [], [], []
        self.fpart = []
        self.vcount = 0
        self.tcount = 0
        self.parts: list[Part] = []
        self.smooth, self.flip, self.kind, self.has_uv = [], [], [], []
        self.to_world, self.to_object = [], []
        self.attached = {}         # part -> its shape's to_world on the AD graph

    def add(self, scene_index, shape, kind, p, n, uv, faces, smooth, flip, to_world):
        V, T = dr.width(p[0]), dr.width(faces[0])
        if V == 0 or T == 0:
            return
        part = len(self.parts)
        self.px.append(p[0]); self.py.append(p[1]); self.pz.append(p[2])
        zero = dr.zeros(mi.Float, V)
        n = n if n is not None else (zero, zero, zero)
        has_uv = uv is not None
        uv = uv if uv is not None else (zero, zero)
        self.nx.append(n[0]); self.ny.append(n[1]); self.nz.append(n[2])
        self.u.append(uv[0]); self.v.append(uv[1])
        off = self.vcount
        self.f0.append(faces[0] + off); self.f1.append(faces[1] + off); self.f2.append(faces[2] + off)
        self.fpart.append(dr.full(mi.UInt32, part, T))
        material = self.materials.get(shape) or _material(shape)
        self.parts.append(Part(scene_index, shape, kind, self.tcount, T, self.vcount, V, material))
        self.smooth.append(bool(smooth)); self.flip.append(bool(flip)); self.kind.append(kind)
        self.has_uv.append(has_uv)
        self.to_world.append(to_world)
        self.to_object.append(np.linalg.inv(to_world))
        self.vcount += V
        self.tcount += T


def _cat(arrs, tp):
    if not arrs:
        return dr.zeros(tp, 0)
    return arrs[0] if len(arrs) == 1 else dr.concat(arrs)


def _mesh_arrays(mesh, M: np.ndarray | None):
    """World-space (positions, normals or None, uvs or None, faces) of a mesh,
    transformed by M (an instance's to_world) if given."""
    p = dr.unravel(mi.Point3f, mesh.vertex_positions_buffer())
    n = dr.unravel(mi.Vector3f, mesh.vertex_normals_buffer()) if mesh.has_vertex_normals() else None
    uv = dr.unravel(mi.Point2f, mesh.vertex_texcoords_buffer()) if mesh.has_vertex_texcoords() else None
    f = dr.unravel(mi.Vector3u, mesh.faces_buffer())
    if M is not None:
        T = opaque_transform(M)
        p = T @ p
        if n is not None:
            n = mi.Vector3f(T @ mi.Normal3f(n))
    return p, n, uv, (f[0], f[1], f[2])


def _to_world_param(shape):
    params = mi.traverse(shape)
    if "to_world" not in params:
        raise ReliefError(f"raster: {_describe(shape)} exposes no to_world")
    return params["to_world"]


def _shape_to_world(shape) -> np.ndarray:
    # Disks, cylinders and instances intersect in object space through the *stored*
    # inverse (which differs from the true one when, e.g., rotate() was given a
    # non-unit axis); the shape Mitsuba traces is the image of the unit shape
    # under the inverse of that, so tessellate with it.
    return np.linalg.inv(_matrix(_to_world_param(shape).inverse()))


def _forward_to_world(shape) -> np.ndarray:
    """The shape's ``to_world`` matrix itself (not the inverse of its stored
    inverse: with rotate() given a non-unit axis the two differ, and a sphere
    drawn from the inverse had radius 0.786 where Mitsuba traced 0.815)."""
    return _matrix(_to_world_param(shape))


def _round_sphere(M: np.ndarray) -> np.ndarray:
    """The transform Mitsuba's sphere traces for ``to_world`` = M: with a
    non-uniform scale or shear (M = T Q S, polar decomposition, S not a
    multiple of the identity) it warns and intersects the round sphere about
    T of radius |M (1, 0, 0)| (sphere.cpp's update()); drawn here oriented by
    Q.  The ellipsoid M itself covered other pixels."""
    A = M[:3, :3]
    U, sig, Vt = np.linalg.svd(A)
    Q, S = U @ Vt, Vt.T @ np.diag(sig) @ Vt          # A = Q S
    if np.abs(S - S[0, 0] * np.eye(3)).max() <= 1e-6:   # Mitsuba's own tolerance
        return M
    out = np.eye(4)
    out[:3, :3] = Q * np.linalg.norm(A[:, 0])
    out[:3, 3] = M[:3, 3]
    return out


def _attached_to_world(shape, instance_M):
    """The shape's own ``to_world`` (Dr.Jit, on the AD graph) when it carries
    gradients, so that the tessellation follows it; else None (opaque copy)."""
    params = mi.traverse(shape)
    if instance_M is not None or "to_world" not in params:
        return None
    t = params["to_world"]
    return t if dr.grad_enabled(t.matrix) else None


# Mitsuba's analytic shapes drawn as tessellations (raster.core.tessellation),
# refined per pixel by the exact hit: (part kind, arrays, segment option, smooth)
_QUADRICS = {
    "Sphere": (SPHERE, sphere_arrays, "sphere_segments", True),
    "Disk": (DISK, disk_arrays, "disk_segments", False),
    "Cylinder": (CYLINDER, cylinder_arrays, "sphere_segments", True),
}


def _add_shape(b: _Builder, scene_index: int, shape, opts, instance_M=None, owner=None):
    name = shape.class_name()
    where = _describe(owner or shape)
    flip = bool(shape.has_flipped_normals())
    if shape.is_mesh():
        p, n, uv, f = _mesh_arrays(shape, instance_M)
        M = np.eye(4) if instance_M is None else instance_M
        b.add(scene_index, shape, MESH, p, n, uv, f, n is not None, flip, M)
    elif name in _QUADRICS:
        kind, arrays, segments, smooth = _QUADRICS[name]
        # sphere.cpp traces the centre and radius of the forward matrix; the other
        # quadrics intersect through the stored inverse
        M = _round_sphere(_forward_to_world(shape)) if kind == SPHERE else _shape_to_world(shape)
        if instance_M is not None:
            M = instance_M @ M
        # a sphere's or disk's own to_world on the AD graph when it carries gradients
        At = _attached_to_world(shape, instance_M) if kind != CYLINDER else None
        p, n, uv, f = arrays(opts[segments], M, At) if At is not None else arrays(opts[segments], M)
        if At is not None:
            b.attached[len(b.parts)] = At
        b.add(scene_index, shape, kind, p, n, uv, f, smooth, flip, M)
    elif name == "Instance":
        if instance_M is not None:
            raise ReliefError(f"raster: {where}: nested instances are not supported")
        group = opts["groups"].get(_instance_group_name(shape))
        if group is None:
            raise ReliefError(f"raster: {where}: cannot find its shapegroup among {sorted(opts['groups'])}")
        M = _shape_to_world(shape)
        for _, child in _child_list(group):
            if isinstance(child, mi.Shape):
                _add_shape(b, scene_index, child, opts, M, owner=shape)
    else:
        raise ReliefError(
            f"raster: {where} is not supported; the rasterizer draws meshes (obj, ply, "
            "serialized, cube, rectangle), sphere, disk and instances of them")


def _instance_group_name(instance) -> str | None:
    # Python exposes no accessor for an instance's shape group; its string
    # form names it ("shapegroup = ShapeGroup[ name = ...").
    m = re.search(r'ShapeGroup\[\s*name\s*=\s*"([^"]*)"', str(instance))
    return m.group(1) if m else None


def _two_sided(shape) -> bool:
    """Whether the BSDF reflects on its back side. Null lobes (mask,
    relief_filter, null) carry BackSide themselves, since light passes them
    from either side: only the other components count."""
    bsdf = shape.bsdf()
    if bsdf is None:
        return False
    null, back = int(mi.BSDFFlags.Null), int(mi.BSDFFlags.BackSide)
    flags = [int(bsdf.flags(i)) for i in range(bsdf.component_count())] or [int(bsdf.flags())]
    return any(f & back and not f & null for f in flags)


def _texture_modes(tex):
    t = Texture.from_mitsuba(tex)
    return (t.filter_type, t.wrap_mode)


def _material(shape) -> Material:
    """Follow a BSDF's wrappers (normal map, two-sided) to the diffuse
    reflectance bitmap, and note a normal map on the way."""
    bsdf = shape.bsdf()
    m = Material()
    for _ in range(4):   # wrappers nest a few levels at most
        if bsdf is None:
            break
        kids = _children(bsdf)
        if m.normal_map is None and isinstance(kids.get("brdf_0"), mi.BSDF):
            m.two_sided_outer = True
        if m.normal_map is None and isinstance(kids.get("normalmap"), mi.Texture) \
                and "data" in mi.traverse(kids["normalmap"]).keys():
            m.normal_map = kids["normalmap"]
            m.normal_map_modes = _texture_modes(m.normal_map)
        elif isinstance(kids.get("normalmap"), mi.Texture) and m.normal_map is None:
            m.bsdf_only = m.bsdf_only or f"its normal map ({kids['normalmap'].class_name()}, not a bitmap)"
        if isinstance(kids.get("nested_texture"), mi.Texture) and isinstance(kids.get("nested_bsdf"), mi.BSDF):
            m.bsdf_only = m.bsdf_only or "its bump map"      # bumpmap / relief_bumpmap
        nested = kids.get("nested_bsdf", kids.get("brdf_0"))
        if isinstance(nested, mi.BSDF):
            bsdf = nested
            continue
        refl = kids.get("reflectance")
        if isinstance(refl, mi.Texture) and "data" in mi.traverse(refl).keys():
            m.reflectance = refl
            m.reflectance_modes = _texture_modes(refl)
        break
    return m


def _light_kind(emitter) -> str:
    flags = int(emitter.flags())
    F = mi.EmitterFlags
    if flags & int(F.DeltaPosition):
        return "point"
    if flags & int(F.DeltaDirection):
        return "directional"
    if flags & int(F.Surface):
        return "area"
    if flags & int(F.Infinite):
        return "infinite"
    raise ReliefError(f"raster: emitter {emitter.id()!r} ({emitter.class_name()}) has no supported kind")


def load(scene, *, sensor=0, sphere_segments: int = DEFAULT_SPHERE_SEGMENTS,
         disk_segments: int = DEFAULT_DISK_SEGMENTS, light_samples: int = DEFAULT_LIGHT_SAMPLES,
         materials: dict | None = None, strict: bool = False) -> SceneData:
    """Read ``scene`` (an ``mi.Scene``) into :class:`SceneData`.

    ==================== ===============================================================
    ``sensor``           index into ``scene.sensors()`` or an ``mi.Sensor``
    ``sphere_segments``  segments around a sphere (rings: half as many); default 64
    ``disk_segments``    triangles of a disk's fan; default 64
    ``light_samples``    fixed samples per area/environment emitter; default 64
    ``materials``        {mi.Shape: :class:`Material`} of an earlier import to reuse
                         (:mod:`raster.core.scene_cache`: their decoded textures are kept)
    ``strict``           what the rasterizer draws without (media, ...) is an error,
                         not a warning (:mod:`raster.core.support`); default False
    ==================== ===============================================================
    """
    check_variant()     # scalar, spectral, polarized: one ReliefError naming the variant
    if not isinstance(scene, mi.Scene):
        raise ReliefError(f"raster: expected an mi.Scene, got {type(scene).__name__}")
    attach_scene(scene)   # relief_envmap / relief_cubemap: this scene's bounding sphere
    for name, val in (("sphere_segments", sphere_segments), ("disk_segments", disk_segments),
                      ("light_samples", light_samples)):
        if not isinstance(val, (int, np.integer)) or val < (3 if "segments" in name else 1):
            raise ReliefError(f"raster: {name}: expected an integer >= {3 if 'segments' in name else 1}, got {val!r}")
    if isinstance(sensor, mi.Sensor):
        sens = sensor
    else:
        sensors = scene.sensors()
        if not sensors:
            raise ReliefError("raster: the scene has no sensor")
        if not isinstance(sensor, (int, np.integer)) or not 0 <= sensor < len(sensors):
            raise ReliefError(f"raster: sensor: expected an index in [0, {len(sensors)}), got {sensor!r}")
        sens = sensors[sensor]
    _support.check(scene, sens, strict=bool(strict))    # every unsupported object named at once
    camera = Camera.from_sensor(sens)

    groups = {}
    for name, obj in _children(scene).items():
        if isinstance(obj, mi.Shape) and obj.class_name().startswith("ShapeGroup"):
            groups[name] = obj
    opts = {"sphere_segments": int(sphere_segments), "disk_segments": int(disk_segments), "groups": groups}
    b = _Builder(materials)
    shapes = list(scene.shapes())
    for k, shape in enumerate(shapes):
        _add_shape(b, k, shape, opts)

    lights = []
    for k, e in enumerate(scene.emitters()):
        kind = _light_kind(e)
        lights.append(Light(k, e, kind, 1 if kind in ("point", "directional") else int(light_samples)))

    mats = lambda ms: mi.Matrix4f(np.ascontiguousarray(np.stack(ms, -1).astype(np.float32))) if ms else dr.zeros(mi.Matrix4f, 0)
    data = SceneData(
        camera=camera,
        positions=mi.Point3f(_cat(b.px, mi.Float), _cat(b.py, mi.Float), _cat(b.pz, mi.Float)),
        normals=mi.Vector3f(_cat(b.nx, mi.Float), _cat(b.ny, mi.Float), _cat(b.nz, mi.Float)),
        uvs=mi.Point2f(_cat(b.u, mi.Float), _cat(b.v, mi.Float)),
        faces=(_cat(b.f0, mi.UInt32), _cat(b.f1, mi.UInt32), _cat(b.f2, mi.UInt32)),
        face_part=_cat(b.fpart, mi.UInt32),
        part_scene_index=mi.Int32([p.scene_index for p in b.parts]),
        part_shape=mi.ShapePtr([p.shape for p in b.parts]),
        part_smooth=mi.Bool(b.smooth), part_flip=mi.Bool(b.flip), part_kind=mi.UInt32(b.kind),
        part_to_world=mats(b.to_world), part_to_object=mats(b.to_object),
        part_two_sided=mi.Bool([_two_sided(p.shape) for p in b.parts]), part_has_uv=mi.Bool(b.has_uv),
        lights=lights, environment=scene.environment(), parts=b.parts,
        has_surface_emitters=any(p.shape.emitter() is not None for p in b.parts),
        import_options={"sensor": sensor, "sensor_object": sens, "sphere_segments": int(sphere_segments),
                        "disk_segments": int(disk_segments), "light_samples": int(light_samples)})
    for k, At in b.attached.items():    # the analytic refinement follows the attached transform
        dr.scatter(data.part_to_world, mi.Matrix4f(At.matrix), mi.UInt32(k))
        dr.scatter(data.part_to_object, dr.rcp(mi.Matrix4f(At.matrix)), mi.UInt32(k))
    return data
