"""Ellipsoid fitting (Li & Griffiths 2004): hard and soft iron from the data alone.

The raw samples lie on an ellipsoid v^T M v + 2 n^T v + d = 0. Its centre is
the hard-iron offset and M^(1/2) the symmetric soft-iron correction, scaled so
the corrected field has the local intensity. The rotation between sensor and
body axes is not observable this way, which is why the method trails the
multi-position method statically.
"""

from __future__ import annotations

import numpy as np

from .dataset import Dataset
from .errors import InsufficientDataError
from .field import LocalField

#: Li & Griffiths constraint for k = 4 (guarantees an ellipsoid).
_C = np.zeros((6, 6))
_C[:3, :3] = [[-1, 1, 1], [1, -1, 1], [1, 1, -1]]
_C[3:, 3:] = -4 * np.eye(3)
_CINV = np.linalg.inv(_C)

#: Smallest sample spread on any principal axis, as a fraction of the largest.
MIN_COVERAGE = 0.15


def fit_ellipsoid(ds: Dataset, fld: LocalField) -> tuple[np.ndarray, np.ndarray, dict]:
    """Return (A, c, diagnostics): h = A v + c with A symmetric, |h| = F on the fitted ellipsoid.

    Uses every sample that is not ``transition``.
    """
    use = ds.segment != "transition"
    v = ds.mag[use]
    if len(v) < 50:
        raise InsufficientDataError(f"{ds.source}: {len(v)} samples; the ellipsoid fit needs at least 50")
    mu = v.mean(axis=0)
    s = float(np.sqrt(np.mean(np.sum((v - mu) ** 2, axis=1))))
    if not s > 0:
        raise InsufficientDataError(f"{ds.source}: the magnetometer does not change; nothing to fit")
    u = (v - mu) / s
    sv = np.linalg.svd(u / np.sqrt(len(u)), compute_uv=False)
    if sv[-1] < MIN_COVERAGE * sv[0]:
        raise InsufficientDataError(
            f"{ds.source}: samples cover too little of the ellipsoid (principal spread ratio "
            f"{sv[-1] / sv[0]:.3f} < {MIN_COVERAGE}); turn the unit in tilted poses")
    x, y, z = u.T
    d_mat = np.array([x * x, y * y, z * z, 2 * y * z, 2 * x * z, 2 * x * y, 2 * x, 2 * y, 2 * z, np.ones_like(x)])
    S = d_mat @ d_mat.T
    s11, s12, s21, s22 = S[:6, :6], S[:6, 6:], S[6:, :6], S[6:, 6:]
    s22_inv_s21 = np.linalg.solve(s22, s21)
    e = _CINV @ (s11 - s12 @ s22_inv_s21)
    w, vecs = np.linalg.eig(e)
    v1 = np.real(vecs[:, np.argmax(np.real(w))])
    if v1[0] < 0:
        v1 = -v1
    v2 = -s22_inv_s21 @ v1
    M = np.array([[v1[0], v1[5], v1[4]], [v1[5], v1[1], v1[3]], [v1[4], v1[3], v1[2]]])
    n, d = v2[:3], v2[3]
    if np.min(np.linalg.eigvalsh(M)) <= 0:
        raise InsufficientDataError(f"{ds.source}: the samples do not determine an ellipsoid")
    uc = -np.linalg.solve(M, n)
    r2 = float(n @ np.linalg.solve(M, n) - d)
    if not r2 > 0:
        raise InsufficientDataError(f"{ds.source}: the fitted quadric is not a real ellipsoid")
    w, V = np.linalg.eigh(M)            # M is symmetric positive definite: its square root from eigh
    T = (V * np.sqrt(w)) @ V.T / np.sqrt(r2)
    A = fld.intensity_uT * T / s
    A = 0.5 * (A + A.T)
    centre = mu + s * uc
    radial = np.linalg.norm((v - centre) @ A.T, axis=1) - fld.intensity_uT
    return A, -A @ centre, {"hard_iron_uT": centre.tolist(),
                            "radial_residual_rms_uT": float(np.sqrt(np.mean(radial ** 2))),
                            "condition_number": float(np.linalg.cond(S))}
