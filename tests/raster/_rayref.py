"""Mitsuba references for the rasterizer tests: ray casts through pixel centres
(the rays sensor.sample_ray gives for ((x + 0.5)/W, (y + 0.5)/H)) and small
scene builders."""
import drjit as dr
import mitsuba as mi
import numpy as np

from scenes.common import diffuse, mesh, scene, sensor  # noqa: F401 (the tests' builders)

T = mi.ScalarTransform4f


def primary_rays(sc, sensor_index=0):
    """(sensor, ray, first hit, H, W) of the rays through every pixel centre."""
    s = sc.sensors()[sensor_index]
    W, H = s.film().crop_size()
    y, x = np.mgrid[0:H, 0:W]
    pos = mi.Point2f(((x + 0.5) / W).ravel().astype(np.float32), ((y + 0.5) / H).ravel().astype(np.float32))
    ray, _ = s.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5))
    return s, ray, sc.ray_intersect(ray), H, W


def ray_cast(sc, sensor_index=0):
    """Per pixel centre: dict of hit (H, W) bool, shape index (-1 background),
    depth (distance from the eye), normal (shading), uv, as numpy."""
    s, ray, si, H, W = primary_rays(sc, sensor_index)
    eye = np.array(mi.traverse(s)["to_world"].matrix).reshape(4, 4)[:3, 3]
    # distance from the eye to the ray's start along the ray (perspective: the
    # near plane; orthographic: camera z of the near plane, its rays start there)
    near_t = np.array(dr.dot(ray.o - mi.Point3f(*[float(v) for v in eye]), ray.d))
    hit = np.array(si.is_valid()).reshape(H, W)
    index = np.full(H * W, -1)
    for k, shape in enumerate(sc.shapes()):
        index[np.array(si.shape == mi.ShapePtr(shape))] = k
    vec = lambda v, c: np.array(v).reshape(c, -1).T.reshape(H, W, c) if np.array(v).shape[0] == c \
        else np.array(v).reshape(H, W, c)
    return {"hit": hit, "shape_index": index.reshape(H, W),
            "depth": np.where(hit, np.array(si.t).reshape(H, W) + near_t.reshape(H, W), np.inf),
            "normal": vec(si.sh_frame.n, 3), "uv": vec(si.uv, 2), "d": vec(ray.d + mi.Vector3f(dr.zeros(mi.Float, H * W)), 3)}


def interior(index: np.ndarray, normal: np.ndarray | None = None) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood shows the same shape (and, if given,
    nearly the same normal): away from silhouettes and creases."""
    ok = index >= 0
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            nb = np.roll(np.roll(index, dy, 0), dx, 1)
            ok &= nb == index
            if normal is not None:
                nn = np.roll(np.roll(normal, dy, 0), dx, 1)
                ok &= (nn * normal).sum(-1) > 0.9
    ok[0, :] = ok[-1, :] = False
    ok[:, 0] = ok[:, -1] = False
    return ok


def steady(*maps):
    """Pixels whose 3 x 3 neighbourhood has the same value in every map (no edges)."""
    ok = np.ones(maps[0].shape, bool)
    for m in maps:
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                ok &= np.roll(np.roll(m, dy, 0), dx, 1) == m
    ok[0, :] = ok[-1, :] = ok[:, 0] = ok[:, -1] = False
    return ok


def magnified(sc, texels):
    """Pixels (interior to their shape) whose neighbours' uv, by Mitsuba ray
    casts through the pixel centres, lie within half a texel of theirs (u
    and v wrap at the seams): the map is magnified there.  Not so at the
    disk's centre or a sphere's poles, where the texture converges."""
    ref = ray_cast(sc)
    uv = ref["uv"]
    ok = interior(ref["shape_index"])
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            step = np.abs(np.roll(np.roll(uv, dy, 0), dx, 1) - uv)
            ok &= (np.minimum(step, 1 - step) * texels <= 0.5).all(-1)
    return ok
