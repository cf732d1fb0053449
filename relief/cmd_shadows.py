"""``relief shadows SCENE --light K -o areas.csv|.json``: exact lit areas (CAD).

Splits every face of the scene into lit and shadowed polygons for emitter K
(point, spot or directional; raster.shadows.shadow_polygons) and writes

* the table (``.csv`` or ``.json``): per shape and per face the area, the lit
  area and the lit fraction;
* the lit/shadowed model as a binary PLY beside it (``<output>.ply``; per
  triangle ``lit`` 1/0 and ``source``, the scene face it lies on).

``--sun-directions FILE``: a list of directions towards the sun (three
numbers a line, e.g. sun positions over a day; ``#`` starts a comment) instead
of the scene's lights: the table has one row per direction with each
shape's lit fraction, and a plot of lit fraction against direction index is
written beside it (``<output>.png``).  Every file is written to a temporary
file first, then renamed.
"""
from __future__ import annotations

import csv
import io
import json
import os

from mitsuba_plugins import ReliefError

from .scene_args import add_scene_args, load_scene


def add_parser(sub):
    p = sub.add_parser("shadows", help="exact lit and shadowed areas per shape and face (object-precision "
                                       "shadow polygons), PLY of the lit/shadowed model")
    add_scene_args(p)
    p.add_argument("--light", type=int, default=0, help="index of the emitter in scene.emitters() (default 0)")
    p.add_argument("--sun-directions", default=None,
                   help="text file of directions towards the sun, 'x y z' a line: one table row per direction, "
                        "and a plot")
    p.add_argument("-o", "--output", default="out/areas.csv", help="table to write: .csv or .json")
    p.set_defaults(func=run)


def read_directions(path: str):
    import numpy as np
    if not os.path.isfile(path):
        raise ReliefError(f"{path}: no such file")
    rows = []
    with open(path) as fh:
        for n, line in enumerate(fh, 1):
            line = line.split("#", 1)[0].replace(",", " ").strip()
            if not line:
                continue
            try:
                v = [float(x) for x in line.split()]
            except ValueError:
                v = []
            if len(v) != 3 or not np.all(np.isfinite(v)) or not any(v):
                raise ReliefError(f"{path}:{n}: expected a direction 'x y z' (three numbers, not all zero), "
                                  f"got {line!r}")
            rows.append(np.array(v) / np.linalg.norm(v))
    if not rows:
        raise ReliefError(f"{path}: no directions")
    return rows


def _table_bytes(fmt, header, rows, meta) -> bytes:
    if fmt == "json":
        return (json.dumps({**meta, "rows": [dict(zip(header, r)) for r in rows]}, indent=1) + "\n").encode()
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue().encode()


def _fraction(area, lit):
    return lit / area if area > 0 else 0.0


def run(args):
    from raster.shadows import shadow_polygons as sp
    from .option_checks import integer
    integer(args, "light", 0)
    out = args.output
    fmt = os.path.splitext(out)[1].lower().lstrip(".")
    if fmt not in ("csv", "json"):
        raise ReliefError(f"{out}: expected a .csv or .json output file")
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    directions = read_directions(args.sun_directions) if args.sun_directions else None
    scene = load_scene(args.scene, args.variant)
    stem = os.path.splitext(out)[0]
    if directions is None:
        model = sp.build(scene, light=args.light)
        header = ["kind", "shape", "face", "area", "lit_area", "lit_fraction"]
        rows = [["shape", sid, "", a, l, _fraction(a, l)] for sid, (a, l) in model.lit_area().items()]
        fa, fl = model.face_areas()
        ids = model.faces.shape_ids
        rows += [["face", ids[s], f, float(a), float(l), _fraction(a, l)]
                 for f, (s, a, l) in enumerate(zip(model.faces.shape, fa, fl))]
        sp.atomic_write(out, _table_bytes(fmt, header, rows, {"light": args.light}))
        model.write_ply(stem + ".ply")
        print(out)
        print(stem + ".ply")
        return 0
    from tqdm import tqdm
    faces = sp.Faces.from_scene(scene)
    header = ["index", "dx", "dy", "dz"] + [f"{sid}_lit_fraction" for sid in faces.shape_ids] + ["total_lit_fraction"]
    rows = []
    for k, d in enumerate(tqdm(directions, desc="sun directions", unit="dir")):
        areas = sp.build_for(faces, sp.LightGeometry("directional", d)).lit_area()
        A = sum(a for a, _ in areas.values())
        Lt = sum(l for _, l in areas.values())
        rows.append([k, *map(float, d)] + [_fraction(a, l) for a, l in areas.values()] + [_fraction(A, Lt)])
    sp.atomic_write(out, _table_bytes(fmt, header, rows, {"directions": args.sun_directions}))
    sp.atomic_write(stem + ".png", _plot(header, rows))
    print(out)
    print(stem + ".png")
    return 0


def _plot(header, rows) -> bytes:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    idx = [r[0] for r in rows]
    for j, name in enumerate(header[4:], start=4):
        ax.plot(idx, [r[j] for r in rows], marker=".", label=name.replace("_lit_fraction", ""),
                lw=2.5 if name == "total_lit_fraction" else 1.0)
    ax.set_xlabel("sun direction index")
    ax.set_ylabel("lit fraction")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()
