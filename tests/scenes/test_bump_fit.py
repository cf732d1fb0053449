"""scenes.bump_fit.generated: every view sees the whole plane (Mitsuba ray
casts from each sensor to points of the plane), on random seeds."""
import drjit as dr
import mitsuba as mi
import numpy as np

from scenes import bump_fit as bf


def test_no_light_hides_the_plane_from_a_view():
    """An area light between a camera and the plane left a training view
    (and, on seed 14, the held-out view) seeing the light's back: 10 of the
    first 200 seeds had one. A ray from every sensor's eye to each of 7x7
    points of the plane must hit the plane first."""
    base = int(np.random.SeedSequence().entropy % 100_000)
    g = np.linspace(-0.95, 0.95, 7) * bf.PLANE_HALF
    px, pz = (a.ravel() for a in np.meshgrid(g, g))
    # seeds 13, 14 and 68 were among the blocked ones before the fix
    for seed in [13, 14, 68] + [base + k for k in range(30)]:
        kind = bf.MAP_KINDS[seed % 3]
        d, _ = bf.generated(seed, kind, res=16, height_res=8)
        scene = mi.load_dict(d)
        plane = [s for s in scene.shapes() if s.id() == "plane"][0]
        for i, sensor in enumerate(scene.sensors()):
            eye = np.array(sensor.world_transform().matrix)[:3, 3].ravel()
            o = mi.Point3f(*(mi.Float(np.full(px.size, c)) for c in eye))
            target = mi.Point3f(mi.Float(px), mi.Float(np.zeros(px.size)), mi.Float(pz))
            si = scene.ray_intersect(mi.Ray3f(o, dr.normalize(target - o)))
            on_plane = np.array(si.is_valid() & (si.shape == mi.ShapePtr(plane)))
            assert on_plane.all(), (seed, kind, i, int((~on_plane).sum()))
