"""``relief scene NAME -o scene.xml``: write a builder of scenes/ as Mitsuba XML."""
from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("scene", help="write one of the scenes in scenes/ as a Mitsuba XML file (+ textures)")
    p.add_argument("name", nargs="?", help="scene builder name; omit to list them")
    p.add_argument("-o", "--output", default=None, help="XML file to write (default: out/<name>.xml)")
    p.add_argument("--variant", default=None)
    p.set_defaults(func=run)


def run(args):
    import inverse
    import scenes
    from scenes.export import export_xml
    if args.name is None:
        print("\n".join(scenes.names()))
        return 0
    # relief's plugins and inverse's relief_specular, which the glass scene names
    inverse.register(args.variant)
    for path in export_xml(scenes.build(args.name), args.output or f"out/{args.name}.xml"):
        print(path)
