"""Fast evaluation of the recursive part h_k = sum_n b_n h_{k-n} + y_k.

The recursion is written in companion (state-space) form with state
x_k = [h_k, h_{k-1}, ..., h_{k-q+1}] and transition matrix B (3q x 3q).
Diagonalising B = P diag(lambda) P^-1 turns the MIMO recursion into 3q
scalar first-order filters, each run over the whole array in blocks of
matrix products (:func:`first_order`), instead of a Python loop per sample.
(``scipy.signal.lfilter`` did the same, but importing scipy.signal costs
about 0.9 s of every ``compass-eol fit``.)

Every input is extended into the past with its first value (the run's
steady state), which is the documented initial condition of a run:
v history = v_0 and h history = (I - sum b)^-1 (sum a v_0 + c).
"""

from __future__ import annotations

import numpy as np

#: Samples per block of :func:`first_order`: lambda^k for k < 16 stays far from underflow for any stable
#: mode, and a 16 x 16 product per block is cheap (16 measured fastest of 16, 32 and 64 on the fit).
FILTER_BLOCK = 16
_LAG = np.arange(FILTER_BLOCK)[:, None] - np.arange(FILTER_BLOCK)[None, :]


def first_order(lam, u: np.ndarray, zi) -> tuple[np.ndarray, np.ndarray]:
    """y_k = lam y_{k-1} + u_k along axis 0, with y_0 = u_0 + zi: what ``scipy.signal.lfilter([1], [1, -lam],
    u, axis=0, zi=zi)`` returns, as (y, zf) with zf = lam y_last (the state for the next block).

    Within a block of L samples y = T u + lam^k s, T the lower-triangular Toeplitz matrix of the powers of
    lam and s the state entering the block. The states themselves follow s_b = lam^L s_(b-1) + lam y0_(b-1),
    y0 the blocks' zero-state ends: the same filter over n / L values, solved the same way (depth log_L n).
    Each block is held with its state as row 0, so one product [lam^k | T] @ [s; u] gives it whole.
    """
    u = np.asarray(u)
    n, tail = u.shape[0], u.shape[1:]
    dtype = np.result_type(u.dtype, np.asarray(lam).dtype)
    L = FILTER_BLOCK
    nb, full = -(-n // L), n // L
    flat = u.reshape(n, -1)
    U = np.zeros((nb, L + 1, flat.shape[1]), dtype)
    U[:full, 1:] = flat[:full * L].reshape(full, L, flat.shape[1])
    U[full:, 1:1 + n - full * L] = flat[full * L:]
    p = np.asarray(lam, dtype) ** np.arange(L)
    zi_shape = np.shape(zi)
    zi = np.asarray(zi, dtype).reshape(1, -1)
    if nb == 1:
        U[:, 0] = zi
    else:                                       # the state entering each block, by the same filter
        e = np.zeros((nb, U.shape[2]), dtype)
        e[1:] = lam * (p[::-1] @ U[:-1, 1:])    # each block's last output from a zero state
        U[:, 0] = first_order(p[-1] * lam, e, zi)[0]
    T = np.column_stack([p, np.where(_LAG >= 0, p[np.maximum(_LAG, 0)], 0)])
    if U.shape[2] == 1:                         # one signal: a single product, not nb small ones
        Y = U[:, :, 0] @ T.T
    else:
        Y = T @ U
    y = Y.reshape((nb * L,) + tail)[:n]
    return y, (lam * y[-1]).reshape(zi_shape)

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
                self._real_modes()

    def _real_modes(self) -> None:
        """The modes as 3q real signals: a real mode is one, a complex pair (lambda, conj lambda) two, the
        real and imaginary parts of lambda's response (conj lambda's is their conjugate, so it adds
        nothing). ``self.mix`` (3, 3, 3q) takes them to h: dh_j = sum_b mix[j, r, b] signal_b of input r.
        LAPACK returns the eigenvalues of a real matrix as exact conjugate pairs, real ones with imag 0."""
        m = self.rout[:, None, :] * self.qin.T[None, :, :]          # [j, r, mode]
        self.reps, mix, out = [], [], []                            # (mode index, lambda) of each
        for i, lam in enumerate(self.lam):
            if lam.imag == 0:
                self.reps.append((i, lam.real))
                mix.append(m[:, :, i].real)
                out.append(self.rout[:, i].real)
            elif lam.imag > 0:
                self.reps.append((i, lam))
                mix += [2 * m[:, :, i].real, -2 * m[:, :, i].imag]
                out += [2 * self.rout[:, i].real, -2 * self.rout[:, i].imag]
        self.mix = np.stack(mix, axis=2)
        self.out = np.array(out)                                    # (3q, 3): the real signals to h

    def real_mode_response_blocks(self, blocks):
        """Scalar signals through each mode's filter 1/(1 - lambda z^-1), as the real signals of
        :meth:`_real_modes`, for a long signal given as consecutive blocks ``(slice, u_block (rows, m))``:
        yields (slice, real (rows, 3q, m)), the filters' state carried from block to block, so the numbers
        are those of one pass over the whole signal in memory bounded by the block. The past of each column
        is its first value. A real mode is filtered in real arithmetic, a pair once."""
        zi = None
        for sl, u in blocks:
            if zi is None:                      # the past of each column is its first value
                zi = [(lam / (1.0 - lam)) * u[:1] for _, lam in self.reps]
            out = np.empty((len(u), self.mix.shape[2]) + u.shape[1:])
            b = 0
            for i, (_, lam) in enumerate(self.reps):
                y, zi[i] = first_order(lam, u, zi[i])
                if np.iscomplexobj(y):
                    out[:, b], out[:, b + 1] = y.real, y.imag
                    b += 2
                else:
                    out[:, b] = y
                    b += 1
            yield sl, out

    def apply(self, y: np.ndarray) -> np.ndarray:
        """h for input y (n, 3) of one contiguous run."""
        if self.q == 0:
            return y.copy()
        if self.modal:
            z = np.empty((len(y), len(self.out)))  # the real mode signals; a pair once (see _real_modes)
            b = 0
            for i, lam in self.reps:
                w = y @ self.qin[i]
                w = w.real if isinstance(lam, float) else w
                zi = first_order(lam, w, [(lam / (1.0 - lam)) * w[0]])[0]
                if isinstance(lam, float):
                    z[:, b] = zi
                    b += 1
                else:
                    z[:, b], z[:, b + 1] = zi.real, zi.imag
                    b += 2
            return z @ self.out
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
