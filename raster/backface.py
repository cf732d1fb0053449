"""Back-face culling of closed meshes, where it cannot change the depth buffer.

Along any eye ray from outside a closed surface the crossings alternate,
entering first: every face turned away from the eye lies behind a face
turned towards it, so it never wins the depth test (Sutherland, Sproull &
Schumacker 1974, "back-face removal").  The rasterizer's coverage is
watertight, so a closed mesh covers every sample equally often with faces
towards and away from the eye, and away-faces can go before the depth test.

It holds for a part when (a) the part is closed (every edge has two faces
of opposite orientation, :func:`orientation`) and (b) every
vertex lies beyond the near plane (then the eye, at z = 0, is outside the
mesh, and no ray starts inside it or sees it clipped open).  "Towards the
eye" is the winding's facing times the part's orientation (outward when its
signed volume is positive).  Faces are dropped by the rasterizer's own facing,
so edge-on faces follow the coverage they would have had.  A few samples on
a silhouette, covered through the 1/256-sample snapping just outside the true
edge, then show the face towards the eye instead of the one behind it.
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np


def orientation(data) -> np.ndarray:
    """Per part: +1 closed and wound outwards, -1 closed and wound inwards,
    0 open (or of no volume); cached on ``data``."""
    cached = data.__dict__.get("_relief_orientation")
    if cached is not None:
        return cached
    out = np.zeros(len(data.parts), np.int32)
    if data.triangle_count:
        P = _host_geometry(data)[0] + 0.0                                   # -0 -> +0
        F = np.stack([np.array(f, dtype=np.int64) for f in data.faces], -1)
        part = np.array(data.face_part, dtype=np.int64)
        for k in range(len(data.parts)):
            Fk = F[part == k]
            if len(Fk) and _closed(P, Fk):
                # signed volume (divergence theorem): sum of det(v0, v1, v2) / 6
                vol = np.einsum("ij,ij->i", P[Fk[:, 0]], np.cross(P[Fk[:, 1]], P[Fk[:, 2]])).sum() / 6.0
                out[k] = 0 if vol == 0 else (1 if vol > 0 else -1)
    data.__dict__["_relief_orientation"] = out
    return out


def _closed(P, F) -> bool:
    """Every edge between two faces of opposite orientation, over vertices
    welded within 1e-6 of the part's size (tessellations repeat seam and pole
    vertices with rounding differences far below the rasterizer's
    1/256-sample snapping).  Welding rounds to a grid; a cluster split by a
    grid line reads as open (safe), so a second grid offset by half a cell is
    tried."""
    used = np.unique(F.ravel())
    if not np.isfinite(P[used]).all():
        return False
    size = max(float(np.ptp(P[used], 0).max()), 1e-30)
    return any(_closed_on_grid(P, F, used, 1e-6 * size, shift) for shift in (0.0, 0.5))


def _closed_on_grid(P, F, used, cell, shift) -> bool:
    key = np.floor(P[used] / cell + shift).astype(np.int64)
    _, rep = np.unique(key, axis=0, return_inverse=True)
    W = np.empty(int(used.max()) + 1, np.int64)
    W[used] = rep.ravel()
    W = W[F]
    # faces with a repeated welded corner (sphere poles) cover nothing
    W = W[(W[:, 0] != W[:, 1]) & (W[:, 1] != W[:, 2]) & (W[:, 2] != W[:, 0])]
    if len(W) == 0:
        return False
    from .shadow_volume import edge_table
    return bool(edge_table(W.ravel(), W[:, [1, 2, 0]].ravel())[3].all())


def _host_geometry(data):
    """(positions (V, 3) float64, part of each vertex) on the host, cached."""
    cached = data.__dict__.get("_relief_host_geometry")
    if cached is None:
        P = np.stack([np.array(data.positions[i], dtype=np.float64) for i in range(3)], -1)
        vp = np.full(len(P), -1, np.int64)
        for f in data.faces:
            vp[np.array(f, dtype=np.int64)] = np.array(data.face_part, dtype=np.int64)
        cached = data.__dict__["_relief_host_geometry"] = (P, vp)
    return cached


def drop_facing(data, camera) -> mi.Int32 | None:
    """Int32 per face for :func:`raster.rasterize.fragments` (``drop_facing``):
    1 drops the face when wound away from the eye, -1 when wound towards it
    (a part wound inwards), 0 keeps it; None when no part qualifies.  The
    near-plane test runs on the host (static positions, no device sync).
    ``camera`` None: an eye at infinity (an orthographic view), outside
    every mesh, with no near plane to cut one open."""
    orient = orientation(data)
    if not orient.any():
        return None
    ok = orient != 0
    if camera is not None:
        P, vpart = _host_geometry(data)
        M = np.asarray(camera.to_world, np.float64)
        z = (P - M[:3, 3]) @ M[:3, 2]
        near = camera.near * (1.0 + 1e-3)
        used = vpart >= 0
        close = np.bincount(vpart[used], weights=~(z[used] > near), minlength=len(data.parts)) > 0
        ok &= ~close
    if not ok.any():
        return None
    return dr.gather(mi.Int32, mi.Int32(np.where(ok, orient, 0).astype(np.int32)), data.face_part)
