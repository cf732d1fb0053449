"""Image files: EXR through OpenEXR (float32, exact), PNG previews through
Pillow. Every write goes to a temporary file in the target folder and is then
renamed, so no half-written file is ever left behind."""
from __future__ import annotations

import contextlib
import os
import secrets
import stat

import numpy as np

from mitsuba_plugins import ReliefError


def _create_beside(folder: str, suffix: str) -> str:
    """A new empty file in ``folder`` created with mode 0666, which the umask
    then reduces as for a plain ``open(path, "w")``; ``tempfile.mkstemp``
    creates 0600, which ``os.replace`` would carry onto every output."""
    for _ in range(100):
        tmp = os.path.join(folder, f".tmp-{secrets.token_hex(6)}{suffix}")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        except FileExistsError:
            continue
        return tmp
    raise FileExistsError(f"{folder}: no free temporary file name")


def _cannot_write(path: str, e: OSError) -> ReliefError:
    return ReliefError(f"{path}: cannot write: {e.strerror or e}")


@contextlib.contextmanager
def atomic_paths(paths, suffixes=None):
    """Yield one temporary path beside each of ``paths`` (ending in its
    suffix, default the path's extension); rename them all onto ``paths``
    once the block has written them, else remove them: a failure leaves none
    of the files (a filesystem error is a ReliefError naming the file)."""
    paths = [os.fspath(p) for p in paths]
    suffixes = suffixes or [os.path.splitext(p)[1] for p in paths]
    tmps = []
    try:
        for path, suffix in zip(paths, suffixes):
            if os.path.isdir(path):
                raise ReliefError(f"{path}: cannot write: it is a folder")
            folder = os.path.dirname(os.path.abspath(path))
            try:
                os.makedirs(folder, exist_ok=True)
                tmps.append(_create_beside(folder, suffix))
            except (FileExistsError, NotADirectoryError) as e:
                raise ReliefError(f"{path}: cannot write: {folder} is not a folder") from e
            except OSError as e:
                raise _cannot_write(path, e) from e
        yield list(tmps)
        for tmp, path in zip(tmps, paths):
            try:
                with contextlib.suppress(FileNotFoundError):
                    # overwriting keeps the old file's mode, as open(path, "w") would
                    os.chmod(tmp, stat.S_IMODE(os.stat(path).st_mode))
                os.replace(tmp, path)
            except OSError as e:
                raise _cannot_write(path, e) from e
    except BaseException:
        for tmp in tmps:
            with contextlib.suppress(FileNotFoundError):
                os.remove(tmp)
        raise


@contextlib.contextmanager
def atomic_path(path: str, suffix: str | None = None):
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success."""
    with atomic_paths([path], None if suffix is None else [suffix]) as (tmp,):
        yield tmp


def _as_image(img) -> np.ndarray:
    arr = np.asarray(img, dtype=np.float32)
    if arr.ndim == 2:
        arr = arr[..., None]
    if arr.ndim != 3:
        raise ReliefError(f"expected an (H, W) or (H, W, C) image, got shape {arr.shape}")
    return np.ascontiguousarray(arr)


def write_exr(path: str, img) -> None:
    """Write a float32 EXR (RGB for 3 channels, Y for 1, else channels 0..C-1)."""
    with atomic_path(path) as tmp:
        write_exr_channels(tmp, _exr_channels(_as_image(img)))


def _exr_channels(arr) -> dict:
    c = arr.shape[2]
    if c == 3:
        return {"RGB": arr}
    if c == 4:
        return {"RGBA": arr}
    if c == 1:
        return {"Y": np.ascontiguousarray(arr[..., 0])}
    return {str(i): np.ascontiguousarray(arr[..., i]) for i in range(c)}


def write_exr_channels(path: str, channels: dict) -> None:
    """An EXR of named float32 channels at ``path`` (written in place: give it
    a temporary path of :func:`atomic_paths`)."""
    import OpenEXR
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, channels).write(path)


def write_exr_with_preview(path: str, channels: dict, preview_image) -> list[str]:
    """The EXR ``path`` of ``channels`` and its PNG preview beside it: both or neither."""
    preview = os.path.splitext(path)[0] + ".png"
    with atomic_paths([path, preview]) as (tmp, tmp_png):
        write_exr_channels(tmp, channels)
        _png_to(tmp_png, preview_image)
    return [path, preview]


def read_exr(path: str) -> np.ndarray:
    import OpenEXR
    if not os.path.isfile(path):
        raise ReliefError(f"{path}: no such file")
    try:
        ch = OpenEXR.File(path).channels()
    except Exception as e:
        raise ReliefError(f"{path}: cannot read as EXR: {e}") from e
    for key in ("RGB", "RGBA", "Y"):
        if key in ch:
            arr = np.array(ch[key].pixels, dtype=np.float32)
            return arr if arr.ndim == 3 else arr[..., None]
    names = sorted(ch)
    return np.stack([np.array(ch[n].pixels, dtype=np.float32) for n in names], axis=-1)


def read_image(path: str) -> np.ndarray:
    """Read an EXR (linear) or an 8-bit image (sRGB, returned linear) as float32 (H, W, C)."""
    if str(path).lower().endswith(".exr"):
        return read_exr(path)
    from PIL import Image
    if not os.path.isfile(path):
        raise ReliefError(f"{path}: no such file")
    try:
        arr = np.asarray(Image.open(path).convert("RGB"), dtype=np.float32) / 255.0
    except Exception as e:
        raise ReliefError(f"{path}: cannot read image: {e}") from e
    return srgb_to_linear(arr)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    # sRGB transfer function (IEC 61966-2-1)
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    return np.where(x <= 0.04045, x / 12.92, np.power((x + 0.055) / 1.055, 2.4))


def to_png8(img, exposure: float = 0.0) -> np.ndarray:
    arr = _as_image(img)
    arr = np.nan_to_num(arr, nan=0.0, posinf=1.0, neginf=0.0) * (2.0 ** exposure)
    if arr.shape[2] == 1:
        arr = np.repeat(arr, 3, axis=2)
    elif arr.shape[2] > 3:
        arr = arr[..., :3]
    return (linear_to_srgb(arr) * 255.0 + 0.5).astype(np.uint8)


def write_png(path: str, img, exposure: float = 0.0) -> None:
    """Tone-mapped preview: exposure, clamp, sRGB, 8 bit."""
    with atomic_path(path) as tmp:
        _png_to(tmp, img, exposure)


def _png_to(path: str, img, exposure: float = 0.0) -> None:
    from PIL import Image
    Image.fromarray(to_png8(img, exposure)).save(path, format="PNG")


def check_image_path(path: str) -> None:
    """What :func:`write_image` accepts, said before any work is done."""
    if not os.fspath(path).lower().endswith((".exr", ".png")):
        raise ReliefError(f"{path}: expected an output file ending in .exr or .png")


def write_image(path: str, img) -> list[str]:
    """Write ``path`` (.exr, or .png) and, for an EXR, a PNG preview beside it.
    Returns the paths written."""
    path = os.fspath(path)
    if path.lower().endswith(".png"):
        write_png(path, img)
        return [path]
    check_image_path(path)
    return write_exr_with_preview(path, _exr_channels(_as_image(img)), img)
