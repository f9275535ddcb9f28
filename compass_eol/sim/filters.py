"""First-order recursive filters on whole blocks, in numpy: the simulated sensors' lags and the firmware's
recursion modes.

Each is ``y[k] = gain * x[k] + pole * y[k-1]``, carried from block to block in scipy.signal.lfilter's
state convention (``zi`` is ``pole * y[-1]``), so a block split anywhere gives the same samples. Why not
lfilter itself: importing scipy.signal also imports scipy.stats and scipy.optimize, most of a second of
CPU at every simulator's start (each `compass-eol run` on the built-in simulator starts one), for a
recursion this short. A block is filtered in chunks of CHUNK samples, each a lower-triangular matrix of
the pole's powers: whole-array arithmetic, and no power beyond CHUNK, so nothing overflows.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

CHUNK = 64


@lru_cache(maxsize=64)
def _powers(pole: complex | float) -> tuple[np.ndarray, np.ndarray]:
    """The chunk's impulse matrix P[k, j] = pole**(k - j) (j <= k) and the state's weights pole**k."""
    k = np.arange(CHUNK)
    lag = k[:, None] - k[None, :]
    p = np.where(lag >= 0, np.power(pole, np.maximum(lag, 0)), 0)
    return p, np.power(pole, k)


def first_order(x: np.ndarray, pole: complex | float, gain: float, zi: complex | float):
    """``y[k] = gain * x[k] + pole * y[k-1]`` over the 1-D block ``x``, ``zi`` the state the block starts
    from (lfilter's: ``pole * y[-1]``). Returns the filtered block and the state to start the next from."""
    matrix, weights = _powers(pole)
    y = np.empty(len(x), dtype=np.result_type(x, pole, zi, float))
    state = zi
    for start in range(0, len(x), CHUNK):
        part = x[start:start + CHUNK]
        m = len(part)
        y[start:start + m] = gain * (matrix[:m, :m] @ part) + weights[:m] * state
        state = pole * y[start + m - 1]
    return y, state
