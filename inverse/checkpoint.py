"""Checkpoints for fits: a flat dict of numpy arrays / scalars / strings in
one .npz, written atomically (temporary file, then rename), so an interrupted
fit resumes from the last complete checkpoint; and the checks and optimiser
state every fit shares (checkpoint path, resume fingerprint, Adam's moments)."""
from __future__ import annotations

import json
import os

import numpy as np

from mitsuba_plugins import ReliefError
from mitsuba_plugins.imageio import atomic_path


def save_checkpoint(path: str, state: dict) -> None:
    """``state``: str -> numpy array | number | str | JSON-able (lists, dicts)."""
    arrays, meta = {}, {}
    for key, value in state.items():
        if isinstance(value, np.ndarray):
            arrays[key] = value
        else:
            meta[key] = value
    arrays["__meta__"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    with atomic_path(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)


def load_checkpoint(path: str) -> dict:
    if not os.path.isfile(path):
        raise ReliefError(f"{path}: no checkpoint to resume from")
    try:
        with np.load(path) as data:
            state = {k: data[k] for k in data.files if k != "__meta__"}
            state.update(json.loads(bytes(data["__meta__"]).decode()))
    except Exception as e:
        raise ReliefError(f"{path}: not a relief checkpoint: {e}") from e
    return state


def check_checkpoint_args(who: str, checkpoint, checkpoint_every, resume) -> int:
    """``checkpoint_every`` as an int >= 0, or a ReliefError starting with ``who``
    (e.g. "fit_ior") when it is negative or when saving / resuming has no path."""
    try:
        every = int(checkpoint_every)
    except (TypeError, ValueError):
        raise ReliefError(f"{who}: checkpoint_every: expected an integer >= 0, got {checkpoint_every!r}") from None
    if every != checkpoint_every or every < 0:
        raise ReliefError(f"{who}: checkpoint_every: expected an integer >= 0, got {checkpoint_every!r}")
    if (every or resume) and not checkpoint:
        raise ReliefError(f"{who}: checkpoint: a checkpoint path is needed for checkpoint_every/resume")
    return every


def resume_state(path: str, fingerprint: dict) -> dict:
    """The checkpoint at ``path``, refused unless it was written by the fit
    that ``fingerprint`` describes (same data and settings)."""
    saved = load_checkpoint(path)
    if saved.get("fingerprint") != fingerprint:
        raise ReliefError(f"{path}: checkpoint of another fit ({saved.get('fingerprint')}), "
                          f"expected {fingerprint}")
    return saved


def adam_state(opt, key: str, prefix: str = "adam") -> dict:
    """Adam's step count and moments for ``key`` as checkpoint entries
    ``{prefix}_t``, ``{prefix}_m``, ``{prefix}_v``.
    (drjit.opt.Adam keeps (value, promoted, lr, (t, m_t, v_t, v_max)) per key.)"""
    _, _, _, (t, m, v, _) = opt.state[key]
    t = np.asarray(t).ravel()
    return {f"{prefix}_t": int(t[0]) if t.size else 0,
            f"{prefix}_m": np.array(m, dtype=np.float32).ravel(), f"{prefix}_v": np.array(v, dtype=np.float32).ravel()}


def restore_adam_state(opt, key: str, saved: dict, prefix: str = "adam") -> None:
    """Put the moments that :func:`adam_state` saved back into ``opt`` (whose
    ``key`` already holds the saved value)."""
    import mitsuba as mi
    value, promoted, lr, (_, _, _, vmax) = opt.state[key]
    opt.state[key] = (value, promoted, lr,
                      (mi.UInt32(int(saved[f"{prefix}_t"])), mi.Float(np.asarray(saved[f"{prefix}_m"]).ravel()),
                       mi.Float(np.asarray(saved[f"{prefix}_v"]).ravel()), vmax))
