"""Object-precision shadows (raster.shadows.shadow_polygons) against independent
references: the analytic sunlit fraction of a wall under an overhang,
Monte Carlo lit areas from Mitsuba's ``scene.ray_test`` on random scenes
(open sheets, non-convex casters, touching and interpenetrating boxes,
coplanar faces, cyclic overlaps, faces behind a point light, dozens of
overlapping shadows), Mitsuba's PLY loader reading the exported model."""
import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from mitsuba_plugins import ReliefError
from raster.shadows import shadow_polygons as sp
from _polygonscenes import random_scene
from _rayref import T, diffuse, mesh

# -- the analytic reference ------------------------------------------------------------


def overhang_scene(alt, az, H, gap, D, two_sided=False):
    """A wall (x in [-0.5, 0.5], y in [0, H], facing +z) under an overhang of
    depth D at height H + gap, 2000 wide (infinitely wide for these angles)."""
    towards = [math.sin(az) * math.cos(alt), math.sin(alt), math.cos(az) * math.cos(alt)]
    wall_bsdf = {"type": "twosided", "bsdf": diffuse((0.5, 0.5, 0.5))} if two_sided else diffuse((0.5, 0.5, 0.5))
    return mi.load_dict({
        "type": "scene",
        "wall": {"type": "rectangle", "to_world": T().translate([0, H / 2, 0]).scale([0.5, H / 2, 1]),
                 "bsdf": wall_bsdf},
        "overhang": {"type": "rectangle", "bsdf": diffuse((0.5, 0.5, 0.5)),
                     "to_world": T().translate([0, H + gap, D / 2]).rotate([1, 0, 0], 90).scale([1000, D / 2, 1])},
        "sun": {"type": "directional", "direction": [-x for x in towards]},
    }, optimize=False)


def test_wall_under_an_overhang_matches_the_profile_angle_formula():
    rng = np.random.default_rng(15)
    for _ in range(8):
        alt = math.radians(rng.uniform(5, 80))
        az = math.radians(rng.uniform(-75, 75))            # sun azimuth minus the wall's
        H, gap, D = rng.uniform(1, 3), rng.uniform(0, 0.5), rng.uniform(0.3, 1.5)
        area, lit = sp.build(overhang_scene(alt, az, H, gap, D)).lit_area()["wall"]
        tan_profile = math.tan(alt) / math.cos(az)           # profile angle: tan(altitude) / cos(azimuth difference)
        expected = 1 - min(max((D * tan_profile - gap) / H, 0.0), 1.0)
        assert area == pytest.approx(H, rel=1e-6)
        assert abs(lit / area - expected) < 1e-6, (alt, az, H, gap, D)


def test_sun_behind_a_single_sided_wall_lights_nothing_unless_two_sided():
    # sun behind the wall (azimuth 180 degrees): the wall's front side is dark
    sc = overhang_scene(math.radians(30), math.radians(180), 2.0, 0.3, 1.0)
    assert sp.build(sc).lit_area()["wall"][1] == 0.0
    area, lit = sp.build(overhang_scene(math.radians(30), math.radians(180), 2.0, 0.3, 1.0,
                                        two_sided=True)).lit_area()["wall"]
    # two sides, each a surface: the back side faces the sun; the overhang is in front, no shadow
    assert area == pytest.approx(4.0, rel=1e-6) and lit == pytest.approx(2.0, rel=1e-6)


# -- Monte Carlo with Mitsuba ray tests --------------------------------------------------

def monte_carlo_lit_area(sc, kind, L, cone=None, n=1 << 16, seed=3):
    """{shape id: (area, lit area, standard error)} from uniform points
    (``shape.sample_position``) and ``scene.ray_test`` towards the light."""
    sampler = mi.load_dict({"type": "independent"})
    out = {}
    for k, shape in enumerate(sc.shapes()):
        sampler.seed(seed + k, n)
        ps = shape.sample_position(0.0, sampler.next_2d())
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.p, si.n = ps.p, ps.n
        if kind == "directional":
            to_light = mi.Vector3f(*[float(x) for x in L])
            ray = si.spawn_ray(to_light)
        else:
            Lp = mi.Point3f(*[float(x) for x in L])
            to_light = Lp - si.p
            ray = si.spawn_ray_to(Lp)
        two = bool(int(shape.bsdf().flags()) & int(mi.BSDFFlags.BackSide))
        cos = dr.dot(si.n, to_light)
        ok = (dr.abs(cos) > 0) if two else (cos > 0)
        if cone is not None:
            axis, cutoff = cone
            ok &= dr.dot(dr.normalize(-to_light), mi.Vector3f(*[float(x) for x in axis])) > math.cos(cutoff)
        unoccluded = ok & ~sc.ray_test(ray, ok)
        p = float(dr.count(unoccluded)[0]) / n
        A = float(shape.surface_area()[0])
        out[shape.id()] = ((2 if two else 1) * A, A * p, A * math.sqrt(max(p * (1 - p), 1.0 / n) / n))
    return out


LIGHTS = {
    # a point light among the objects: faces on every side of it, some behind it
    "point": ({"type": "point", "position": [0.2, 1.4, 0.9], "intensity": {"type": "rgb", "value": 5.0}},
              ("point", (0.2, 1.4, 0.9), None)),
    "sun": ({"type": "directional", "direction": [-0.35, -0.8, -0.45]},
            ("directional", tuple(np.array([0.35, 0.8, 0.45]) / np.linalg.norm([0.35, 0.8, 0.45])), None)),
    "spot": ({"type": "spot", "cutoff_angle": 35.0,
              "to_world": T().look_at(origin=[2.5, 3.5, 2.0], target=[0, 0, 0], up=[0, 1, 0])},
             ("point", (2.5, 3.5, 2.0), ((-2.5, -3.5, -2.0), math.radians(35.0)))),
}


@pytest.mark.parametrize("name", list(LIGHTS))
def test_lit_areas_match_monte_carlo_ray_tests_on_random_scenes(name):
    emitter, (kind, L, cone) = LIGHTS[name]
    if cone is not None:
        cone = (tuple(np.array(cone[0]) / np.linalg.norm(cone[0])), cone[1])
    for seed in (1, 2):
        sc = random_scene(seed, emitter)
        ours = sp.build(sc).lit_area()
        ref = monte_carlo_lit_area(sc, kind, L, cone)
        assert set(ours) == set(ref)
        partial = 0
        for sid, (area, lit, se) in ref.items():
            assert ours[sid][0] == pytest.approx(area, rel=1e-5), sid
            assert abs(ours[sid][1] - lit) <= 4 * se + 1e-6 * area, (seed, sid, ours[sid][1], lit, se)
            partial += 0.02 < lit / area < 0.98
        assert partial >= 4          # the scenes have real partial shadows


def test_several_lights_light_only_what_all_of_them_light():
    sun, (_, S, _) = LIGHTS["sun"]
    bulb, (_, B, _) = LIGHTS["point"]
    sc = random_scene(4, sun, bulb=bulb)
    both = sp.build(sc, light=[0, 1]).lit_area()
    # Monte Carlo of "unoccluded towards both": product of both tests per point
    sampler = mi.load_dict({"type": "independent"})
    n = 1 << 16
    for k, shape in enumerate(sc.shapes()):
        sampler.seed(11 + k, n)
        ps = shape.sample_position(0.0, sampler.next_2d())
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.p, si.n = ps.p, ps.n
        sd, bp = mi.Vector3f(*map(float, S)), mi.Point3f(*map(float, B))
        two = bool(int(shape.bsdf().flags()) & int(mi.BSDFFlags.BackSide))
        c1, c2 = dr.dot(si.n, sd), dr.dot(si.n, bp - si.p)
        ok = (dr.abs(c1) > 0) & (dr.abs(c2) > 0) & (c1 * c2 > 0) if two else (c1 > 0) & (c2 > 0)
        ok &= ~sc.ray_test(si.spawn_ray(sd), ok)
        ok &= ~sc.ray_test(si.spawn_ray_to(bp), ok)
        p = float(dr.count(ok)[0]) / n
        A = float(shape.surface_area()[0])
        se = A * math.sqrt(max(p * (1 - p), 1.0 / n) / n)
        assert abs(both[shape.id()][1] - A * p) <= 4 * se + 1e-6 * A, shape.id()



def sunlit_fraction(sc, shape, towards, n=1 << 14, seed=5):
    """(fraction, standard error) of ``shape``'s area that the sun's rays reach
    first and on the side its Mitsuba shading normal points to: a ray from far
    towards the sun back to each uniform point (``sample_position``) must hit
    that point, and ``si.sh_frame.n`` (flip_normals and a mirroring to_world
    as Mitsuba applies them) must face the sun."""
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(seed, n)
    p = shape.sample_position(0.0, sampler.next_2d()).p
    d = mi.Vector3f(*[float(x) for x in towards])
    si = sc.ray_intersect(mi.Ray3f(p + 20.0 * d, -d))
    lit = si.is_valid() & (dr.abs(si.t - 20.0) < 1e-3) & (dr.dot(si.sh_frame.n, d) > 0)
    f = float(dr.count(lit)[0]) / n
    return f, math.sqrt(max(f * (1 - f), 1.0 / n) / n)


@pytest.mark.parametrize("kind", ["rectangle", "disk", "cube", "sphere"])
def test_front_is_where_mitsubas_normal_points_under_mirroring_transforms(kind):
    """A mirroring to_world turns the winding of the triangles but not
    Mitsuba's normals (lit_area counted a mirrored rectangle, disk or cube as
    facing away from the sun); flip_normals turns both."""
    towards = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])
    lie_flat = T().rotate([1, 0, 0], -90) if kind in ("rectangle", "disk") else T().translate([0, 0.6, 0])
    for mirror in ([1, 1, 1], [-1, 1, 1], [1, 1, -1], [-1, -1, -1]):
        for flip in (False, True):
            sc = mi.load_dict({"type": "scene",
                               "obj": {"type": kind, "to_world": lie_flat @ T().scale(mirror), "flip_normals": flip,
                                       "bsdf": diffuse((0.5, 0.5, 0.5))},
                               "sun": {"type": "directional", "direction": (-towards).tolist()}}, optimize=False)
            area, lit = sp.build(sc).lit_area()["obj"]
            f, se = sunlit_fraction(sc, sc.shapes()[0], towards)
            # spheres and disks are their tessellation: 2e-3 of the area
            assert abs(lit / area - f) <= 4 * se + 2e-3, (kind, mirror, flip, lit / area, f)


# -- meshes, PLY, errors --------------------------------------------------------------------

def test_ply_export_reads_back_in_mitsuba_with_the_lit_and_shadowed_areas(tmp_path):
    emitter = LIGHTS["sun"][0]
    sc = random_scene(5, emitter)
    model = sp.build(sc)
    path = tmp_path / "model.ply"
    model.write_ply(str(path))
    ply = mi.load_dict({"type": "ply", "filename": str(path)})
    area, lit = map(sum, zip(*model.lit_area().values()))
    two_sided_area = sum(float(s.surface_area()[0]) for s in sc.shapes()
                         if int(s.bsdf().flags()) & int(mi.BSDFFlags.BackSide))
    # the PLY holds each face once: lit + shadowed = the one-sided total
    assert float(ply.surface_area()[0]) == pytest.approx(area - two_sided_area, rel=1e-5)
    V, F, src = model.mesh("lit")
    tri_area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum()
    assert tri_area == pytest.approx(lit, rel=1e-6)
    assert not list(tmp_path.glob(".tmp-*"))


def test_bad_lights_raise_one_line_errors():
    sc = mi.load_dict({"type": "scene", "ground": {"type": "rectangle"},
                       "area": {"type": "rectangle", "to_world": T().translate([0, 0, 2]),
                                "emitter": {"type": "area"}}})
    with pytest.raises(ReliefError, match="not a point, spot or directional light"):
        sp.build(sc, light=0)
    with pytest.raises(ReliefError, match="light: expected an index"):
        sp.build(sc, light=3)
    for bad in (True, 1.0, "0", [], [False]):
        with pytest.raises(ReliefError, match=r"^raster.shadows.shadow_polygons: light: expected an"):
            sp.build(sc, light=bad)
    with pytest.raises(ReliefError, match="light: the scene has no emitters$"):
        sp.build(mi.load_dict({"type": "scene", "ground": {"type": "rectangle"}}))


def test_hundreds_of_overlapping_shadows_no_figure_cap():
    # 150 triangles in a slab over a floor: points of the floor lie in the
    # shadows of dozens of them at once (EnergyPlus caps the overlaps it resolves)
    rng = np.random.default_rng(7)
    tris = rng.normal(size=(150, 3, 3)) * 0.2 + rng.uniform([-0.1, 1.0, -0.1], [0.1, 1.6, 0.1], (150, 1, 3))
    sc = mi.load_dict({"type": "scene",
                       "floor": mesh("floor", [[-1.5, 0, -1.5], [1.5, 0, -1.5], [1.5, 0, 1.5], [-1.5, 0, 1.5]], [[0, 2, 1], [0, 3, 2]]),
                       "slab": mesh("slab", tris.reshape(-1, 3), np.arange(450).reshape(-1, 3)),
                       "sun": {"type": "directional", "direction": [-0.2, -1.0, -0.1]}}, optimize=False)
    d = np.array([0.2, 1.0, 0.1]) / np.linalg.norm([0.2, 1.0, 0.1])
    # the most triangles a ray to the sun crosses, over a grid of floor points
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    n = np.cross(b - a, c - a)
    depth = 0
    for x in np.linspace(-0.8, 0.3, 23):
        for z in np.linspace(-0.8, 0.3, 23):
            P = np.array([x, 0.0, z])
            t = np.einsum("mc,mc->m", a - P, n) / (n @ d)
            X = P + t[:, None] * d
            inside = [np.einsum("mc,mc->m", np.cross(q1 - q0, X - q0), n) >= 0 for q0, q1 in ((a, b), (b, c), (c, a))]
            depth = max(depth, int((inside[0] & inside[1] & inside[2] & (t > 0)).sum()))
    assert depth >= 15
    ours = sp.build(sc).lit_area()["floor"]
    area, lit, se = monte_carlo_lit_area(sc, "directional", d, n=1 << 18)["floor"]
    assert 0.05 < lit / area < 0.95
    assert abs(ours[1] - lit) <= 4 * se
