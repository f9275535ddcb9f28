"""The parameters of every method, in the one ARX form of docs/formats.md.

.. math:: h_k = \\sum_{m=0}^{p} a_m v_{k-m} + \\sum_{n=1}^{q} b_n h_{k-n} + c

Static methods have p = 0 and q = 0. An optional linear accelerometer
correction f = A_acc f_raw + c_acc is applied before tilt compensation.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from compass_eol.common.fileio import InputError, atomic_write_text, read_json

from .errors import ParamsError, UnstableModelError
from .recursion import Recursion, spectral_radius

#: A parameters file is a few kB; one far larger is not one.
MAX_PARAMS_BYTES = 16 << 20

FORMAT = "compass-eol/params/1"
METHODS = ("dynamic", "multiposition", "ellipsoid", "identity")
#: Default stability margin for recursive models.
MAX_SPECTRAL_RADIUS = 0.95


@dataclass(frozen=True)
class AccelCorrection:
    """Linear accelerometer correction f = A f_raw + c (m/s^2)."""

    A: np.ndarray
    c: np.ndarray

    def apply(self, acc: np.ndarray) -> np.ndarray:
        return acc @ self.A.T + self.c


@dataclass(frozen=True, eq=False)
class ArxParams:
    """Fitted magnetometer model plus optional accelerometer correction."""

    method: str
    sample_rate_hz: float
    a: list[np.ndarray]
    b: list[np.ndarray]
    c: np.ndarray
    accel: AccelCorrection | None = None
    diagnostics: dict = field(default_factory=dict)

    @property
    def p(self) -> int:
        return len(self.a) - 1

    @property
    def q(self) -> int:
        return len(self.b)

    @property
    def n_parameters(self) -> int:
        return 9 * (len(self.a) + len(self.b)) + 3

    def spectral_radius(self) -> float:
        return spectral_radius(self.b)

    def static_map(self) -> tuple[np.ndarray, np.ndarray]:
        """DC gain W and offset c_s: at rest h = W v + c_s."""
        s = np.linalg.inv(np.eye(3) - sum(self.b, np.zeros((3, 3))))
        return s @ sum(self.a), s @ self.c

    def check_stable(self, limit: float = 1.0) -> None:
        rho = self.spectral_radius()
        if not rho < limit:
            raise UnstableModelError(f"model is unstable: spectral radius of b is {rho:.4f} (limit < {limit:g})")

    def correct_mag(self, mag: np.ndarray, runs: list[slice] | None = None) -> np.ndarray:
        """Run the model over raw samples (n, 3) run by run; history never crosses a run boundary."""
        mag = np.asarray(mag, float)
        runs = runs if runs is not None else [slice(0, len(mag))]
        rec = Recursion(self.b)
        out = np.empty_like(mag)
        for r in runs:
            v = mag[r]
            y = v @ self.a[0].T + self.c
            for m in range(1, len(self.a)):
                y += shift(v, m) @ self.a[m].T
            out[r] = rec.apply(y)
        return out

    def correct_acc(self, acc: np.ndarray) -> np.ndarray:
        return self.accel.apply(acc) if self.accel is not None else np.asarray(acc, float)

    # ---- JSON -------------------------------------------------------------
    def to_json(self) -> dict:
        doc = {"format": FORMAT, "model": "arx", "method": self.method,
               "sample_rate_hz": self.sample_rate_hz, "units": "uT",
               "a": [m.tolist() for m in self.a], "b": [m.tolist() for m in self.b],
               "c": self.c.tolist()}
        if self.accel is not None:
            doc["accel"] = {"A": self.accel.A.tolist(), "c": self.accel.c.tolist()}
        doc["diagnostics"] = self.diagnostics
        return doc

    def to_plain(self) -> dict:
        """:meth:`to_json` with numpy values turned into plain Python (for embedding in records)."""
        return json.loads(json.dumps(self.to_json(), default=_json_default))

    def save(self, path: str | Path) -> None:
        atomic_write_text(path, json.dumps(self.to_json(), indent=1, default=_json_default) + "\n")

    @classmethod
    def from_json(cls, doc: object, source: str = "<params>") -> ArxParams:
        if not isinstance(doc, dict):
            raise ParamsError(f"{source}: parameters must be a JSON object")
        if doc.get("format") != FORMAT:
            raise ParamsError(f"{source}: format is {doc.get('format')!r}, expected {FORMAT!r}")
        if doc.get("model") != "arx":
            raise ParamsError(f"{source}: model is {doc.get('model')!r}, expected 'arx'")
        if doc.get("units", "uT") != "uT":
            raise ParamsError(f"{source}: units is {doc.get('units')!r}, expected 'uT'")
        fs = doc.get("sample_rate_hz")
        if isinstance(fs, bool) or not isinstance(fs, (int, float)) or not math.isfinite(fs) or fs <= 0:
            raise ParamsError(f"{source}: sample_rate_hz must be a positive number, got {fs!r}")
        a = _matrices(doc.get("a"), "a", source)
        if not a:
            raise ParamsError(f"{source}: a must hold at least one 3x3 matrix")
        b = _matrices(doc.get("b", []), "b", source)
        c = _array(doc.get("c"), (3,), "c", source)
        accel = None
        if doc.get("accel") is not None:
            acc = doc["accel"]
            if not isinstance(acc, dict):
                raise ParamsError(f"{source}: accel must be an object with A and c")
            accel = AccelCorrection(_array(acc.get("A"), (3, 3), "accel.A", source),
                                    _array(acc.get("c"), (3,), "accel.c", source))
        diag = doc.get("diagnostics", {})
        p = cls(method=str(doc.get("method", "unknown")), sample_rate_hz=float(fs), a=a, b=b, c=c,
                accel=accel, diagnostics=diag if isinstance(diag, dict) else {})
        try:
            p.check_stable()
        except UnstableModelError as e:
            raise ParamsError(f"{source}: {e}") from e
        return p

    @classmethod
    def load(cls, path: str | Path) -> ArxParams:
        try:
            doc = read_json(path, MAX_PARAMS_BYTES, "parameters file")
        except InputError as e:
            raise ParamsError(str(e)) from None
        return cls.from_json(doc, str(path))


def identity_params(sample_rate_hz: float) -> ArxParams:
    """The uncorrected compass: h = v."""
    return ArxParams("identity", sample_rate_hz, [np.eye(3)], [], np.zeros(3))


def shift(v: np.ndarray, m: int) -> np.ndarray:
    """v_{k-m} for every k, holding v_0 before the start of the run."""
    if m == 0:
        return v
    return np.concatenate([np.repeat(v[:1], min(m, len(v)), axis=0), v[:-m]])[: len(v)]


def _array(x, shape, name, source) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ParamsError(f"{source}: {name} is not numeric") from None
    if a.shape != shape:
        raise ParamsError(f"{source}: {name} has shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        raise ParamsError(f"{source}: {name} holds a non-finite value")
    return a


def _matrices(x, name, source) -> list[np.ndarray]:
    if not isinstance(x, list):
        raise ParamsError(f"{source}: {name} must be a list of 3x3 matrices")
    return [_array(m, (3, 3), f"{name}[{i}]", source) for i, m in enumerate(x)]


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
