"""A run's data files: streams and arrays written whole (temp file + rename), hashed for the record."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

from .recorder import StreamRecorder


def savez(path: Path, **arrays) -> None:
    """np.savez_compressed through a temporary file and a rename: never half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def host_map(rec: StreamRecorder):
    """Last compass counter of each block and the host time it arrived (for a station without SYNC)."""
    last = np.array([int(b.counter[-1]) for b in rec.blocks]) if rec.blocks else np.zeros(0)
    return last, np.array(rec.block_host_t)


def save_stream_arrays(run_dir: Path, name: str, b, ref: dict, lab: list, last, host) -> dict[str, Path]:
    """Both streams, the labels and the compass blocks' host times, as one npz."""
    path = run_dir / f"{name}_streams.npz"
    savez(path, counter=b.counter, mag=b.mag, acc=b.acc, heading=b.heading, pitch=b.pitch, roll=b.roll,
          **{f"ref_{k}": v for k, v in ref.items()}, block_last_counter=last, block_host_t=host,
          label_counter=np.array([x.counter for x in lab]), label_pose=np.array([x.pose for x in lab]),
          label_segment=np.array([x.segment for x in lab]))
    return {f"{name}_streams": path}


def remove_leftovers(run_dir: Path) -> int:
    """Delete temp files a killed run left in its folder; returns how many."""
    n = 0
    for p in run_dir.glob(".*.tmp"):
        p.unlink(missing_ok=True)
        n += 1
    return n
