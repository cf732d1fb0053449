"""Environment-map conversions (numpy, float32 in and out; ``mi.Bitmap``
accepted wherever an image is): lat-long <-> cube map, horizontal cross <->
six faces, and the cube-map geometry shared with ``relief_cubemap``.

Cube-map convention (OpenGL 4.6, table 8.19 "Selection of cube map images"):
a direction r = (rx, ry, rz) picks the face of its largest |component| and
that component's sign; with ma that component,

=========  =====  =====  ====
face       sc     tc     ma
=========  =====  =====  ====
+X (px)    -rz    -ry    rx
-X (nx)    +rz    -ry    rx
+Y (py)    +rx    +rz    ry
-Y (ny)    +rx    -rz    ry
+Z (pz)    +rx    -ry    rz
-Z (nz)    -rx    -ry    rz
=========  =====  =====  ====

s = (sc / |ma| + 1) / 2, t = (tc / |ma| + 1) / 2. Face images are stored as
GL receives them: s grows along a row (column j covers s in [j, j+1] / N) and
t grows down the image (row 0, the first row of the file, is t near 0).
Faces are picked by |x| >= |y| >= |z| on ties. As in GL, the faces seen from
inside the cube in a right-handed world appear mirrored left-right.

Horizontal cross (4 x 3 cells of N x N; the unused cells are ignored)::

            +-----+
            | +Y  |
      +-----+-----+-----+-----+
      | -X  | +Z  | +X  | -Z  |
      +-----+-----+-----+-----+
            | -Y  |
            +-----+

Every cell holds its face exactly as above (no rotation or flip); with this
convention the unfolded cube is continuous across every shared cell edge
(-X|+Z|+X|-Z left to right, +Y above and -Y below +Z).

Lat-long convention: Mitsuba's ``envmap`` (see ``relief_envmap``).
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from ._any_variant import mask_not
from ._setup import ReliefError
from .values import is_integer

FACES = ("px", "nx", "py", "ny", "pz", "nz")
# face -> (major axis, its sign, sc axis, sc sign, tc axis, tc sign)
GL_TABLE = np.array([
    (0, +1, 2, -1, 1, -1),   # +X: sc = -rz, tc = -ry
    (0, -1, 2, +1, 1, -1),   # -X: sc = +rz, tc = -ry
    (1, +1, 0, +1, 2, +1),   # +Y: sc = +rx, tc = +rz
    (1, -1, 0, +1, 2, -1),   # -Y: sc = +rx, tc = -rz
    (2, +1, 0, +1, 1, -1),   # +Z: sc = +rx, tc = -ry
    (2, -1, 0, -1, 1, -1),   # -Z: sc = -rx, tc = -ry
])
# (row, column) of each face's cell in the horizontal cross
CROSS_CELLS = {"px": (1, 2), "nx": (1, 0), "py": (0, 1), "ny": (2, 1), "pz": (1, 1), "nz": (1, 3)}


def _image(img, who: str = "envmap_convert") -> np.ndarray:
    """float32 (H, W, C) linear radiance from an ndarray or an mi.Bitmap (an
    8-bit one is decoded as the plugins decode it: 1/255 and the sRGB curve)."""
    import mitsuba as mi
    if isinstance(img, (str, bytes)):
        raise ReliefError(f"{who}: expected an image array or an mi.Bitmap, got the string {img!r} "
                          "(read a file with mi.Bitmap(path))")
    if isinstance(img, mi.Bitmap):
        img = img.convert(img.pixel_format(), mi.Struct.Type.Float32, srgb_gamma=False)
    arr = np.array(img, dtype=np.float32, copy=True)
    if arr.ndim == 2:
        arr = arr[..., None]
    if arr.ndim != 3 or 0 in arr.shape:
        raise ReliefError(f"{who}: expected an (H, W) or (H, W, C) image with pixels and channels, "
                          f"got shape {arr.shape}")
    return arr


def _size(v, name: str, who: str, default: int) -> int:
    """An optional size: None gives ``default``; else an integer >= 1."""
    if v is None:
        return default
    if not is_integer(v) or v < 1:
        raise ReliefError(f"{who}: {name}: expected an integer >= 1 (or None for the default), got {v!r}")
    return int(v)


def _directions(d, who: str) -> np.ndarray:
    """float64 directions (..., 3), each finite and non-zero (a lookup of a
    zero vector has no face and no angle)."""
    arr = np.asarray(d, dtype=np.float64)
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise ReliefError(f"{who}: expected directions of shape (..., 3), got shape {arr.shape}")
    bad = ~np.isfinite(arr).all(-1) | ~(np.abs(arr) > 0).any(-1)
    if bad.any():
        raise ReliefError(f"{who}: expected finite, non-zero directions; {int(bad.sum())} of "
                          f"{bad.size} are not (first {arr.reshape(-1, 3)[bad.reshape(-1)][0].tolist()})")
    return arr


def to_bitmap(img) -> "mi.Bitmap":
    """An mi.Bitmap (float32) of an (H, W, C) array."""
    import mitsuba as mi
    return mi.Bitmap(np.ascontiguousarray(_image(img)))


# -- geometry ---------------------------------------------------------------

def cube_face(direction):
    """OpenGL cube-map lookup of ``direction`` (Dr.Jit, need not be unit):
    ``(face, s, t)`` with face in 0..5 = +X, -X, +Y, -Y, +Z, -Z (the
    component of largest magnitude picks the pair, its sign the face; ties
    go to x, then y) and s = (sc/|ma| + 1)/2, t = (tc/|ma| + 1)/2 in [0, 1]
    per the GL table.  (s, t) index a face image like ``raster.surface.texture``:
    s along columns, t = 0 is row 0 (for the four side faces, the +y edge)."""
    d = mi.Vector3f(direction)
    ax, ay, az = dr.abs(d.x), dr.abs(d.y), dr.abs(d.z)
    use_x = (ax >= ay) & (ax >= az)
    use_y = mask_not(use_x) & (ay >= az)
    face = dr.select(use_x, dr.select(d.x >= 0, mi.UInt32(0), mi.UInt32(1)),
                     dr.select(use_y, dr.select(d.y >= 0, mi.UInt32(2), mi.UInt32(3)),
                               dr.select(d.z >= 0, mi.UInt32(4), mi.UInt32(5))))
    ma = dr.select(use_x, ax, dr.select(use_y, ay, az))
    sc, tc = mi.Float(0.0), mi.Float(0.0)
    for k, (_, _, s_axis, s_sign, t_axis, t_sign) in enumerate(GL_TABLE.tolist()):
        on = face == k
        sc = dr.select(on, s_sign * d[s_axis], sc)
        tc = dr.select(on, t_sign * d[t_axis], tc)
    inv = dr.select(ma > 0.0, dr.rcp(dr.select(ma > 0.0, ma, 1.0)), 0.0)
    return face, dr.fma(sc * inv, 0.5, 0.5), dr.fma(tc * inv, 0.5, 0.5)


def cube_face_axes(face: int):
    """(major, s_axis, t_axis) of one face as mi.ScalarVector3f: the
    direction through the face centre and the directions in which s and t
    grow.  A camera rendering that face looks along ``major`` with image x
    along ``s_axis`` and image rows (downwards) along ``t_axis``, 90 degree
    field of view."""
    axis, sign, sa, ss, ta, ts = GL_TABLE[face].tolist()
    unit = lambda k, s: mi.ScalarVector3f(*[float(s) if j == k else 0.0 for j in range(3)])  # noqa
    return unit(axis, sign), unit(sa, ss), unit(ta, ts)


def cube_direction(face, s, t):
    """Unit direction through (s, t) of ``face`` (mi.UInt32 or int; Dr.Jit):
    the inverse of :func:`cube_face`."""
    face = mi.UInt32(face)
    sc, tc = dr.fma(mi.Float(s), 2.0, -1.0), dr.fma(mi.Float(t), 2.0, -1.0)
    d = mi.Vector3f(0.0)
    for k in range(6):
        major, s_axis, t_axis = cube_face_axes(k)
        dk = mi.Vector3f(major) + sc * mi.Vector3f(s_axis) + tc * mi.Vector3f(t_axis)
        d = dr.select(face == k, dk, d)
    return dr.normalize(d)


def direction_to_face(d):
    """(face index, s, t) of directions d (..., 3), GL convention."""
    d = np.asarray(d, dtype=np.float64)
    a = np.abs(d)
    is_x = (a[..., 0] >= a[..., 1]) & (a[..., 0] >= a[..., 2])
    is_y = ~is_x & (a[..., 1] >= a[..., 2])
    axis = np.where(is_x, 0, np.where(is_y, 1, 2))
    major = np.take_along_axis(d, axis[..., None], -1)[..., 0]
    face = 2 * axis + (major < 0)
    row = GL_TABLE[face]
    ma = np.abs(major)
    sc = row[..., 3] * np.take_along_axis(d, row[..., 2:3], -1)[..., 0]
    tc = row[..., 5] * np.take_along_axis(d, row[..., 4:5], -1)[..., 0]
    return face, 0.5 * (sc / ma + 1), 0.5 * (tc / ma + 1)


def face_to_direction(face, s, t, normalize=True):
    """Directions (..., 3) of face coordinates (s, t may lie outside [0, 1]:
    the face's plane extended)."""
    face = np.asarray(face)
    s, t = np.broadcast_arrays(np.asarray(s, np.float64), np.asarray(t, np.float64))
    face = np.broadcast_to(face, s.shape)
    row = GL_TABLE[face]
    d = np.zeros(s.shape + (3,))
    np.put_along_axis(d, row[..., 0:1], row[..., 1:2].astype(np.float64), -1)
    np.put_along_axis(d, row[..., 2:3], (row[..., 3] * (2 * s - 1))[..., None], -1)
    np.put_along_axis(d, row[..., 4:5], (row[..., 5] * (2 * t - 1))[..., None], -1)
    if normalize:
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return d


def texel_solid_angles(n: int) -> np.ndarray:
    """Solid angle of each texel of an n x n face (n, n), the same for all
    six faces: the rectangle [a0, a1] x [b0, b1] at distance 1 subtends
    F(a1,b1) - F(a0,b1) - F(a1,b0) + F(a0,b0), F(a, b) = atan2(ab, sqrt(1 + a^2 + b^2))."""
    e = np.linspace(-1.0, 1.0, n + 1)
    a, b = np.meshgrid(e, e, indexing="xy")
    f = np.arctan2(a * b, np.sqrt(1 + a * a + b * b))
    return f[1:, 1:] - f[1:, :-1] - f[:-1, 1:] + f[:-1, :-1]


def border_sources(n: int):
    """How the padded faces (6, n + 2, n + 2) are filled from the faces
    (6, n, n): flat source texel indices (3, 6 (n+2)^2) and weights.

    Interior texels copy themselves. A border texel copies the texel of the
    neighbouring face that touches the shared edge at the same place along
    it (found through the border texel's direction in the face's extended
    plane). A corner of the padding averages the three texels that meet at
    the cube's corner. Bilinear lookups in the padded faces are then
    continuous across every edge and corner."""
    m = n + 2
    f, ip, jp = np.meshgrid(np.arange(6), np.arange(m), np.arange(m), indexing="ij")
    i, j = ip - 1, jp - 1
    src = np.full((3, 6, m, m), -1, np.int64)
    w = np.zeros((3, 6, m, m), np.float32)
    out_i = (i < 0) | (i >= n)
    out_j = (j < 0) | (j >= n)
    inner = ~out_i & ~out_j
    src[0][inner] = ((f * n + i) * n + j)[inner]
    w[0][inner] = 1.0
    edge = out_i ^ out_j
    d = face_to_direction(f[edge], (j[edge] + 0.5) / n, (i[edge] + 0.5) / n, normalize=False)
    nf, ns, nt = direction_to_face(d)
    nj = np.clip(np.floor(ns * n).astype(np.int64), 0, n - 1)
    ni = np.clip(np.floor(nt * n).astype(np.int64), 0, n - 1)
    src[0][edge] = (nf * n + ni) * n + nj
    w[0][edge] = 1.0
    for fi in range(6):
        for ci, cj in ((0, 0), (0, m - 1), (m - 1, 0), (m - 1, m - 1)):
            own_i, own_j = min(max(ci - 1, 0), n - 1), min(max(cj - 1, 0), n - 1)
            nb_a = src[0, fi, ci, own_j + 1]    # border texel beside the corner, same row
            nb_b = src[0, fi, own_i + 1, cj]    # border texel beside the corner, same column
            src[:, fi, ci, cj] = ((fi * n + own_i) * n + own_j, nb_a, nb_b)
            w[:, fi, ci, cj] = 1.0 / 3.0
    src[src < 0] = 0
    return src.reshape(3, -1), w.reshape(3, -1)


def pad_faces(faces) -> np.ndarray:
    """(6, n + 2, n + 2, C) padded faces (see :func:`border_sources`)."""
    faces = np.asarray(faces, np.float32)
    n, c = faces.shape[1], faces.shape[3]
    src, w = border_sources(n)
    flat = faces.reshape(-1, c)
    out = (w[0][:, None] * flat[src[0]] + w[1][:, None] * flat[src[1]] + w[2][:, None] * flat[src[2]])
    return out.reshape(6, n + 2, n + 2, c).astype(np.float32)


# -- lookups ----------------------------------------------------------------

def cube_lookup(faces, d) -> np.ndarray:
    """Bilinear radiance of a cube map (6, n, n, C) along directions (..., 3),
    exactly as ``relief_cubemap`` filters it (up to float rounding)."""
    faces = _faces(faces, "cube_lookup")
    d = _directions(d, "cube_lookup")
    p = pad_faces(faces)
    n = faces.shape[1]
    f, s, t = direction_to_face(d)
    x = np.clip(s, 0.0, 1.0) * n + 0.5
    y = np.clip(t, 0.0, 1.0) * n + 0.5
    x0 = np.clip(np.floor(x).astype(np.int64), 0, n)
    y0 = np.clip(np.floor(y).astype(np.int64), 0, n)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    v00, v01 = p[f, y0, x0], p[f, y0, x0 + 1]
    v10, v11 = p[f, y0 + 1, x0], p[f, y0 + 1, x0 + 1]
    return ((1 - fy) * ((1 - fx) * v00 + fx * v01) + fy * ((1 - fx) * v10 + fx * v11)).astype(np.float32)


def latlong_directions(width: int, height: int) -> np.ndarray:
    """Directions (H, W, 3) of the texels of a lat-long map, where
    ``envmap`` places them: column centres u = (j + 0.5) / W, rows on
    v = i / (H - 1) (the first and last rows on the poles)."""
    u = (np.arange(width) + 0.5) / width
    v = np.arange(height) / (height - 1)
    phi, theta = np.meshgrid(2 * np.pi * u, np.pi * v, indexing="xy")
    return np.stack([np.sin(phi) * np.sin(theta), np.cos(theta), -np.cos(phi) * np.sin(theta)], -1)


def latlong_lookup(img, d) -> np.ndarray:
    """Bilinear radiance of a lat-long map (H, W, C) along directions
    (..., 3), with ``envmap``'s conventions (columns wrap, rows clamp)."""
    img = _image(img, "latlong_lookup")
    h, w = img.shape[:2]
    if w < 2 or h < 3:      # as envmap: at least 2 x 3 texels, repeating the last column / row
        img = np.pad(img, ((0, max(0, 3 - h)), (0, max(0, 2 - w)), (0, 0)), mode="edge")
        h, w = img.shape[:2]
    d = _directions(d, "latlong_lookup")
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    u = np.arctan2(d[..., 0], -d[..., 2]) / (2 * np.pi)
    v = np.arccos(np.clip(d[..., 1], -1, 1)) / np.pi
    x = (u - np.floor(u)) * w - 0.5
    y = v * (h - 1)
    x0 = np.floor(x).astype(np.int64)
    y0 = np.clip(np.floor(y).astype(np.int64), 0, h - 2)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    xa, xb = x0 % w, (x0 + 1) % w
    v00, v01, v10, v11 = img[y0, xa], img[y0, xb], img[y0 + 1, xa], img[y0 + 1, xb]
    return ((1 - fy) * ((1 - fx) * v00 + fx * v01) + fy * ((1 - fx) * v10 + fx * v11)).astype(np.float32)


# -- conversions ------------------------------------------------------------

def latlong_to_cube(img, size: int | None = None, supersample: int = 1) -> np.ndarray:
    """Resample a lat-long map (H, W, C) into a cube map (6, size, size, C)
    (default size: W / 4, the same angular resolution at the equator).
    Each texel gets the map's (bilinear) radiance at its centre, or the mean
    over ``supersample``^2 points spread over the texel."""
    img = _image(img, "latlong_to_cube")
    n = _size(size, "size", "latlong_to_cube", max(1, img.shape[1] // 4))
    k = _size(supersample, "supersample", "latlong_to_cube", 1)
    sub = (np.arange(k) + 0.5) / k
    g = (np.arange(n)[:, None] + sub[None, :]).reshape(-1) / n
    s, t = np.meshgrid(g, g, indexing="xy")
    out = np.empty((6, n, n, img.shape[2]), np.float32)
    for f in range(6):
        vals = latlong_lookup(img, face_to_direction(f, s, t))
        out[f] = vals.reshape(n, k, n, k, -1).mean(axis=(1, 3))
    return out


def cube_to_latlong(faces, width: int | None = None, height: int | None = None) -> np.ndarray:
    """Resample a cube map (6, n, n, C) into a lat-long map (H, W, C): each
    texel gets the cube map's (bilinear) radiance along the direction
    ``envmap`` gives that texel (default W = 4 n, H = W / 2 + 1)."""
    faces = _faces(faces, "cube_to_latlong")
    w = _size(width, "width", "cube_to_latlong", 4 * faces.shape[1])
    h = _size(height, "height", "cube_to_latlong", w // 2 + 1)
    if w < 2 or h < 3:
        raise ReliefError(f"cube_to_latlong: need width >= 2 and height >= 3, got {w} x {h}")
    return cube_lookup(faces, latlong_directions(w, h))


def _faces(faces, who: str) -> np.ndarray:
    """(6, n, n, C) float32 from an array, a list of six images or a dict px..nz."""
    if isinstance(faces, dict):
        missing = [k for k in FACES if k not in faces]
        if missing:
            raise ReliefError(f"{who}: faces {missing} missing; expected all of {FACES}")
        faces = [faces[k] for k in FACES]
    if isinstance(faces, (list, tuple)):
        if len(faces) != 6:
            raise ReliefError(f"{who}: expected six faces ({', '.join(FACES)}), got {len(faces)}")
        imgs = [_image(f, who) for f in faces]
        shapes = {im.shape for im in imgs}
        if len(shapes) != 1:
            raise ReliefError(f"{who}: faces differ in size: " +
                              ", ".join(f"{k} {im.shape[1]}x{im.shape[0]}" for k, im in zip(FACES, imgs)))
        faces = np.stack(imgs)
    faces = np.asarray(faces, np.float32)
    if faces.ndim == 3:
        faces = faces[..., None]
    if faces.ndim != 4 or faces.shape[0] != 6 or faces.shape[1] != faces.shape[2]:
        raise ReliefError(f"{who}: expected faces of shape (6, N, N, C), got {faces.shape}")
    return faces


def cross_to_faces(img, who: str = "cross_to_faces") -> np.ndarray:
    """Split a horizontal-cross image (3 N, 4 N, C) into faces (6, N, N, C)
    in the order px, nx, py, ny, pz, nz."""
    img = _image(img, who)
    h, w = img.shape[:2]
    if w % 4 or h % 3 or w // 4 != h // 3 or w == 0:
        raise ReliefError(f"{who}: expected a horizontal-cross image of 4N x 3N pixels "
                          f"(width:height = 4:3, N >= 1), got {w} x {h}")
    n = w // 4
    return np.stack([img[r * n:(r + 1) * n, c * n:(c + 1) * n] for r, c in (CROSS_CELLS[k] for k in FACES)])


def faces_to_cross(faces, fill: float = 0.0) -> np.ndarray:
    """Assemble faces (6, N, N, C) (or a list / dict px..nz) into a
    horizontal-cross image (3 N, 4 N, C); unused cells get ``fill``."""
    faces = _faces(faces, "faces_to_cross")
    n, c = faces.shape[1], faces.shape[3]
    out = np.full((3 * n, 4 * n, c), fill, np.float32)
    for k, face in zip(FACES, faces):
        r, col = CROSS_CELLS[k]
        out[r * n:(r + 1) * n, col * n:(col + 1) * n] = face
    return out
