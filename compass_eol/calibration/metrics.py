"""Heading accuracy of a model on a dataset: RMSE and max error, static and dynamic, per pose."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from .dataset import Dataset
from .frames import tilt_compensated_heading, wrap180
from .model import ArxParams


@dataclass(frozen=True)
class SegmentScore:
    """Heading error statistics of one segment kind, degrees. None when there were no samples."""

    rmse_deg: float | None
    max_abs_deg: float | None
    n: int

    @classmethod
    def of(cls, err: np.ndarray) -> SegmentScore:
        if err.size == 0:
            return cls(None, None, 0)
        return cls(float(np.sqrt(np.mean(err ** 2))), float(np.max(np.abs(err))), int(err.size))


@dataclass(frozen=True)
class HeadingScore:
    static: SegmentScore
    dynamic: SegmentScore
    per_pose: dict[int, dict[str, SegmentScore]] = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"static": asdict(self.static), "dynamic": asdict(self.dynamic),
                "per_pose": {str(p): {k: asdict(v) for k, v in d.items()} for p, d in self.per_pose.items()}}


def heading_error(ds: Dataset, params: ArxParams, h: np.ndarray | None = None) -> np.ndarray:
    """Calibrated heading minus reference heading for every sample, wrapped to (-180, 180].

    ``h`` is the calibrated field if the caller already ran the model.
    """
    h = params.correct_mag(ds.mag, ds.runs()) if h is None else h
    f = params.correct_acc(ds.acc)
    return wrap180(tilt_compensated_heading(h, f) - ds.ref_heading)


def score(ds: Dataset, err: np.ndarray) -> HeadingScore:
    """Aggregate heading errors; ``transition`` samples are not scored."""
    st, dy = ds.static, ds.dynamic
    per_pose = {}
    for p in ds.poses:
        m = ds.pose == p
        per_pose[p] = {"static": SegmentScore.of(err[m & st]), "dynamic": SegmentScore.of(err[m & dy])}
    return HeadingScore(SegmentScore.of(err[st]), SegmentScore.of(err[dy]), per_pose)


def evaluate(ds: Dataset, params: ArxParams) -> HeadingScore:
    """Score ``params`` on ``ds`` in the recursive form the compass runs."""
    return score(ds, heading_error(ds, params))
