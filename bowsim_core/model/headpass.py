"""Eight outputs of one direct sum in one pass over its taps.

Used by the heads of `bowsim_core.model.fftconv` and the probe filter of
`bowsim_core.model.probe`. `head_pass(head, hs, hist, xs, n, out, o)` writes

    out[o + i] = sum_{j < n} head[hs + j] hist[xs + j + i],  i < LANES,

the far head sums of eight consecutive steps (the window slides by one sample per step). LLVM
vectorises the loop over the taps with the eight sums in eight vector accumulators: per four
taps, one load of the taps and eight of the history for 32 multiply-adds. Eight single sums
need 16 loads for them, and the heads are bound by loads (docs/modules.md, issue 17).
`near_sum` is the 8-tap sum of one step.

The indices are masked non-negative (`bowsim_core.model.config.NON_NEGATIVE`), without which
the loop stays scalar, 4x slower than a single sum.
"""

from __future__ import annotations

import numba

from bowsim_core import jit_cache
from bowsim_core.model import config
from bowsim_core.model.config import NON_NEGATIVE

jit_cache.configure()  # before the first cached kernel

LANES = 8  # outputs per pass (steps per head block)


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def head_pass(head, hs, hist, xs, n, out, o):
    """out[o + i] = sum_{j < n} head[hs + j] hist[xs + j + i] for i < LANES (indices >= 0)."""
    hs &= NON_NEGATIVE
    xs &= NON_NEGATIVE
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 0.0
    for j in range(n):
        r = head[hs + j]
        a0 += r * hist[xs + j]
        a1 += r * hist[xs + 1 + j]
        a2 += r * hist[xs + 2 + j]
        a3 += r * hist[xs + 3 + j]
        a4 += r * hist[xs + 4 + j]
        a5 += r * hist[xs + 5 + j]
        a6 += r * hist[xs + 6 + j]
        a7 += r * hist[xs + 7 + j]
    out[o] = a0
    out[o + 1] = a1
    out[o + 2] = a2
    out[o + 3] = a3
    out[o + 4] = a4
    out[o + 5] = a5
    out[o + 6] = a6
    out[o + 7] = a7


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def near_sum(head, hs, hist, xs):
    """sum_{k < LANES} head[hs + k] hist[xs + k] (indices >= 0)."""
    hs &= NON_NEGATIVE
    xs &= NON_NEGATIVE
    acc = 0.0
    for k in range(LANES):
        acc += head[hs + k] * hist[xs + k]
    return acc
