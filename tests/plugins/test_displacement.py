"""maps.displace: the displaced surface against the analytic height field
(Mitsuba ray casts), against Mitsuba's built-in bump map at small amplitude,
gradients against central finite differences, and bad input (raster
coverage: tests/raster/test_displacement_raster.py)."""
import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from mitsuba_plugins import ReliefError, maps
from mitsuba_plugins.displacement import midpoint_topology
from scenes.displacement import grid_mesh

T = mi.ScalarTransform4f
TWO_PI = 2 * np.pi


def _field(seed, terms=3):
    """A random periodic height function f(u, v) (integer frequencies up to 2)
    and a bound on its second derivatives per direction."""
    rng = np.random.default_rng(seed)
    k = rng.integers(-2, 3, size=(terms, 2))
    k[np.all(k == 0, axis=1)] = (1, 1)
    a = rng.uniform(0.05, 0.12, terms)
    phase = rng.uniform(0, TWO_PI, terms)
    f = lambda u, v: 0.5 + sum(a[i] * np.sin(TWO_PI * (k[i, 0] * u + k[i, 1] * v) + phase[i])
                               for i in range(terms))
    grad = lambda u, v: sum(a[i] * TWO_PI * np.cos(TWO_PI * (k[i, 0] * u + k[i, 1] * v) + phase[i])
                            * k[i][:, None] for i in range(terms))
    return f, grad, (a, k)


def _texels(f, h, w):
    v, u = (np.mgrid[0:h, 0:w] + 0.5) / np.array([h, w])[:, None, None]   # row i: v = (i + 1/2)/H
    return f(u, v).astype(np.float32)


def _rotation(seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.linalg.det(q))
    m = np.eye(4)
    m[:3, :3] = q
    m[:3, 3] = np.random.default_rng(seed + 1).uniform(-1, 1, 3)
    return T(m.astype(np.float32)), m


def _scene(shapes, **more):
    return mi.load_dict({"type": "scene", **shapes, **more}, optimize=False)


def _cast(sc, origins, directions):
    ray = mi.Ray3f(mi.Point3f(*origins.T.astype(np.float32)), mi.Vector3f(*directions.T.astype(np.float32)))
    return sc.ray_intersect(ray)


@pytest.mark.parametrize("seed", [1, 2])
def test_depth_follows_the_analytic_height_field(seed):
    f, _, (a, k) = _field(seed)
    H, W, cells, s, scale = 96, 128, 8, 4, 0.4
    to_world, m = _rotation(seed)
    D = _texels(f, H, W)
    mesh = maps.displace(grid_mesh("tile", cells, to_world), D, scale=scale, subdivisions=s)
    assert mesh.face_count() == 2 * cells * cells * 4 ** s
    sc = _scene({"tile": mesh})
    # Rays against the tile's normal from 10 units above random points of its interior.
    rng = np.random.default_rng(seed + 10)
    u, v = rng.uniform(0.02, 0.98, (2, 4000))
    base = np.stack([2 * u - 1, 2 * v - 1, np.zeros_like(u)], 1) @ m[:3, :3].T + m[:3, 3]
    n = m[:3, :3] @ [0, 0, 1.0]
    si = _cast(sc, base + 10 * n, np.tile(-n, (len(u), 1)))
    assert np.all(np.array(si.is_valid()))
    height = 10 - np.array(si.t, np.float64)
    expected = scale * (f(u, v) - 0.5)
    # Two interpolations separate them: bilinear of the texels (spacing
    # 1/W, 1/H) and linear over the triangles (legs of 1/(cells 2^s) in uv),
    # each within (du^2 |f_uu| + 2 du dv |f_uv| + dv^2 |f_vv|) / 8.
    du_tri = 1 / (cells * 2 ** s)
    bound = lambda du, dv: sum(a[i] * TWO_PI ** 2 * (abs(k[i, 0]) * du + abs(k[i, 1]) * dv) ** 2 / 8
                               for i in range(len(a)))
    tol = scale * (bound(1 / W, 1 / H) + 3 * bound(du_tri, du_tri)) + 2e-5
    err = np.abs(height - expected)
    assert err.max() <= tol
    # half a texel off in u (a texel convention without the 1/2) would exceed it
    shifted = scale * (f(u - 0.5 / W, v) - 0.5)
    assert np.abs(shifted - expected).max() > 2 * tol


def test_subdivision_topology_is_closed_and_counts():
    # a tetrahedron stays closed: every edge is shared by exactly two triangles
    faces = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]])
    f, parents = midpoint_topology(faces, 4, 2)
    assert len(f) == 4 * 16 and sum(len(p) for p in parents) == 6 + 24
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    assert np.all(counts == 2)
    V, E, F = 4 + 6 + 24, len(counts), len(f)
    assert V - E + F == 2       # Euler characteristic of the sphere


def _bump_normals(sc, si):
    """The built-in bumpmap's perturbed normal (world space) at ``si``, read
    from its nested diffuse BSDF: f(wo) = (n' . wo) / pi."""
    a, c = 0.3, float(np.sqrt(1 - 0.09))
    wos = [mi.Vector3f(a, 0, c), mi.Vector3f(-a, 0, c), mi.Vector3f(0, a, c), mi.Vector3f(0, -a, c)]
    bsdf = si.bsdf()
    fs = [np.array(bsdf.eval(mi.BSDFContext(), si, wo, si.is_valid()))[0] for wo in wos]
    n = mi.Vector3f((fs[0] - fs[1]) / a, (fs[2] - fs[3]) / a, (fs[0] + fs[1]) / c)
    return np.array(si.to_world(dr.normalize(n))).T


def test_bump_and_displacement_shade_alike_at_small_amplitude():
    f, grad, _ = _field(5)
    # the bump map differentiates the bilinear interpolant (a cell-wise
    # constant slope): its error is first order in the texel size
    H = W = 256
    D = _texels(f, H, W)
    scale = 0.01
    to_world, m = _rotation(5)
    white = {"type": "diffuse", "reflectance": {"type": "rgb", "value": 1.0}}
    bump = {"type": "bumpmap", "use_shadowing_function": False, "scale": scale, "bsdf": white,
            "height": {"type": "bitmap", "bitmap": mi.Bitmap(D[..., None]), "raw": True}}
    flat = _scene({"tile": grid_mesh("flat", 16, to_world, bsdf=bump)})
    disp = _scene({"tile": maps.displace(grid_mesh("tile", 16, to_world), D, scale, subdivisions=3)})
    rng = np.random.default_rng(6)
    u, v = rng.uniform(0.05, 0.95, (2, 3000))
    base = np.stack([2 * u - 1, 2 * v - 1, np.zeros_like(u)], 1) @ m[:3, :3].T + m[:3, 3]
    n = m[:3, :3] @ [0, 0, 1.0]
    origins, dirs = base + n, np.tile(-n, (len(u), 1))
    nb = _bump_normals(flat, _cast(flat, origins, dirs))
    nd = np.array(_cast(disp, origins, dirs).sh_frame.n).T
    # The analytic normal of h = scale f on the 2 x 2 tile: (-dh/dx, -dh/dy, 1).
    g = grad(u, v) * scale / 2
    na = np.stack([-g[0], -g[1], np.ones_like(u)], 1)
    na = (na / np.linalg.norm(na, axis=1, keepdims=True)) @ m[:3, :3].T
    unit = lambda x: np.asarray(x, np.float64) / np.linalg.norm(np.asarray(x, np.float64), axis=1, keepdims=True)
    angle = lambda x, y: 2 * np.arcsin(np.linalg.norm(unit(x) - unit(y), axis=1) / 2)   # stable near 0
    tilt = angle(na, np.tile(n, (len(u), 1)))
    # measured: bump vs displacement 2.2 % of the largest tilt, bump vs analytic 2.1 %,
    # displacement vs analytic 0.4 % (depth: error 4.4e-4 against a bound of 1.3e-3;
    # gradient 5.184 against 5.163 by central differences)
    assert angle(nb, nd).max() <= 0.05 * tilt.max()
    assert angle(nd, na).max() <= 0.05 * tilt.max()
    assert angle(nb, na).max() <= 0.05 * tilt.max()


def test_gradients_match_central_differences():
    f, _, _ = _field(7)
    D0 = _texels(f, 16, 16)
    scale, spp = 0.3, 4
    tile = grid_mesh("tile", 8, T().rotate([1, 0, 0], -90),
                     bsdf={"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.7}})
    sc = _scene({
        "tile": maps.displace(tile, D0, scale, 2),
        "integrator": {"type": "prb", "max_depth": 2},
        "sensor": {"type": "orthographic",
                   "to_world": T().look_at(origin=[0, 3, 0.0], target=[0, 0, 0], up=[0, 0, -1]).scale([0.8, 0.8, 1]),
                   "film": {"type": "hdrfilm", "width": 24, "height": 24, "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "light": {"type": "directional", "direction": [0.3, -1.0, 0.2]},
    })
    params = mi.traverse(sc)
    integrator = sc.integrator()
    weights = mi.TensorXf(np.random.default_rng(8).uniform(0, 1, (24, 24, 3)).astype(np.float32))

    def use(D):
        out = mi.traverse(maps.displace(tile, D, scale, 2))
        params["tile.vertex_positions"] = out["vertex_positions"]
        params["tile.vertex_normals"] = out["vertex_normals"]
        params.update()

    def loss(D):
        use(D)
        return float(dr.sum(integrator.render(sc, sc.sensors()[0], seed=3, spp=spp) * weights).array[0])

    delta = np.random.default_rng(9).normal(size=D0.shape).astype(np.float32)
    Dt = mi.TensorXf(D0)
    dr.enable_grad(Dt)
    use(Dt)
    integrator.render_backward(sc, params, weights, seed=3, spp=spp)
    ad = float(np.sum(np.array(dr.grad(Dt)) * delta))
    eps = 1e-2
    fd = (loss(D0 + eps * delta) - loss(D0 - eps * delta)) / (2 * eps)
    assert abs(ad) > 1e-3
    assert abs(ad - fd) <= 0.03 * abs(fd)


def test_tensor_numpy_and_bitmap_give_the_same_mesh():
    D = _texels(_field(3)[0], 8, 12)
    g = grid_mesh("g", 3)
    meshes = [maps.displace(g, x, 0.2, 1) for x in (D, mi.TensorXf(D), mi.Bitmap(D[..., None]))]
    p = [np.array(mi.traverse(m)["vertex_positions"]) for m in meshes]
    assert np.array_equal(p[0], p[1]) and np.array_equal(p[0], p[2])
    assert np.array_equal(np.array(mi.traverse(meshes[0])["vertex_texcoords"])[:2 * 16],
                          np.array(mi.traverse(g)["vertex_texcoords"]))


@pytest.mark.parametrize("args, match", [
    (("sphere", np.ones((4, 4)), 1.0, 0), r"maps.displace: mesh: expected an mi.Mesh"),
    (("grid", np.ones((4,)), 1.0, 0), r"maps: displacement map: expected an \(H, W\) array"),
    (("grid", np.ones((4, 4)), 1.0, -1), r"maps.displace: subdivisions: expected an integer from 0 to 8"),
    (("grid", np.ones((4, 4)), float("nan"), 0), r"maps.displace: scale: expected a finite number"),
    (("nouv", np.ones((4, 4)), 1.0, 0), r"maps.displace: mesh: expected vertex texture coordinates"),
    # a Mitsuba rectangle is an mi.Mesh whose vertices traverse does not expose (was a KeyError)
    (("rectangle", np.ones((4, 4)), 1.0, 0), r"maps.displace: mesh: expected a mesh whose vertices"),
])
def test_bad_input(args, match):
    which, D, scale, s = args
    mesh = {"sphere": lambda: mi.load_dict({"type": "sphere"}),
            "grid": lambda: grid_mesh("grid", 2),
            "rectangle": lambda: mi.load_dict({"type": "rectangle"}),
            "nouv": lambda: mi.Mesh("nouv", 3, 1)}[which]()
    with pytest.raises(ReliefError, match=match):
        maps.displace(mesh, D, scale, s)


def _bilinear(D, u, v):
    """Bilinear interpolation of D in the texel convention (test's own copy)."""
    h, w = D.shape
    px, py = u * w - 0.5, v * h - 0.5
    x0, y0 = np.floor(px).astype(int), np.floor(py).astype(int)
    tx, ty = px - x0, py - y0
    at = lambda x, y: D[y % h, x % w]
    return (at(x0, y0) * (1 - tx) + at(x0 + 1, y0) * tx) * (1 - ty) + \
        (at(x0, y0 + 1) * (1 - tx) + at(x0 + 1, y0 + 1) * tx) * ty


def test_adaptive_subdivision_is_cheaper_at_equal_error():
    from scenes.textures import bumps
    D = bumps(res=128, count=4, seed=5).astype(np.float64)   # a few bumps on flat ground
    scale, grid = 0.3, grid_mesh("g", 8)
    rng = np.random.default_rng(0)
    u, v = rng.uniform(0.01, 0.99, (2, 6000))
    origins = np.stack([2 * u - 1, 2 * v - 1, np.full_like(u, 5.0)], 1)

    def error(mesh):
        si = _cast(_scene({"m": mesh}), origins, np.tile([0.0, 0.0, -1.0], (len(u), 1)))
        return np.abs(5 - np.array(si.t, np.float64) - scale * (_bilinear(D, u, v) - 0.5)).max()

    uniform = maps.displace(grid, D, scale, 4)
    adaptive = maps.displace(grid, D, scale, 6, tolerance=1e-3)
    # measured: 4644 triangles, error 1.2e-3, against 32768 triangles, error 1.4e-3
    assert error(adaptive) <= error(uniform)
    assert adaptive.face_count() <= 0.2 * uniform.face_count()


def test_adaptive_refinement_leaves_no_cracks():
    # a closed octahedron (shared vertices) displaced adaptively stays closed:
    # every edge in exactly two triangles, Euler characteristic 2
    P = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32)
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    octa = mi.Mesh("octa", 6, 8, has_vertex_texcoords=True)
    params = mi.traverse(octa)
    params["vertex_positions"] = mi.Float(P.ravel())
    params["faces"] = mi.UInt32(F.astype(np.uint32).ravel())
    params["vertex_texcoords"] = mi.Float((0.5 + 0.4 * P[:, :2]).ravel())
    params.update()
    D = _texels(_field(11)[0], 16, 16)
    m = maps.displace(octa, D, 0.2, 5, tolerance=2e-3)
    f = np.array(mi.traverse(m)["faces"]).reshape(-1, 3)
    assert 8 * 4 < len(f) < 8 * 4 ** 5      # refined, but not everywhere
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    assert np.all(counts == 2)
    assert m.vertex_count() - len(counts) + len(f) == 2
