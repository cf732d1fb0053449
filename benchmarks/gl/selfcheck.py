"""python -m benchmarks.gl.selfcheck [--timings] [--no-mitsuba]: check the
OpenGL reference against analytic results before anything is timed with it.

Each check renders a small known scene and compares with values computed here
in numpy from the scene's definition (ray/plane hits, coverage of
pixel-aligned rectangles, segment/box tests, sorted compositing), never with
an earlier image. The Mitsuba check compares the camera mapping with Mitsuba
ray casts and the shading with Mitsuba's ``direct`` integrator. Exit status 1
if any check fails. ``--timings`` also prints llvmpipe times of a 512² depth +
shading frame of 2k and 20k triangles with 1 and 2 threads.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from benchmarks import gl
from benchmarks.gl.shapes import box, sphere

INV_PI = 1.0 / np.pi


# ----------------------------------------------------------------- helpers
def _rays(eye, target, up, fov_y, w, h):
    """Unit directions through pixel centres, row 0 at the top, from the
    camera's definition (not from a matrix)."""
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    t = np.tan(np.radians(fov_y) / 2)
    xs = ((np.arange(w) + 0.5) / w * 2 - 1) * t * w / h
    ys = (1 - (np.arange(h) + 0.5) / h * 2) * t
    x, y = np.meshgrid(xs, ys)
    d = f + x[..., None] * s + y[..., None] * u
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _quad(x0, x1, y0, y1, z, flip=False):
    """Axis-aligned quad in the z plane, counter-clockwise seen from +z
    (clockwise with flip)."""
    p = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    return p, (f[:, ::-1] if flip else f)


def _cover(w, h, rect):
    """Pixels whose centre lies in the window-space rectangle [x0,x1)x[y0,y1)
    (integer bounds), as an image with row 0 at the top."""
    x0, x1, y0, y1 = rect
    m = np.zeros((h, w), bool)
    m[h - y1:h - y0, x0:x1] = True
    return m


def _ortho_pixels(w, h):
    # world x, y = window pixel coordinates; the eye looks down -z from z = 0
    return gl.orthographic(0, w, 0, h, 0.0, 20.0)


def _outward(tris, inside, far=1e3):
    """Flip the triangles (T, 3, 4; w = 0 rows are directions) whose normal
    does not point away from ``inside``; points at infinity are stood in for
    by points ``far`` along their direction from the light-side vertex."""
    tris = tris.copy()
    proxy = np.where(tris[..., 3:] == 0, tris[..., :3] * far, tris[..., :3])
    n = np.cross(proxy[:, 1] - proxy[:, 0], proxy[:, 2] - proxy[:, 0])
    c = proxy.mean(1)
    bad = np.einsum("ij,ij->i", n, c - inside) < 0
    tris[bad] = tris[bad][:, ::-1]
    return tris


def _hits_box(p, light, lo, hi):
    """Whether the open segment p -> light crosses the box (slab test), per point."""
    d = light - p
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (lo - p) / d
        t1 = (hi - p) / d
    tmin = np.nanmax(np.minimum(t0, t1), axis=-1)
    tmax = np.nanmin(np.maximum(t0, t1), axis=-1)
    return (tmax >= np.maximum(tmin, 1e-6)) & (tmin <= 1)


# ------------------------------------------------------------------ checks
def check_depth_plane(r):
    """Depth of a plane at known distance: window depth is one analytic value
    everywhere, and depth_to_distance gives d / |cos| along each ray."""
    w, h = r.width, r.height
    eye, d, near, far = (0.0, 0.0, 0.0), 5.0, 1.0, 100.0
    m = r.mesh(*_quad(-50, 50, -50, 50, -d))
    vp = gl.perspective(60, w / h, near, far) @ gl.look_at(eye, (0, 0, -1), (0, 1, 0))
    fr = r.shade(m, vp, eye, [])
    ndc = (far + near) / (far - near) - 2 * far * near / ((far - near) * d)
    err_win = np.abs(fr.depth - (ndc * 0.5 + 0.5)).max()
    dirs = _rays(eye, (0, 0, -1), (0, 1, 0), 60, w, h)
    dist = gl.depth_to_distance(fr.depth, vp, eye)
    err = np.abs(dist / (d / np.abs(dirs[..., 2])) - 1).max()
    ok = err_win <= 2 ** -23 and err <= 1e-5 and np.all(fr.color[..., 3] == 1)
    # Mitsuba's default clip range 0.01 .. 1e4 and a plane 50 away: the depth
    # buffer is coarse there, shade(distance=True) is not. A second Renderer
    # in this process: the contexts switch (r is used again afterwards).
    rr = gl.Renderer(w, h)
    vp2 = gl.perspective(60, w / h, 0.01, 1e4) @ gl.look_at(eye, (0, 0, -1), (0, 1, 0))
    fr2 = rr.shade(rr.mesh(*_quad(-500, 500, -500, 500, -50.0)), vp2, eye, [], distance=True)
    exp2 = 50.0 / np.abs(dirs[..., 2])
    e_depth = np.abs(gl.depth_to_distance(fr2.depth, vp2, eye) / exp2 - 1).max()
    e_dist = np.abs(fr2.distance / exp2 - 1).max()
    ok &= e_dist <= 1e-6 < e_depth
    return ok, (f"window depth error {err_win:.1e}, distance rel. error {err:.1e}; at 50 with near 0.01: "
                f"from depth {e_depth:.1e}, Frame.distance {e_dist:.1e}")


def _lambert_expected(p, n, albedo, lights):
    c = np.zeros(p.shape[:-1] + (3,))
    for l in lights:
        if isinstance(l, gl.PointLight):
            v = np.asarray(l.position) - p
            r2 = (v * v).sum(-1, keepdims=True)
            cos = np.maximum((v / np.sqrt(r2) * n).sum(-1, keepdims=True), 0)
            c += np.asarray(albedo) * INV_PI * np.asarray(l.intensity) * cos / r2
        else:
            L = -np.asarray(l.direction, float) / np.linalg.norm(l.direction)
            c += np.asarray(albedo) * INV_PI * np.asarray(l.irradiance) * np.maximum((n * L).sum(-1, keepdims=True), 0)
    return c


def check_lambert(r):
    """Radiance of a plane under a point and a directional light against
    albedo/pi * (I cos / r^2 + E cos) at the analytic hit points; vertex and
    face normals agree; seen from behind it is black unless two-sided."""
    w, h = r.width, r.height
    eye, target, up, fov = (0.0, 3.0, 4.0), (0.0, 0.0, 0.0), (0, 1, 0), 45.0
    vp = gl.perspective(fov, w / h, 0.5, 60) @ gl.look_at(eye, target, up)
    lights = [gl.PointLight((0.5, 2.0, 0.3), (5.0, 3.0, 1.0)), gl.DirectionalLight((0.3, -1.0, 0.2), (0.5, 0.7, 0.9))]
    albedo = (0.8, 0.6, 0.4)
    P = np.array([[-40, 0, 40], [40, 0, 40], [40, 0, -40], [-40, 0, -40]], float)  # CCW from +y
    F = np.array([[0, 1, 2], [0, 2, 3]])
    dirs = _rays(eye, target, up, fov, w, h)
    p = np.asarray(eye) + dirs * (-eye[1] / dirs[..., 1])[..., None]
    exp = _lambert_expected(p, np.array([0.0, 1.0, 0.0]), albedo, lights)
    out = []
    for label, kw, expect in (("vertex normals", dict(normals=np.tile([0, 1, 0], (4, 1))), exp),
                              ("face normals", {}, exp),
                              ("seen from behind", dict(normals=np.tile([0, -1, 0], (4, 1))), 0 * exp)):
        fr = r.shade(r.mesh(P, F, albedo=albedo, **kw), vp, eye, lights)
        err = np.abs(fr.color[..., :3] - expect).max() / exp.max()
        out.append((label, err))
    fr = r.shade(r.mesh(P, F, np.tile([0, -1, 0], (4, 1)), albedo=albedo), vp, eye, lights, two_sided=True)
    out.append(("two-sided", np.abs(fr.color[..., :3] - exp).max() / exp.max()))
    ok = all(e <= 1e-5 for _, e in out)
    return ok, ", ".join(f"{k} {e:.1e}" for k, e in out) + " (max error / max radiance)"


def check_stencil_counts(r):
    """Stencil counts of pixel-aligned quads in front of and behind a plane:
    zpass = front - back faces in front (mod 256), zfail = back - front faces
    behind, xor = parity of all in front; one two-sided pass and the lecture's
    two culled passes agree."""
    w, h = r.width, r.height
    vp = _ortho_pixels(w, h)
    rng = np.random.default_rng(7)
    scene = r.mesh(*_quad(-2, w + 2, -2, h + 2, -10.0))
    tris, front_in, back_in, front_be, back_be = [], 0, 0, 0, 0
    for k in range(14):
        x0, y0 = rng.integers(0, w - 8), rng.integers(0, h - 8)
        rect = (int(x0), int(rng.integers(x0 + 4, w + 1)), int(y0), int(rng.integers(y0 + 4, h + 1)))
        behind, back = k % 3 == 2, k % 2 == 1
        p, f = _quad(rect[0], rect[1], rect[2], rect[3], -15.0 if behind else -3.0 - 0.3 * k, flip=back)
        tris.append(p[f])
        cov = _cover(w, h, rect).astype(int)
        if behind:
            front_be, back_be = front_be + cov * (not back), back_be + cov * back
        else:
            front_in, back_in = front_in + cov * (not back), back_in + cov * back
    vol = r.mesh(np.concatenate(tris))
    expect = {"zpass": (front_in - back_in) % 256, "zfail": (back_be - front_be) % 256,
              "xor": (front_in + back_in) % 2}
    bad = []
    for method, exp in expect.items():
        for two in (True, False):
            st = r.stencil(scene, vol, vp, method, two_sided_stencil=two).stencil
            n = int((st != exp).sum())
            if n:
                bad.append(f"{method}{'' if two else ' (2 passes)'}: {n} pixels")
    wraps = int(((front_in - back_in) < 0).sum())
    return not bad, ("; ".join(bad) or f"all counts exact ({wraps} pixels wrapped below 0)")


def _shadow_scene(r):
    """Floor y = 0, box occluder above it, point light above the box; the
    shadow volume of the box's top face extruded to infinity (w = 0)."""
    light = np.array([0.2, 3.0, 0.1])
    lo, hi = np.array([-0.5, 1.0, -0.5]), np.array([0.5, 1.2, 0.5])
    floor = (np.array([[-30, 0, 30], [30, 0, 30], [30, 0, -30], [-30, 0, -30]], float), np.array([[0, 1, 2], [0, 2, 3]]))
    box_mesh = box(lo, hi)
    top = np.array([[lo[0], hi[1], lo[2]], [hi[0], hi[1], lo[2]], [hi[0], hi[1], hi[2]], [lo[0], hi[1], hi[2]]])
    inf = np.concatenate([top - light, np.zeros((4, 1))], 1)
    fin = np.concatenate([top, np.ones((4, 1))], 1)
    tris = [fin[[0, 1, 2]], fin[[0, 2, 3]], inf[[0, 2, 1]], inf[[0, 3, 2]]]
    for i in range(4):
        j = (i + 1) % 4
        tris += [np.stack([fin[i], fin[j], inf[j]]), np.stack([fin[i], inf[j], inf[i]])]
    inside = top.mean(0) + 0.5 * (top.mean(0) - light)
    vol = _outward(np.stack(tris), inside)
    return light, lo, hi, floor, box_mesh, vol


def _floor_truth(eye, dirs, light, lo, hi, margin):
    """Per pixel: sees the floor (not the box), in shadow, and far enough
    from the shadow's edge (shrunk and grown boxes agree)."""
    t = -eye[1] / dirs[..., 1]
    p = eye + dirs * t[..., None]
    floor = (t > 0)
    # the box seen in front of the floor?
    d = np.where(dirs == 0, 1e-30, dirs)
    t0, t1 = (lo - eye) / d, (hi - eye) / d
    tmin, tmax = np.minimum(t0, t1).max(-1), np.maximum(t0, t1).min(-1)
    sees_box = (tmax >= np.maximum(tmin, 0)) & (tmin < t)
    m = np.array([margin, 0, margin])
    sh = _hits_box(p, light, lo, hi)
    sure = _hits_box(p, light, lo + m, hi - m) == _hits_box(p, light, lo - m, hi + m)
    return floor & ~sees_box & sure, sh


def check_shadow_volumes(r):
    """Stencil shadow volume of a box top extruded to infinity (w = 0, depth
    clamp) against segment/box tests from the visible floor points; and the
    lecture's failure case: with the eye inside the volume depth-fail stays
    right while depth-pass goes wrong."""
    w, h = r.width, r.height
    light, lo, hi, floor, occluder, vol = _shadow_scene(r)
    meshes = [r.mesh(*floor), r.mesh(*occluder)]
    vm = r.mesh(vol)
    res = []
    cams = (("outside", (0.0, 4.0, 5.0), (0.0, 0.0, 0.0), ("zpass", "zfail", "xor")),
            ("inside", (0.1, 0.5, 0.05), (2.0, 0.0, 2.0), ("zfail",)))
    ok = True
    for label, eye, target, methods in cams:
        eye = np.asarray(eye)
        vp = gl.perspective(60, w / h, 0.05, 50) @ gl.look_at(eye, target, (0, 1, 0))
        dirs = _rays(eye, target, (0, 1, 0), 60, w, h)
        valid, shadow = _floor_truth(eye, dirs, light, lo, hi, 0.02)
        for method in methods:
            st = r.stencil(meshes, vm, vp, method).stencil
            n = int(((st != 0) != shadow)[valid].sum())
            ok &= n == 0
            res.append(f"{label} {method}: {n} wrong of {int(valid.sum())} ({int((valid & shadow).sum())} in shadow)")
        if label == "inside":
            st = r.stencil(meshes, vm, vp, "zpass").stencil
            frac = float(((st != 0) != shadow)[valid].mean())
            ok &= frac > 0.5
            res.append(f"inside zpass wrong on {frac:.0%} (expected to fail)")
        if label == "outside":
            pl = gl.PointLight(tuple(float(c) for c in light), (4.0, 4.0, 4.0))
            fr = r.shadow_volume_frame(meshes, vp, eye, [(pl, vm)], "zfail", ambient=0.1)
            p = eye + dirs * (-eye[1] / dirs[..., 1])[..., None]
            alb = np.full(3, 0.8)
            exp = 0.1 * alb + (~shadow)[..., None] * _lambert_expected(p, np.array([0.0, 1.0, 0.0]), alb, [pl])
            err = float(np.abs(fr.color[..., :3] - exp)[valid].max() / exp[valid].max())
            ok &= err <= 1e-5
            res.append(f"three-pass frame radiance error {err:.1e}")
    return ok, "; ".join(res)


def check_shadow_map(r):
    """Shadow map of the same scene (perspective light frustum, 1024², float
    depth) against the segment/box tests; once with front faces and a bias,
    once with back faces only and no bias; PCF gives fractions in [0, 1]."""
    w, h = r.width, r.height
    light, lo, hi, floor, occluder, _ = _shadow_scene(r)
    meshes = [r.mesh(*floor), r.mesh(*occluder)]
    eye, target = np.array([0.0, 4.0, 5.0]), (0.0, 0.0, 0.0)
    vp = gl.perspective(60, w / h, 0.05, 50) @ gl.look_at(eye, target, (0, 1, 0))
    lvp = gl.perspective(120, 1, 0.5, 10) @ gl.look_at(light, (0, 0, 0), (0, 0, -1))
    valid, shadow = _floor_truth(eye, _rays(eye, target, (0, 1, 0), 60, w, h), light, lo, hi, 0.03)
    res, ok = [], True
    for label, kw in (("front faces, bias 1e-3", dict(bias=1e-3)), ("back faces, bias 0", dict(back_faces=True, bias=0.0))):
        lit = r.shadow_map(meshes, vp, eye, lvp, size=1024, **kw).lit
        n = int(((lit < 0.5) != shadow)[valid].sum())
        ok &= n <= 0.002 * valid.sum()
        res.append(f"{label}: {n} wrong of {int(valid.sum())} ({int((valid & shadow).sum())} in shadow)")
    fr = r.shadow_map(meshes, vp, eye, lvp, gl.PointLight(tuple(light), (4, 4, 4)), size=1024, bias=1e-3, pcf=1)
    lit = fr.lit
    fin = lit[lit >= 0]
    ok &= bool(np.all((fin >= 0) & (fin <= 1))) and np.any((fin > 0) & (fin < 1))
    res.append(f"pcf 3x3: {int(((fin > 0) & (fin < 1)).sum())} partial pixels")
    return ok, "; ".join(res)


def _composite(layers, background):
    """Front-to-back: acc += T e, T *= t over (e, t) sorted near to far."""
    acc = np.zeros_like(background)
    T = np.ones_like(background)
    for e, t in layers:
        acc += T * e
        T *= t
    return acc + T * background


def check_peel_stack(r):
    """Depth peeling of pixel-aligned stacked quads (interpolated and filtered
    transparency) over an opaque plane against per-pixel analytic
    compositing; the pass count is the deepest stack."""
    w, h = r.width, r.height
    vp = _ortho_pixels(w, h)
    eye = (w / 2, h / 2, 100.0)
    E = np.array([np.pi, np.pi, np.pi])
    lights = [gl.DirectionalLight((0, 0, -1), tuple(E))]
    opaque = r.mesh(*_quad(-2, w + 2, -2, h + 2, -15.0), albedo=(0.2, 0.5, 0.9))
    specs = [((4, 40, 6, 50), -3.0, (0.9, 0.2, 0.2), 0.5, (1, 1, 1), False),
             ((20, 60, 2, 30), -6.0, (0.2, 0.9, 0.2), 0.3, (0.5, 0.8, 1.0), True),
             ((10, 50, 20, 62), -9.0, (0.3, 0.3, 0.9), 0.7, (1, 1, 1), False),
             ((0, 30, 0, 64), -12.0, (0.9, 0.9, 0.1), 0.2, (1.0, 0.5, 0.2), True)]
    trans, per = [], []
    for rect, z, alb, kt, ot, filt in specs:
        trans.append(r.mesh(*_quad(rect[0], rect[1], rect[2], rect[3], z), albedo=alb, kt=kt, ot=ot, filtered=filt))
        I = np.asarray(alb) * INV_PI * E
        e, t = (I, kt * np.asarray(ot)) if filt else ((1 - kt) * I, np.full(3, kt))
        per.append((_cover(w, h, rect), e, t))
    bg = np.asarray(opaque.albedo) * INV_PI * E
    exp = np.empty((h, w, 3))
    depth = np.zeros((h, w), int)
    for y in range(h):
        for x in range(w):
            ls = [(e, t) for cov, e, t in per if cov[y, x]]
            depth[y, x] = len(ls)
            exp[y, x] = _composite(ls, bg)
    fr = r.depth_peel(opaque, trans, vp, eye, lights, layers=8)
    err = np.abs(fr.color[..., :3] - exp).max()
    ok = err <= 1e-5 and fr.passes == depth.max()
    fr2 = r.depth_peel(opaque, trans, vp, eye, lights, layers=2)
    capped = np.abs(fr2.color[..., :3] - exp)[depth <= 2].max()
    ok &= capped <= 1e-5 and fr2.passes == 2
    return ok, f"max error {err:.1e}, passes {fr.passes} (deepest stack {depth.max()}); layers=2 exact where <= 2 layers ({capped:.1e})"


def check_peel_intersecting(r):
    """Three mutually intersecting transparent quads (no valid object order,
    the lecture's case) in perspective: per-pixel sorted compositing of the
    analytic ray hits, away from edges and intersection lines."""
    w, h = r.width, r.height
    eye, target, up, fov = np.array([0.0, 0.0, 4.0]), (0.0, 0.0, 0.0), (0, 1, 0), 50.0
    vp = gl.perspective(fov, w / h, 0.5, 20) @ gl.look_at(eye, target, up)
    L = np.array([0.2, -0.3, -1.0])
    E = np.array([2.0, 2.0, 2.0])
    lights = [gl.DirectionalLight(tuple(L), tuple(E))]
    opaque = r.mesh(*_quad(-20, 20, -20, 20, -3.0), albedo=(0.5, 0.5, 0.5))
    quads = []
    for k, (alb, kt) in enumerate((((0.9, 0.1, 0.1), 0.6), ((0.1, 0.9, 0.1), 0.5), ((0.1, 0.1, 0.9), 0.4))):
        a = 2 * np.pi * k / 3
        c, s = np.cos(a), np.sin(a)
        # a unit-ish quad tilted 40 degrees about an axis that turns with k
        axis = np.array([c, s, 0.0])
        tilt = np.radians(40)
        n = np.array([-s * np.sin(tilt), c * np.sin(tilt), np.cos(tilt)])
        v = np.cross(n, axis)
        P = np.array([-axis - v, axis - v, axis + v, -axis + v]) * 0.9
        quads.append((P, n, alb, kt))
    # the second quad is wound clockwise as seen from the eye: a back face for culling
    meshes = [r.mesh(P, np.array([[0, 2, 1], [0, 3, 2]] if k == 1 else [[0, 1, 2], [0, 2, 3]]),
                     np.tile(n, (4, 1)), albedo=alb, kt=kt) for k, (P, n, alb, kt) in enumerate(quads)]
    dirs = _rays(eye, target, up, fov, w, h)
    Ln = -L / np.linalg.norm(L)
    hits = []
    for P, n, alb, kt in quads:
        t = ((P[0] - eye) @ n) / (dirs @ n)
        p = eye + dirs * t[..., None]
        ax, av = P[1] - P[0], P[3] - P[0]
        uu = ((p - P[0]) @ ax) / (ax @ ax)
        vv = ((p - P[0]) @ av) / (av @ av)
        inside = (uu > 0) & (uu < 1) & (vv > 0) & (vv < 1)
        edge = (np.minimum(np.minimum(uu, 1 - uu), np.minimum(vv, 1 - vv)) < 0.02) & (np.abs(uu - 0.5) < 0.6) & (np.abs(vv - 0.5) < 0.6)
        nn = np.where(((eye - p) @ n)[..., None] > 0, n, -n)           # two-sided: faces the eye
        I = np.asarray(alb) * INV_PI * E * np.maximum(nn @ Ln, 0)[..., None]
        hits.append((np.where(inside, t, np.inf), edge, (1 - kt) * I, kt))
    bg = 0.5 * INV_PI * E * max(np.array([0, 0, 1.0]) @ Ln, 0)
    exp = np.empty((h, w, 3))
    valid = np.ones((h, w), bool)
    for y in range(h):
        for x in range(w):
            hs = sorted((hh[0][y, x], k) for k, hh in enumerate(hits) if np.isfinite(hh[0][y, x]))
            ts = [t for t, _ in hs]
            if any(hh[1][y, x] for hh in hits) or np.any(np.diff(ts) < 2e-3):
                valid[y, x] = False
            exp[y, x] = _composite([(hits[k][2][y, x], np.full(3, hits[k][3])) for _, k in hs], np.full(3, bg))
    fr = r.depth_peel(opaque, meshes, vp, tuple(eye), lights, layers=8)
    err = np.abs(fr.color[..., :3] - exp)[valid].max()
    fc = r.depth_peel(opaque, meshes, vp, tuple(eye), lights, layers=8, cull_back_faces=True)
    fronts = [0, 2]
    exp_c = np.empty((h, w, 3))
    for y in range(h):
        for x in range(w):
            hs = sorted((hits[k][0][y, x], k) for k in fronts if np.isfinite(hits[k][0][y, x]))
            exp_c[y, x] = _composite([(hits[k][2][y, x], np.full(3, hits[k][3])) for _, k in hs], np.full(3, bg))
    err_c = np.abs(fc.color[..., :3] - exp_c)[valid].max()
    ok = err <= 1e-4 and fr.passes == 3 and err_c <= 1e-4 and fc.passes == 2
    return ok, (f"max error {err:.1e} on {int(valid.sum())} pixels, passes {fr.passes}; "
                f"one quad wound as a back face, culled: {err_c:.1e}, passes {fc.passes}")


def check_worker_threads(r):
    """Children with LP_NUM_THREADS = 1 and 2 report it and render the same
    image as this process."""
    w, h = r.width, r.height
    eye = (0.0, 3.0, 4.0)
    vp = gl.perspective(45, w / h, 0.5, 60) @ gl.look_at(eye, (0, 0, 0), (0, 1, 0))
    P = np.array([[-4, 0, 4], [4, 0, 4], [4, 0, -4], [-4, 0, -4]], float)
    F = np.array([[0, 1, 2], [0, 2, 3]])
    lights = [gl.PointLight((0.5, 2.0, 0.3), (5.0, 3.0, 1.0))]
    ref = r.shade(r.mesh(P, F), vp, eye, lights).color
    res, ok = [], True
    for n in (1, 2):
        with gl.Worker(threads=n, width=w, height=h) as wk:
            m = wk.mesh(P, F)
            img = wk.call("shade", m, vp, eye, lights).color
            t = wk.time("shade", m, vp, eye, lights, repeat=2, warmup=1)
            same = np.array_equal(img, ref)
            ok &= same and wk.info["LP_NUM_THREADS"] == str(n) and t > 0
            res.append(f"LP_NUM_THREADS={wk.info['LP_NUM_THREADS']}: {'identical' if same else 'DIFFERENT'}")
    return ok, "; ".join(res)


def check_mitsuba(r):
    """from_mitsuba_sensor / meshes_from_mitsuba / lights_from_mitsuba on a
    Mitsuba scene: covered pixels and distances against Mitsuba ray casts at
    pixel centres (off silhouettes), radiance against Mitsuba's `direct`
    integrator (box filter, 64 spp) on unshadowed pixels off edges."""
    import mitsuba as mi

    if mi.variant() is None:
        mi.set_variant("llvm_ad_rgb")
    w, h = 64, 48
    T = mi.ScalarTransform4f
    emitters = {
        "pt": {"type": "point", "position": [3.0, 4.0, 3.0], "intensity": {"type": "rgb", "value": [30, 25, 20]}},
        "dir": {"type": "directional", "direction": [-0.3, -1.0, -0.6], "irradiance": {"type": "rgb", "value": [0.6, 0.6, 0.7]}},
    }

    def load(names):
        return mi.load_dict({
            "type": "scene",
            "integrator": {"type": "direct"},
            "sensor": {"type": "perspective", "fov": 40, "near_clip": 0.1, "far_clip": 50,
                       "to_world": T().look_at(origin=[2.5, 2.0, 4.0], target=[0, 0.2, 0], up=[0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": w, "height": h, "rfilter": {"type": "box"}},
                       "sampler": {"type": "independent", "sample_count": 64}},
            "cube": {"type": "cube", "to_world": T().rotate([0, 1, 0], 25).scale(0.8),
                     "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.7, 0.4, 0.2]}}},
            "cube2": {"type": "cube", "to_world": T().translate([-1.4, -0.2, -0.5]).scale(0.5),
                      "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.3, 0.6, 0.8]}}},
            **{k: emitters[k] for k in names}}, optimize=False)

    scene = load(emitters)
    sensor = scene.sensors()[0]
    vp, eye = gl.from_mitsuba_sensor(sensor)
    items = gl.meshes_from_mitsuba(scene)
    lights = gl.lights_from_mitsuba(scene)
    rr = gl.Renderer(w, h) if (r.width, r.height) != (w, h) else r
    meshes = [rr.mesh(**d) for d in items]
    fr = rr.shade(meshes, vp, eye, lights, distance=True)
    dist = gl.depth_to_distance(fr.depth, vp, eye)
    # Mitsuba ray casts at pixel centres
    ys, xs = np.mgrid[0:h, 0:w]
    pos = mi.Point2f(((xs.ravel() + 0.5) / w).astype(np.float32), ((ys.ravel() + 0.5) / h).astype(np.float32))
    ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
    si = scene.ray_intersect(ray)
    t = np.array(si.t).reshape(h, w)
    hit = np.isfinite(t) & (t < 1e30)
    # Mitsuba's rays start on the near plane: measure from the eye instead
    t = np.linalg.norm(np.array(si.p).T.reshape(h, w, 3) - np.asarray(eye), axis=-1)
    shape_id = np.full((h, w), -1)
    for k, sh in enumerate(scene.shapes()):
        shape_id[np.array(si.shape == mi.ShapePtr(sh)).reshape(h, w)] = k
    prim = np.where(hit, np.array(si.prim_index).reshape(h, w) // 2, -1) * 10 + shape_id
    pad = np.pad(prim, 1, constant_values=-2)  # the image border counts as an edge
    interior = np.ones((h, w), bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            interior &= pad[1 + dy:h + 1 + dy, 1 + dx:w + 1 + dx] == prim
    cov_bad = int(((fr.color[..., 3] > 0) != hit)[interior].sum())
    both = interior & hit
    derr = float(np.abs(dist[both] / t[both] - 1).max())
    derr2 = float(np.abs(fr.distance[both] / t[both] - 1).max())
    # radiance: unshadowed interior pixels
    p = si.p
    unshadowed = np.ones(h * w, bool)
    for l in lights:
        if isinstance(l, gl.PointLight):
            d = mi.Vector3f(*[float(c) for c in l.position]) - p
            dist_l = dr_norm(d)
            sray = mi.Ray3f(p + si.n * 1e-4, d / dist_l, dist_l * (1 - 1e-4))
        else:
            sray = mi.Ray3f(p + si.n * 1e-4, -mi.Vector3f(*[float(c) for c in l.direction]) / float(np.linalg.norm(l.direction)))
        unshadowed &= ~np.array(scene.ray_test(sray))
    # a shadow edge inside a pixel changes Mitsuba's pixel average: keep pixels whose neighbours are lit too
    pad = np.pad(unshadowed.reshape(h, w), 1, constant_values=False)
    unshadowed = both.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            unshadowed &= pad[1 + dy:h + 1 + dy, 1 + dx:w + 1 + dx]
    # one render per light: with several emitters `direct` picks one at random (noise)
    img = sum(np.array(mi.render(load([k]), spp=64, seed=1))[..., :3] for k in emitters)
    ref = fr.color[..., :3]
    rel = np.abs(img - ref)[unshadowed] / np.maximum(ref[unshadowed], 1e-2)
    ok = cov_bad == 0 and derr <= 1e-4 and derr2 <= 1e-5 and np.median(rel) <= 2e-3 and rel.max() <= 2e-2
    return ok, (f"coverage {cov_bad} wrong of {int(interior.sum())}, distance rel. error {derr:.1e} (Frame.distance {derr2:.1e}), "
                f"radiance rel. error median {np.median(rel):.1e} max {rel.max():.1e} on {int(unshadowed.sum())} pixels")


def dr_norm(v):
    import drjit as dr
    return dr.norm(v)


CHECKS = [check_depth_plane, check_lambert, check_stencil_counts, check_shadow_volumes, check_shadow_map,
          check_peel_stack, check_peel_intersecting, check_worker_threads]


# ----------------------------------------------------------------- timings
def timings(size=512, tris=(2000, 20000), threads=(1, 2), repeat=25):
    """Best time of a size² depth + shading frame (sphere filling 57 % of the
    view, one point and one directional light) per triangle count and
    llvmpipe thread count, without and with reading colour + depth back; the
    thread counts run in their own Workers, measured alternately."""
    eye = (0.0, 0.0, 3.0)
    vp = gl.perspective(45, 1, 0.1, 10) @ gl.look_at(eye, (0, 0, 0), (0, 1, 0))
    lights = [gl.PointLight((2.0, 2.0, 3.0), (10, 10, 10)), gl.DirectionalLight((0, -1, -1), (1, 1, 1))]
    workers = [gl.Worker(threads=n, width=size, height=size) for n in threads]
    try:
        rows = []
        for nt in tris:
            p, f, nrm = sphere(nt)
            ms = [w.mesh(p, f, nrm) for w in workers]
            best = {}
            for i in range(repeat + 2):
                for w, m in zip(workers, ms):
                    for read in (False, True):
                        t = w.time("shade", m, vp, eye, lights, repeat=1, warmup=0, read=read)
                        if i >= 2:
                            best[(w.threads, read)] = min(best.get((w.threads, read), np.inf), t)
            rows += [(n, len(f), best[(n, False)], best[(n, True)]) for n in threads]
        return rows, workers[0].info
    finally:
        for w in workers:
            w.close()


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    r = gl.Renderer(64, 64)
    print(f"benchmarks.gl selfcheck on {r.info['renderer']}, GL {r.info['version']}")
    checks = list(CHECKS) + ([] if "--no-mitsuba" in argv else [check_mitsuba])
    failed = 0
    for chk in checks:
        t0 = time.perf_counter()
        try:
            ok, detail = chk(r)
        except Exception as e:  # a crash is a failed check, reported with the rest
            ok, detail = False, f"{type(e).__name__}: {e}"
        failed += not ok
        print(f"  {'ok  ' if ok else 'FAIL'} {chk.__name__[6:]:<20} {detail}  [{time.perf_counter() - t0:.1f} s]")
    if "--timings" in argv:
        import os
        load = os.getloadavg()[0]
        rows, info = timings()
        print(f"llvmpipe 512x512 depth + Lambert frame ({info['renderer']}), best of 25, "
              f"{os.cpu_count()} cores, load average {load:.1f}:")
        print(f"  {'threads':>7}  {'triangles':>9}  {'render [ms]':>11}  {'+ read-back [ms]':>16}")
        for n, nt, t, tr in rows:
            print(f"  {n:>7}  {nt:>9}  {t * 1e3:11.2f}  {tr * 1e3:16.2f}")
    print("selfcheck:", "all passed" if not failed else f"{failed} FAILED")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
