"""The unit's own calibrated heading against the aligned reference: the verification scores."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compass_eol.calibration.frames import wrap180
from compass_eol.calibration.metrics import SegmentScore

from .aligned import Aligned


@dataclass(frozen=True)
class Verification:
    static: SegmentScore
    dynamic: SegmentScore
    per_pose: dict[int, dict[str, SegmentScore]]
    #: Heading error of every verification sample (deg), its segment and pose, for reports.
    error: np.ndarray
    segment: np.ndarray
    pose: np.ndarray
    t: np.ndarray
    ref_heading: np.ndarray


def verification(al: Aligned) -> Verification:
    """The unit's own calibrated heading against the reference, on the verification samples."""
    m = (al.phase == "verification") & (al.pose >= 0)
    err = wrap180(al.block.heading[m] - al.ref_heading[m])
    seg, pose = al.segment[m], al.pose[m]
    per = {int(p): {k: SegmentScore.of(err[(pose == p) & (seg == k)]) for k in ("static", "dynamic")}
           for p in np.unique(pose)}
    return Verification(SegmentScore.of(err[seg == "static"]), SegmentScore.of(err[seg == "dynamic"]), per,
                        err, seg, pose, al.t[m], al.ref_heading[m])
