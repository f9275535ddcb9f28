"""Fast evaluation of the recursive part h_k = sum_n b_n h_{k-n} + y_k.

The recursion is written in companion (state-space) form with state
x_k = [h_k, h_{k-1}, ..., h_{k-q+1}] and transition matrix B (3q x 3q).
Diagonalising B = P diag(lambda) P^-1 turns the MIMO recursion into 3q
scalar first-order filters, each run over the whole array by
:func:`scipy.signal.lfilter` (compiled), instead of a Python loop per sample.

Every input is extended into the past with its first value (the run's
steady state), which is the documented initial condition of a run:
v history = v_0 and h history = (I - sum b)^-1 (sum a v_0 + c).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

#: Above this eigenvector condition number the modal form loses accuracy and
#: the exact per-sample loop is used instead.
_MAX_MODAL_COND = 1e8


def companion(b: list[np.ndarray]) -> np.ndarray:
    """Transition matrix of the h recursion, shape (3q, 3q)."""
    q = len(b)
    m = np.zeros((3 * q, 3 * q))
    for n, bn in enumerate(b):
        m[0:3, 3 * n:3 * n + 3] = bn
    if q > 1:
        m[3:, :-3] = np.eye(3 * (q - 1))
    return m


def spectral_radius(b: list[np.ndarray]) -> float:
    """Largest eigenvalue magnitude of the recursion; 0 for a static or FIR model."""
    if not b:
        return 0.0
    return float(np.max(np.abs(np.linalg.eigvals(companion(b)))))


class Recursion:
    """The linear operator y -> h for fixed b matrices, applied to whole arrays."""

    def __init__(self, b: list[np.ndarray]):
        self.q = len(b)
        self.b = [np.asarray(x, float) for x in b]
        self.modal = False
        if self.q:
            lam, p = np.linalg.eig(companion(self.b))
            if np.linalg.cond(p) < _MAX_MODAL_COND and np.all(np.abs(1 - lam) > 1e-9):
                pinv = np.linalg.inv(p)
                self.lam = lam
                self.qin = pinv[:, :3]      # P^-1 E: how each input component excites each mode
                self.rout = p[:3, :]        # E^T P: how each mode appears in h
                self.modal = True

    def mode_responses(self, u: np.ndarray) -> np.ndarray:
        """Scalar signals u (n, m) through each mode's filter 1/(1 - lambda z^-1).

        Returns complex (3q, n, m); the past of each column is its first value.
        """
        out = np.empty((len(self.lam),) + u.shape, dtype=complex)
        for i, lam in enumerate(self.lam):
            zi = (lam / (1.0 - lam)) * u[:1]
            out[i] = lfilter([1.0], [1.0, -lam], u, axis=0, zi=zi)[0]
        return out

    def mode_response_blocks(self, blocks):
        """:meth:`mode_responses` of a long signal given as consecutive blocks ``(slice, u_block)``,
        the filters' state carried from block to block: yields (slice, complex (3q, rows, m)), the
        same numbers as one call on the whole signal, in memory bounded by the block."""
        zi = None
        for sl, u in blocks:
            if zi is None:                      # the past of each column is its first value
                zi = [(lam / (1.0 - lam)) * u[:1] for lam in self.lam]
            out = np.empty((len(self.lam),) + u.shape, dtype=complex)
            for i, lam in enumerate(self.lam):
                out[i], zi[i] = lfilter([1.0], [1.0, -lam], u, axis=0, zi=zi[i])
            yield sl, out

    def apply(self, y: np.ndarray) -> np.ndarray:
        """h for input y (n, 3) of one contiguous run."""
        if self.q == 0:
            return y.copy()
        if self.modal:
            w = y @ self.qin.T                      # (n, 3q) modal inputs
            z = np.empty_like(w)
            for i, lam in enumerate(self.lam):
                z[:, i] = lfilter([1.0], [1.0, -lam], w[:, i], zi=[(lam / (1.0 - lam)) * w[0, i]])[0]
            return (z @ self.rout.T).real
        return self._loop(y)

    def _loop(self, y: np.ndarray) -> np.ndarray:
        bsum = sum(self.b)
        h0 = np.linalg.solve(np.eye(3) - bsum, y[0])
        hist = [h0] * self.q
        out = np.empty_like(y)
        for k in range(len(y)):
            hk = y[k].copy()
            for n in range(self.q):
                hk += self.b[n] @ hist[n]
            hist = [hk] + hist[:-1]
            out[k] = hk
        return out
