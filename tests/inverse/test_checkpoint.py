import numpy as np
import pytest

from inverse.checkpoint import load_checkpoint, save_checkpoint
from mitsuba_plugins import ReliefError


def test_round_trip(tmp_path):
    p = str(tmp_path / "c.npz")
    h = np.arange(12, dtype=np.float32).reshape(3, 4)
    save_checkpoint(p, {"heights": h, "step": 7, "history": [[0.5, 1.3]], "method": "adam"})
    s = load_checkpoint(p)
    assert np.array_equal(s["heights"], h) and s["step"] == 7 and s["history"] == [[0.5, 1.3]] and s["method"] == "adam"
    assert [f.name for f in tmp_path.iterdir()] == ["c.npz"]


def test_missing_and_corrupt(tmp_path):
    with pytest.raises(ReliefError, match="no checkpoint"):
        load_checkpoint(str(tmp_path / "none.npz"))
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"junk")
    with pytest.raises(ReliefError, match="not a relief checkpoint"):
        load_checkpoint(str(bad))
