"""Depth, normals, uv and shape index of random scenes (spheres given by centre
and radius or by to_world, disks, open cylinders, cubes, rectangles, convex
meshes; perspective and orthographic sensors of odd sizes, some mirrored) against Mitsuba ray
casts through the pixel centres, and the analytic shapes' depth against their
exact hit in double precision.

A float32 ray/surface hit is off by about its rounding over the cosine of
the incidence angle, so depth is checked as relative error x |cos|.  Pixels
where the two renderers hit different faces of one shape (cube edges: a tie)
are left out by requiring their normals to agree.  Mitsuba's own open
cylinder is up to 2e-5 off the exact hit; cylinders are held to the exact one."""
import os

import drjit as dr
import mitsuba as mi
import numpy as np
from scipy.spatial import ConvexHull

import raster
from _rayref import T, primary_rays, ray_cast

DEPTH_REL_COS = 1e-6      # relative depth error x |cos(incidence)| (measured 3.6e-7 vs Mitsuba, 2.5e-7 exact)
NORMAL_1_MINUS_COS = 3e-7
UV_ABS = 1e-4             # spheres, disks and meshes, |cos| > 0.05 (measured 3.9e-5)
SCENES = 24


def _unit(v):
    return (v / np.linalg.norm(v)).tolist()


def _convex_mesh(rng, name, to_world):
    P = rng.normal(size=(12, 3))
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    F = ConvexHull(P).simplices
    F = np.array([f if np.dot(np.cross(P[f[1]] - P[f[0]], P[f[2]] - P[f[0]]), P[f].mean(0)) > 0 else f[::-1]
                  for f in F])
    M = np.array(to_world.matrix, float).reshape(4, 4)
    mesh = mi.Mesh(name, len(P), len(F), has_vertex_normals=bool(rng.integers(2)))
    p = mi.traverse(mesh)
    p["vertex_positions"] = mi.Float((P @ M[:3, :3].T + M[:3, 3]).astype(np.float32).ravel())
    p["faces"] = mi.UInt32(F.astype(np.uint32).ravel())
    p.update()
    if mesh.has_vertex_normals():
        mesh.recompute_vertex_normals()
    return mesh


def _random_scene(rng):
    """(scene, {shape id: (kind, to_world)} of the analytic shapes)."""
    shapes, analytic = {}, {}
    for k in range(3):
        kind = ["sphere", "sphere_xf", "sphere_ns", "sphere_axis", "disk", "cylinder", "cube", "rectangle",
                "mesh"][rng.integers(9)]
        a = 2 * np.pi * k / 3 + rng.uniform(-0.3, 0.3)
        c = [1.1 * np.cos(a), rng.uniform(-0.3, 0.3), 1.1 * np.sin(a)]
        rot = T().rotate(_unit(rng.normal(size=3)), float(rng.uniform(0, 360)))
        r = float(rng.uniform(0.2, 0.5))
        sid = f"s{k}"
        if kind == "sphere":
            shapes[sid] = {"type": "sphere", "center": c, "radius": r}
            analytic[sid] = ("sphere", T().translate(c) @ T().scale(r))
            continue
        scale = [r, r, r] if kind in ("sphere_xf", "disk") else [r, r, float(rng.uniform(0.2, 0.8))] \
            if kind == "cylinder" else rng.uniform(0.2, 0.5, 3).tolist()
        m = T().translate(c) @ rot @ T().scale(scale)
        if kind == "mesh":
            shapes[sid] = _convex_mesh(rng, sid, m)
            continue
        if kind == "sphere_axis":
            # rotate() about a non-unit axis: its matrix is no rotation and its
            # stored inverse is not the matrix's inverse; sphere.cpp takes the
            # centre and radius of the matrix itself
            # (|axis| near 1: the matrix scales by about |axis|^2, and a sphere of
            # radius 3 around the eye put Mitsuba's own float32 hit 1.6e-6 off
            # the exact one, where the raster's was 2.5e-7)
            axis = np.array(_unit(rng.normal(size=3))) * rng.uniform(0.8, 1.25)
            m = T().translate(c) @ T().rotate(axis.tolist(), float(rng.uniform(20, 160))) @ T().scale(r)
        if kind in ("sphere_ns", "sphere_axis"):
            # a non-uniform scale: Mitsuba warns and traces the round sphere
            # about M's translation of radius |M (1, 0, 0)| (sphere.cpp)
            shapes[sid] = {"type": "sphere", "to_world": m}
            A = np.array(m.matrix, float).reshape(4, 4)
            round_m = np.eye(4)
            round_m[:3, :3] *= np.linalg.norm(A[:3, 0])
            round_m[:3, 3] = A[:3, 3]
            # (its uv is left out: Mitsuba's follows neither M nor T Q r)
            analytic[sid] = ("sphere_ns", mi.ScalarTransform4f(round_m))
            continue
        shapes[sid] = {"type": kind.replace("_xf", ""), "to_world": m, "flip_normals": bool(rng.uniform() < 0.3)}
        if kind in ("sphere_xf", "disk", "cylinder"):
            analytic[sid] = (kind.replace("_xf", ""), m)
    eye = np.array(_unit(rng.normal(size=3))) * rng.uniform(3, 8)
    tw = T().look_at(origin=eye.tolist(), target=rng.uniform(-0.3, 0.3, 3).tolist(), up=[0, 1, 0])
    if rng.uniform() < 0.3:
        # a mirroring camera, which Mitsuba accepts (it turns every winding in
        # camera space: closed meshes showed their far side)
        tw = tw @ T().scale([-1, 1, 1])
    film = {"type": "hdrfilm", "width": int(rng.integers(17, 48)), "height": int(rng.integers(17, 48)),
            "rfilter": {"type": "box"}}
    if rng.uniform() < 0.3:
        sensor = {"type": "orthographic", "to_world": tw @ T().scale([1.5, 1.5, 1]), "film": film}
    else:
        sensor = {"type": "perspective", "fov": float(rng.uniform(20, 60)), "to_world": tw, "film": film}
    return mi.load_dict({"type": "scene", **shapes, "sensor": sensor}), analytic


def _steady(ids):
    """Pixels whose four neighbours carry the same id (image borders count as steady)."""
    p = np.pad(ids, 1, mode="edge")
    return (p[1:-1, 1:-1] == p[:-2, 1:-1]) & (p[1:-1, 1:-1] == p[2:, 1:-1]) & \
        (p[1:-1, 1:-1] == p[1:-1, :-2]) & (p[1:-1, 1:-1] == p[1:-1, 2:])


def _prim_index(sc):
    """(shape, triangle) of Mitsuba's hit through each pixel centre as one id; -1: none."""
    _, _, si, H, W = primary_rays(sc)
    shape = np.full(H * W, -1, np.int64)
    for k, s in enumerate(sc.shapes()):
        shape[np.array(si.shape == mi.ShapePtr(s))] = k
    return np.where(shape >= 0, shape * 2 ** 32 + np.array(si.prim_index, np.int64), -1).reshape(H, W)


def _exact_depth(sc, kind, to_world):
    """Distance from the eye to the first hit of each pixel-centre ray (Mitsuba's
    float32 rays) on one analytic shape, solved in double precision; inf: none."""
    s, ray, _, H, W = primary_rays(sc)
    n = H * W
    o = np.array(ray.o + mi.Vector3f(dr.zeros(mi.Float, n)), float).reshape(3, -1).T
    d = np.array(ray.d + mi.Vector3f(dr.zeros(mi.Float, n)), float).reshape(3, -1).T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    eye = np.array(mi.traverse(s)["to_world"].matrix, float).reshape(4, 4)[:3, 3]
    Mi = np.linalg.inv(np.array(to_world.matrix, float).reshape(4, 4))
    ol, dl = o @ Mi[:3, :3].T + Mi[:3, 3], d @ Mi[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        if kind == "disk":
            t = -ol[:, 2] / dl[:, 2]
            p = ol + t[:, None] * dl
            t = np.where((t > 0) & ((p[:, :2] ** 2).sum(1) <= 1), t, np.inf)
        else:
            kind = "sphere" if kind == "sphere_ns" else kind
            w = np.array([1.0, 1.0, 1.0 if kind == "sphere" else 0.0])
            A, B, C = (dl * dl * w).sum(1), (ol * dl * w).sum(1), (ol * ol * w).sum(1) - 1
            disc = B * B - A * C
            roots = [(-B - np.sqrt(np.maximum(disc, 0))) / A, (-B + np.sqrt(np.maximum(disc, 0))) / A]
            t = np.full(n, np.inf)
            for root in roots[::-1]:
                z = ol[:, 2] + root * dl[:, 2]
                ok = (disc >= 0) & (root > 0) & ((kind == "sphere") | ((z >= 0) & (z <= 1)))
                t = np.where(ok, root, t)
    return (t + ((o - eye) * d).sum(1)).reshape(H, W)


def test_random_scenes_match_ray_casts_and_exact_hits():
    seed = int.from_bytes(os.urandom(4), "little")
    rng = np.random.default_rng(seed)
    checked = {"depth": 0, "exact": 0, "uv": 0}
    for _ in range(SCENES):
        sc, analytic = _random_scene(rng)
        ref = ray_cast(sc)
        f = raster.render(sc, shading="albedo").numpy()
        # triangles of a tessellated shape lie inside it: coverage may differ
        # only next to a silhouette of Mitsuba's image
        mismatch = f["shape_index"] != ref["shape_index"]
        assert not (mismatch & _steady(ref["shape_index"])).any(), (seed, np.argwhere(mismatch)[:5])
        cos = np.abs((ref["normal"] * ref["d"]).sum(-1))
        # away from the edges between two triangles or faces (ties)
        same_face = ~mismatch & ref["hit"] & _steady(_prim_index(sc))
        for k, shape in enumerate(sc.shapes()):
            m = same_face & (ref["shape_index"] == k)
            if not m.any():
                continue
            kind = analytic.get(shape.id(), ("",))[0]
            dots = (f["normal"][m] * ref["normal"][m]).sum(-1)
            assert 1 - dots.min() <= NORMAL_1_MINUS_COS, (seed, shape.id(), 1 - dots.min())
            if kind != "cylinder":
                rel = np.abs(f["depth"][m] - ref["depth"][m]) / ref["depth"][m]
                assert (rel * cos[m]).max() <= DEPTH_REL_COS, (seed, shape.class_name(), (rel * cos[m]).max())
                checked["depth"] += int(m.sum())
            if kind:
                exact = _exact_depth(sc, *analytic[shape.id()])[m]
                ok = np.isfinite(exact)
                rel = np.abs(f["depth"][m][ok] - exact[ok]) / exact[ok]
                assert (rel * cos[m][ok]).max(initial=0) <= DEPTH_REL_COS, (seed, kind, (rel * cos[m][ok]).max())
                checked["exact"] += int(ok.sum())
            # meshes: their texture coordinates, or without any Mitsuba's barycentrics (b1, b2)
            if kind in ("sphere", "disk") or shape.is_mesh():
                g = m & (cos > 0.05)
                du = np.abs(f["uv"][g] - ref["uv"][g])
                du[..., 0] = np.minimum(du[..., 0], np.abs(1 - du[..., 0]))    # u wraps at phi = 0
                assert du.max(initial=0) <= UV_ABS, (seed, kind, du.max())
                checked["uv"] += int(g.sum())
    assert min(checked.values()) > 200, (seed, checked)
