"""The command line loads a scene the same way every run: Mitsuba's shape
merging (``optimize=True``) drops the ids of shapes that share a BSDF and puts
the merged mesh at a place in ``scene.shapes()`` that changes between loads,
which moved shape indices and per-shape rows (relief shadows' CSV) from run to
run. relief.scene_args.load_scene keeps every shape, in the file's order."""
from relief.scene_args import load_scene

SHAPES = "\n".join(
    f'<shape type="rectangle" id="panel{k}"><ref id="grey"/>'
    f'<transform name="to_world"><translate x="{k}" y="0" z="{k % 3}"/></transform></shape>' for k in range(6))
XML = f"""<scene version="3.0.0">
    <bsdf type="diffuse" id="grey"/>
    <shape type="cube" id="box"><bsdf type="diffuse"/></shape>
    {SHAPES}
    <shape type="rectangle" id="floor"><bsdf type="diffuse"/></shape>
    <emitter type="point"><point name="position" x="1" y="2" z="3"/></emitter>
</scene>"""


def test_shapes_keep_their_ids_and_the_files_order(tmp_path):
    path = tmp_path / "panels.xml"
    path.write_text(XML)
    want = ["box"] + [f"panel{k}" for k in range(6)] + ["floor"]
    for _ in range(8):
        assert [s.id() for s in load_scene(str(path)).shapes()] == want
