"""Files relief writes (mitsuba_plugins.imageio.atomic_path: a temporary file
renamed onto the output) get the mode a plain ``open(path, "w")`` gives:
0666 less the umask for a new file, the old mode for an overwritten one."""
import os
import stat

import numpy as np
import pytest

from mitsuba_plugins.imageio import atomic_path, write_image


def _mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.fixture(params=[0o022, 0o002, 0o077])
def umask(request):
    old = os.umask(request.param)
    yield request.param
    os.umask(old)


def test_new_outputs_get_the_umask_mode(tmp_path, umask):
    plain = tmp_path / "plain.txt"
    with open(plain, "w") as f:
        f.write("x")
    out = tmp_path / "sub" / "results.json"
    with atomic_path(str(out)) as tmp:
        with open(tmp, "w") as f:
            f.write("{}")
    written = write_image(str(tmp_path / "r.exr"), np.zeros((2, 3, 3), np.float32))
    for path in [out, *written]:
        assert _mode(path) == 0o666 & ~umask == _mode(plain), path
    assert sorted(os.listdir(tmp_path)) == ["plain.txt", "r.exr", "r.png", "sub"]
    assert os.listdir(tmp_path / "sub") == ["results.json"]


def test_an_overwritten_output_keeps_its_mode(tmp_path, umask):
    path = tmp_path / "fit.png"
    path.write_bytes(b"old")
    os.chmod(path, 0o640)
    write_image(str(path), np.ones((2, 2, 3), np.float32))
    assert _mode(path) == 0o640
    assert path.read_bytes() != b"old"


def test_a_failed_write_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError):
        with atomic_path(str(tmp_path / "a.exr")) as tmp:
            open(tmp, "w").write("half")
            raise RuntimeError("interrupted")
    assert os.listdir(tmp_path) == []
