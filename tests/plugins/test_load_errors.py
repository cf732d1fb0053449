"""A scene whose plugin rejects its parameters, through the command line: one
line naming the file, the plugin, the parameter and what was expected; no
traceback text (Mitsuba's XML parser embeds one in its RuntimeError); a
non-zero exit code; no output file."""
import re

import pytest

from relief.cli import main

SPHERE = '<scene version="3.0.0">\n  <shape type="sphere">{bsdf}</shape>\n</scene>\n'
EMITTER = '<scene version="3.0.0">\n  {bsdf}\n  <shape type="sphere"/>\n</scene>\n'
DIFFUSE = '<bsdf type="diffuse"/>'
HEIGHT = '<texture type="bitmap" name="height"><string name="filename" value="{png}"/></texture>'
NORMALS = '<string name="normalmap" value="{nm}"/>'
BOOL_MSG = r"expected a boolean \(true or false\), got string 'false'$"


def _bsdf(plugin, inner):
    return f'<bsdf type="{plugin}">{inner}</bsdf>'


def _emitter(plugin, inner):
    return f'<emitter type="{plugin}">{inner}</emitter>'


CASES = {
    "dielectric-ior": ('<bsdf type="relief_dielectric"><float name="int_ior" value="-1.2"/></bsdf>',
                       r"relief_dielectric: parameter 'int_ior': expected an index of refraction > 0, got -1\.2$"),
    "bumpmap-mode": (f'<bsdf type="relief_bumpmap"><string name="mode" value="wobble"/>'
                     f'<texture type="bitmap" name="height"><string name="filename" value="{{png}}"/></texture>'
                     f'{DIFFUSE}</bsdf>',
                     r"relief_bumpmap: parameter 'mode': expected one of 'height', 'tilt', got 'wobble'$"),
    "filter-transmission": (f'<bsdf type="relief_filter"><float name="transmission" value="1.7"/>{DIFFUSE}</bsdf>',
                            r"relief_filter: parameter 'transmission': expected a value in \[0\.0, 1\.0\], got 1\.7$"),
    "missing-texture": (f'<bsdf type="relief_normalmap"><string name="normalmap" value="missing.png"/>{DIFFUSE}</bsdf>',
                        r"relief_normalmap: parameter 'normalmap': expected an existing image file, got 'missing.png'$"),
    "missing-height-file": (f'<bsdf type="relief_bumpmap"><string name="filename" value="missing.exr"/>{DIFFUSE}</bsdf>',
                            r"relief_bumpmap: parameter 'filename': expected an existing image file, got 'missing.exr'$"),
    # An integer index: the built-in refuses it too ("expected string, got integer").
    "dielectric-ior-integer": (_bsdf("relief_dielectric", '<integer name="int_ior" value="2"/>'),
                               r"relief_dielectric: parameter 'int_ior': expected a float or a material name "
                               r"\(e\.g\. 'bk7', 'water', 'air'\), got integer 2$"),
    "dielectric-rgb-reflectance": (_bsdf("relief_dielectric", '<rgb name="specular_reflectance" value="1.5,1,1"/>'),
                                   r"relief_dielectric: parameter 'specular_reflectance': expected RGB values "
                                   r"in \[0\.0, 1\.0\], got \[1\.5, 1\.0, 1\.0\]$"),
    # The number and the RGB form of 'filter' are held to the same range.
    "filter-number-above-one": (_bsdf("relief_filter", f'<string name="mode" value="filtered"/>'
                                                       f'<float name="filter" value="1.5"/>{DIFFUSE}'),
                                r"relief_filter: parameter 'filter': expected a value in \[0\.0, 1\.0\], got 1\.5$"),
    "filter-rgb-above-one": (_bsdf("relief_filter", f'<string name="mode" value="filtered"/>'
                                                    f'<rgb name="filter" value="1.5,1,1"/>{DIFFUSE}'),
                             r"relief_filter: parameter 'filter': expected RGB values in \[0\.0, 1\.0\], "
                             r"got \[1\.5, 1\.0, 1\.0\]$"),
    "bumpmap-scale-string": (_bsdf("relief_bumpmap", HEIGHT + '<string name="scale" value="big"/>' + DIFFUSE),
                             r"relief_bumpmap: parameter 'scale': expected a number, got string 'big'$"),
    "envmap-scale-string": (_emitter("relief_envmap", '<string name="filename" value="{env}"/>'
                                                      '<string name="scale" value="big"/>'),
                            r"relief_envmap: parameter 'scale': expected a number, got string 'big'$"),
    "cubemap-scale-string": (_emitter("relief_cubemap", '<string name="filename" value="{cross}"/>'
                                                        '<string name="scale" value="big"/>'),
                             r"relief_cubemap: parameter 'scale': expected a number, got string 'big'$"),
    "envmap-filename-integer": (_emitter("relief_envmap", '<integer name="filename" value="3"/>'),
                                r"relief_envmap: parameter 'filename': expected a file name string, got integer 3$"),
    "cubemap-filename-integer": (_emitter("relief_cubemap", '<integer name="filename" value="3"/>'),
                                 r"relief_cubemap: parameter 'filename': expected a file name string, got integer 3$"),
    "cubemap-face-integer": (_emitter("relief_cubemap", "".join(f'<integer name="{k}" value="3"/>' for k in
                                                                ("px", "nx", "py", "ny", "pz", "nz"))),
                             r"relief_cubemap: parameter 'px': expected a file name string or an mi\.Bitmap, "
                             r"got integer 3$"),
    "bumpmap-filename-integer": (_bsdf("relief_bumpmap", '<integer name="filename" value="3"/>' + DIFFUSE),
                                 r"relief_bumpmap: parameter 'filename': expected a file name string, got integer 3$"),
    "normalmap-filename-integer": (_bsdf("relief_normalmap", '<integer name="normalmap" value="3"/>' + DIFFUSE),
                                   r"relief_normalmap: parameter 'normalmap': expected an RGB normal map "
                                   r"\(a texture, an RGB value or an image file name\), got integer 3$"),
    "normalmap-flip-string": (_bsdf("relief_normalmap", NORMALS + DIFFUSE +
                                    '<string name="flip_invalid_normals" value="false"/>'),
                              r"relief_normalmap: parameter 'flip_invalid_normals': " + BOOL_MSG),
    "normalmap-shadowing-string": (_bsdf("relief_normalmap", NORMALS + DIFFUSE +
                                         '<string name="use_shadowing_function" value="false"/>'),
                                   r"relief_normalmap: parameter 'use_shadowing_function': " + BOOL_MSG),
    "normalmap-flip-float": (_bsdf("relief_normalmap", NORMALS + DIFFUSE +
                                   '<float name="flip_invalid_normals" value="0.0"/>'),
                             r"relief_normalmap: parameter 'flip_invalid_normals': expected a boolean "
                             r"\(true or false\), got float 0$"),
    "bumpmap-flip-string": (_bsdf("relief_bumpmap", HEIGHT + DIFFUSE +
                                  '<string name="flip_invalid_normals" value="false"/>'),
                            r"relief_bumpmap: parameter 'flip_invalid_normals': " + BOOL_MSG),
    "bumpmap-shadowing-string": (_bsdf("relief_bumpmap", HEIGHT + DIFFUSE +
                                       '<string name="use_shadowing_function" value="false"/>'),
                                 r"relief_bumpmap: parameter 'use_shadowing_function': " + BOOL_MSG),
    "envmap-mis-string": (_emitter("relief_envmap", '<string name="filename" value="{env}"/>'
                                                    '<string name="mis_compensation" value="false"/>'),
                          r"relief_envmap: parameter 'mis_compensation': " + BOOL_MSG),
}


def write_images(tmp_path):
    """Image files the cases name: a height map, a normal map, a lat-long and a cross."""
    import mitsuba as mi
    import numpy as np
    files = {"png": tmp_path / "h.png", "nm": tmp_path / "nm.exr", "env": tmp_path / "env.exr",
             "cross": tmp_path / "cross.exr"}
    mi.util.write_bitmap(str(files["png"]), np.full((4, 4, 1), 0.5, np.float32), write_async=False)
    mi.Bitmap(np.full((4, 4, 3), [0.5, 0.5, 1.0], np.float32)).write(str(files["nm"]))
    mi.Bitmap(np.ones((8, 16, 3), np.float32)).write(str(files["env"]))
    mi.Bitmap(np.ones((6, 8, 3), np.float32)).write(str(files["cross"]))
    return {k: str(v) for k, v in files.items()}


@pytest.mark.parametrize("case", list(CASES))
def test_render_prints_one_line_naming_file_plugin_parameter(case, tmp_path, capsys):
    bsdf, expected = CASES[case]
    scene = tmp_path / "bad.xml"
    template = EMITTER if bsdf.startswith("<emitter") else SPHERE
    scene.write_text(template.format(bsdf=bsdf.format(**write_images(tmp_path))))
    out = tmp_path / "out.exr"
    rc = main(["render", str(scene), "-o", str(out), "--spp", "1"])
    err = capsys.readouterr().err
    assert rc != 0
    assert "Traceback" not in err and 'File "' not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    # file and the line of the plugin in it, then the plugin's own message
    assert re.match(r"relief render: error: " + re.escape(str(scene)) + r" \(line 2, col \d+\): " + expected,
                    lines[0]), lines[0]
    assert not out.exists() and not out.with_suffix(".png").exists()


# -- wrong kinds of value, against the built-ins --------------------------------
# (ours, built-in, the rest of the plugin's XML, parameter). relief_cubemap has
# no built-in: its scale and filename are compared with envmap's.
TYPED = [
    ("relief_normalmap", "normalmap", '<texture type="bitmap" name="normalmap"><string name="filename" '
                                      'value="{nm}"/><boolean name="raw" value="true"/></texture>' + DIFFUSE,
     ["flip_invalid_normals", "use_shadowing_function"]),
    ("relief_bumpmap", "bumpmap", HEIGHT + DIFFUSE, ["flip_invalid_normals", "use_shadowing_function"]),
    ("relief_envmap", "envmap", '<string name="filename" value="{env}"/>', ["mis_compensation"]),
]
WRONG_BOOLS = ['<string name="{p}" value="false"/>', '<float name="{p}" value="0.0"/>',
               '<integer name="{p}" value="1"/>']


def _load(kind, plugin, inner, files):
    import mitsuba as mi
    return mi.load_string(f'<{kind} version="3.0.0" type="{plugin}">{inner.format(**files)}</{kind}>')


def _kind(plugin):
    return "emitter" if plugin.endswith(("envmap", "cubemap")) else "bsdf"


@pytest.mark.parametrize("ours, builtin, base, params", TYPED)
def test_booleans_are_read_like_the_builtins(ours, builtin, base, params, tmp_path):
    # Errors inside mi.load_string arrive as RuntimeError carrying the plugin's text.
    files = write_images(tmp_path)
    kind = _kind(ours)
    for p in params:
        for wrong in WRONG_BOOLS:
            inner = base + wrong.format(p=p)
            with pytest.raises(RuntimeError, match="wrong type \\(expected boolean"):
                _load(kind, builtin, inner, files)
            with pytest.raises(RuntimeError, match=f"ReliefError: {ours}: parameter '{p}': expected a boolean"):
                _load(kind, ours, inner, files)
        attr = {"flip_invalid_normals": "flip_normals", "use_shadowing_function": "use_shadowing",
                "mis_compensation": "m_mis"}[p]
        for value in (False, True):
            inner = base + f'<boolean name="{p}" value="{str(value).lower()}"/>'
            _load(kind, builtin, inner, files)
            assert getattr(_load(kind, ours, inner, files), attr) is value


@pytest.mark.parametrize("plugin, param", [("normalmap", "flip_invalid_normals"),
                                           ("bumpmap", "use_shadowing_function"), ("envmap", "mis_compensation")])
def test_boolean_given_as_string_in_a_dict_is_refused_like_the_builtin(plugin, param):
    import mitsuba as mi
    import numpy as np
    bitmap = lambda a: {"type": "bitmap", "bitmap": mi.Bitmap(np.asarray(a, np.float32)), "raw": True}
    rest = {"normalmap": {"normalmap": bitmap(np.full((4, 4, 3), [0.5, 0.5, 1.0])), "bsdf": {"type": "diffuse"}},
            "bumpmap": {"height": bitmap(np.full((4, 4, 1), 0.5)), "bsdf": {"type": "diffuse"}},
            "envmap": {"bitmap": mi.Bitmap(np.ones((8, 16, 3), np.float32))}}[plugin]
    with pytest.raises(RuntimeError, match="wrong type \\(expected boolean, got string\\)"):
        mi.load_dict({"type": plugin, param: "false", **rest})
    with pytest.raises(RuntimeError, match=f"relief_{plugin}: parameter '{param}': expected a boolean"):
        mi.load_dict({"type": f"relief_{plugin}", param: "false", **rest})


@pytest.mark.parametrize("ours, builtin, inner, accepted", [
    ("relief_bumpmap", "bumpmap", HEIGHT + DIFFUSE + '<string name="scale" value="2"/>', False),
    ("relief_envmap", "envmap", '<string name="filename" value="{env}"/><string name="scale" value="2"/>', False),
    ("relief_envmap", "envmap", '<string name="filename" value="{env}"/><boolean name="scale" value="true"/>',
     False),
    ("relief_cubemap", "envmap", '<string name="filename" value="{cross}"/><string name="scale" value="2"/>',
     False),
    ("relief_envmap", "envmap", '<integer name="filename" value="2"/>', False),
    ("relief_cubemap", "envmap", '<integer name="filename" value="2"/>', False),
    ("relief_dielectric", "dielectric", '<integer name="int_ior" value="2"/>', False),
    ("relief_dielectric", "dielectric", '<boolean name="int_ior" value="true"/>', False),
    # integers are floats to the built-ins' float parameters
    ("relief_bumpmap", "bumpmap", HEIGHT + DIFFUSE + '<integer name="scale" value="2"/>', True),
    ("relief_envmap", "envmap", '<string name="filename" value="{env}"/><integer name="scale" value="2"/>', True),
    ("relief_cubemap", "envmap", '<string name="filename" value="{cross}"/><integer name="scale" value="2"/>', True),
])
def test_parameter_kinds_are_accepted_like_the_builtins(ours, builtin, inner, accepted, tmp_path):
    import mitsuba as mi
    import numpy as np
    files = write_images(tmp_path)
    if not accepted:
        with pytest.raises(RuntimeError, match="wrong type"):
            _load(_kind(builtin), builtin, inner, files)
        with pytest.raises(RuntimeError, match=f"ReliefError: {ours}: parameter '[a-z_]+': expected .*, "
                                               "got (string|integer|boolean) "):
            _load(_kind(ours), ours, inner, files)
        return
    ref = mi.traverse(_load(_kind(builtin), builtin, inner, files))
    got = mi.traverse(_load(_kind(ours), ours, inner, files))
    assert np.array(ref["scale"]).ravel()[0] == 2.0 and np.array(got["scale"]).ravel()[0] == 2.0
