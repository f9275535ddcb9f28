"""How run_series keeps a run's plot series (schema 9, SERIES_CODEC ``q1-zlib``): each column of numbers rounded
to the step the plots need (results/series.py, SERIES_STEPS), as integers, differenced (neighbouring samples are
close), zig-zagged, split into byte planes (the high bytes are mostly zero) and zlib-compressed with a JSON
header naming each column; a column of text as its distinct values and an index each. About a third of the zlib
JSON of schema 8 at the same precision (docs/results.md)."""

from __future__ import annotations

import json
import math
import struct
import zlib

import numpy as np

from .series import DEFAULT_STEP, SERIES_STEPS


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _planes(ints: np.ndarray) -> bytes | None:
    """Differenced, zig-zagged, as four byte planes; None if a difference does not fit in 32 bits."""
    d = np.diff(ints, prepend=np.int64(0))
    z = (d << 1) ^ (d >> 63)
    if len(z) and (z.min() < 0 or z.max() >= 2 ** 32):
        return None
    return z.astype("<u4").view(np.uint8).reshape(-1, 4).T.tobytes()


def _unplanes(raw: bytes, n: int) -> np.ndarray:
    z = np.frombuffer(raw, np.uint8).reshape(4, n).T.copy().view("<u4").ravel().astype(np.int64)
    return np.cumsum((z >> 1) ^ -(z & 1))


def _column(name: str, values) -> tuple[object, bytes]:
    """A column's header entry and its bytes: ["i"] integers, ["q", step] numbers, ["s", distinct] text,
    ["v", values] anything else (verbatim)."""
    if isinstance(values, list) and values:
        if all(type(v) is int for v in values) and (b := _planes(np.asarray(values, np.int64))) is not None:
            return ["i"], b
        if all(_is_num(v) for v in values):
            step = SERIES_STEPS.get(name, DEFAULT_STEP)
            b = _planes(np.round(np.asarray(values, float) / step).astype(np.int64))
            if b is not None:
                return ["q", step], b
        if all(isinstance(v, str) for v in values):
            distinct = list(dict.fromkeys(values))
            if len(distinct) < 256:
                index = {v: i for i, v in enumerate(distinct)}
                return ["s", distinct], bytes(index[v] for v in values)
    return ["v", values], b""


def pack(series: dict) -> bytes:
    """The series as SERIES_CODEC keeps them: what ``unpack`` returns is the same within SERIES_STEPS."""
    header, body = {}, []
    for key, part in series.items():
        if not isinstance(part, dict):
            header[key] = ["v", part]
            continue
        n = max((len(v) for v in part.values() if isinstance(v, list)), default=0)     # the samples' columns
        cols = {}
        for name, values in part.items():
            cols[name], b = _column(name, values) if isinstance(values, list) and len(values) == n else (["v", values],
                                                                                                       b"")
            body.append(b)
        header[key] = ["c", n, cols]
    head = json.dumps(header, separators=(",", ":"), default=str).encode()
    return zlib.compress(struct.pack("<I", len(head)) + head + b"".join(body), 9)


def _decimals(step: float) -> int:
    """The decimals a multiple of ``step`` is written with (0.005: 3), so it reads back as 0.125, not 0.12500001."""
    return max(0, -math.floor(math.log10(step)))


def unpack(packed) -> dict:
    raw = zlib.decompress(bytes(packed))
    (size,) = struct.unpack_from("<I", raw)
    header, at, out = json.loads(raw[4:4 + size]), 4 + size, {}
    for key, entry in header.items():
        if entry[0] == "v":
            out[key] = entry[1]
            continue
        n, part = entry[1], {}
        for name, spec in entry[2].items():
            if spec[0] == "v":
                part[name] = spec[1]
            elif spec[0] == "s":
                part[name] = [spec[1][i] for i in raw[at:at + n]]
                at += n
            else:
                ints = _unplanes(raw[at:at + 4 * n], n)
                at += 4 * n
                part[name] = ints.tolist() if spec[0] == "i" else np.round(ints * spec[1], _decimals(spec[1])).tolist()
        out[key] = part
    return out
