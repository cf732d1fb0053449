"""Mitsuba references for the shadow tests: per pixel centre, whether the
visible point sees each light (``scene.ray_test`` along the shadow ray) and
whether its visible side faces the light; scene builders."""
import drjit as dr
import mitsuba as mi
import numpy as np

from _rayref import T, diffuse, interior, primary_rays, ray_cast, scene, sensor


def _f(v):
    return [float(x) for x in v]


def occlusion(sc, lights, sensor_index=0):
    """For lights [('point', position) | ('directional', towards the light) |
    ('spot', position, target, cutoff degrees)]: list of dicts with (H, W) bool
    arrays ``occluded`` and ``facing`` (the visible side of the surface faces
    the light, inside a spot's cone)."""
    _, ray, si, H, W = primary_rays(sc, sensor_index)
    hit = si.is_valid()
    side = dr.sign(dr.dot(si.n, -ray.d))
    out = []
    for kind, v, *cone in lights:
        if kind in ("point", "spot"):
            L = mi.Point3f(*_f(v))
            sray = si.spawn_ray_to(L)
            to_light = L - si.p
        else:
            to_light = mi.Vector3f(*_f(v))
            sray = si.spawn_ray(to_light)
        occ = sc.ray_test(sray, hit)
        facing = hit & (dr.dot(si.n, to_light) * side > 0)
        if kind == "spot":
            axis = dr.normalize(mi.Vector3f(*_f(np.subtract(cone[0], v))))
            facing &= dr.dot(dr.normalize(si.p - L), axis) > np.cos(np.radians(cone[1]))
        out.append({"occluded": np.array(occ).reshape(H, W), "facing": np.array(facing).reshape(H, W)})
    return out


def comparable(frame, sc):
    """Pixels where our frame and Mitsuba see the same shape, away from silhouettes."""
    ref = ray_cast(sc)
    ours = np.asarray(frame.shape_index)
    return (ours == ref["shape_index"]) & interior(ours) & interior(ref["shape_index"])


def disagreement(frame, sc, lights, which=None):
    """Per light: (fraction of comparable light-facing pixels where frame.lit < 0.5
    differs from the ray test, number of such pixels, number of shadowed ones)."""
    refs = occlusion(sc, lights)
    ok = comparable(frame, sc)
    lit = np.asarray(frame.lit)
    res = []
    for j, r in enumerate(refs):
        if which is not None and j not in which:
            continue
        m = ok & r["facing"]
        bad = m & ((lit[..., j] < 0.5) != r["occluded"])
        res.append((bad.sum() / max(m.sum(), 1), int(m.sum()), int((m & r["occluded"]).sum())))
    return res


GROUND = {"type": "rectangle", "to_world": T().rotate([1, 0, 0], -90).scale(4), "bsdf": diffuse((0.6, 0.6, 0.6))}


def boxes(res=(256, 192), origin=(0.5, 6.0, 5.0), target=(0, 0.3, 0), lights=None, **shapes):
    """Two boxes on a ground plane, lights as Mitsuba dicts."""
    d = {
        "ground": GROUND,
        "box": {"type": "cube", "to_world": T().translate([0, 0.6, 0]).rotate([0, 1, 0], 25).scale(0.5),
                "bsdf": diffuse((0.8, 0.4, 0.2))},
        "box2": {"type": "cube", "to_world": T().translate([1.5, 0.4, -1]).rotate([1, 1, 0], 35).scale(0.3),
                 "bsdf": diffuse((0.3, 0.5, 0.8))},
    }
    d.update(shapes)
    d.update(lights or {})
    return scene({k: v for k, v in d.items() if v is not None}, sensor(origin=origin, target=target, res=res, spp=1))


def point(p, i=10.0):
    return {"type": "point", "position": _f(p), "intensity": {"type": "rgb", "value": [i, i, i]}}


def sun(towards, e=1.0):
    return {"type": "directional", "direction": [-x for x in _f(towards)],
            "irradiance": {"type": "rgb", "value": [e, e, e]}}


def spot(origin, target, cutoff=40.0, i=10.0):
    return {"type": "spot", "to_world": T().look_at(origin=_f(origin), target=_f(target), up=[0, 1, 0]),
            "cutoff_angle": cutoff, "intensity": {"type": "rgb", "value": [i, i, i]}}


def unit(v):
    v = np.asarray(v, np.float64)
    return tuple(float(x) for x in v / np.linalg.norm(v))



def crossings(sc, light, sensor_index=0, max_hits=16):
    """Per pixel centre (H, W): how many surfaces the segment from the visible
    point to the point ``light`` crosses, by repeated ``scene.ray_intersect``:
    the count of a shadow volume of open sheets (each capped towards the
    light), whose parity the XOR method keeps."""
    _, _, si, H, W = primary_rays(sc, sensor_index)
    L = mi.Point3f(*_f(light))
    active = si.is_valid()
    count = dr.zeros(mi.UInt32, dr.width(active))
    ray = si.spawn_ray_to(L)
    for _ in range(max_hits):
        hit = sc.ray_intersect(ray, active)
        active &= hit.is_valid()
        count += dr.select(active, 1, 0)
        ray = hit.spawn_ray_to(L)
    assert not np.array(active).any(), "more crossings than max_hits"
    return np.array(count).reshape(H, W)


def layered_direct(sc, sensor_index=0, max_layers=8, shadows=True, hit_codes=False):
    """Noise-free reference for point, spot and directional lights seen
    through null-transmitting surfaces (mask, null, relief_filter): per pixel
    centre, the sum over the surfaces along the ray of the light transmitted
    to them (the product of the ``eval_null_transmission`` in front) times
    their direct light, ``bsdf.eval`` · ``emitter.sample_direction`` ·
    ``scene.ray_test`` (every surface occludes light, as in Mitsuba's shadow
    rays; ``shadows=False``: none). Returns (H, W, 3); with ``hit_codes``
    also (H, W) int64 codes of the sequence of shapes along each ray."""
    _, ray, si, H, W = primary_rays(sc, sensor_index)
    ctx = mi.BSDFContext()
    color = mi.Spectrum(0.0)
    weight = mi.Spectrum(1.0)
    active = si.is_valid()
    code = np.zeros(H * W, np.int64)
    for _ in range(max_layers):
        if hit_codes:
            idx = np.zeros(H * W, np.int64)
            for k, shape in enumerate(sc.shapes()):
                idx[np.array(active & (si.shape == mi.ShapePtr(shape)))] = k + 1
            code = (code * 131 + idx) % (1 << 61)
        for emitter in sc.emitters():
            ds, spec = emitter.sample_direction(si, mi.Point2f(0.5, 0.5), active)
            blocked = sc.ray_test(si.spawn_ray(ds.d) if ds.dist[0] == float("inf") else si.spawn_ray_to(ds.p),
                                  active) if shadows else dr.zeros(mi.Bool, dr.width(active))
            f = si.bsdf().eval(ctx, si, si.to_local(ds.d), active)
            color += dr.select(active & ~blocked, weight * f * spec, 0.0)
        weight *= dr.select(active, si.bsdf().eval_null_transmission(si, active), 0.0)
        active &= dr.any(weight > 0)
        si = sc.ray_intersect(si.spawn_ray(ray.d), active)
        active &= si.is_valid()
        # one kernel per layer (the traced graph would otherwise grow with every layer)
        dr.eval(color, weight, active, si)
        if not dr.any(active):
            break
    assert not np.array(active).any(), "more layers than max_layers"
    c = np.array(color)
    c = (c.T if c.shape[0] == 3 else c).reshape(H, W, 3)
    return (c, code.reshape(H, W)) if hit_codes else c
