"""Streaming decimation of `SignalBlock`s from f_s to the output rate (spec §12).

A cascade of 2:1 half-band FIR stages (`halfband_taps`): every float field filtered, the
controls (`EXACT_FIELDS`) and the contact state taken at the step aligned with the cascade's
group delay, so any cut of a run gives the same output (`Decimator`).
"""


from __future__ import annotations

import numba
import numpy as np

from bowsim_core import jit_cache
from bowsim_core.errors import ParameterError
from bowsim_core.model import config
from bowsim_core.model.base import EXACT_FIELDS, OUT_FIELDS, SignalBlock, stack_rows
from bowsim_core.model.config import NON_NEGATIVE
from bowsim_core.model.states import STICK

jit_cache.configure()  # before the first cached kernel

__all__ = ["Decimator", "halfband_taps"]


HALFBAND_TAPS = 55
"""Half-band FIR length (4k+3): Kaiser-windowed sinc at f_s/4, Kaiser beta 7.86. At
88.2 -> 44.1 kHz: pass-band ripple 0.0014 dB to 18 kHz (-0.7 dB at 20 kHz), at least 76 dB
of rejection from 26.1 kHz up, so everything below 18 kHz is alias-free (the model's low-pass
ends at 1.4 f_c = 18.5 kHz)."""
HALFBAND_DELAY = (HALFBAND_TAPS - 1) // 2
"""Group delay of one stage in input samples (27)."""


def halfband_taps() -> np.ndarray:
    """Return the taps of the 2:1 decimation filter.

    Half-band: the taps at even offsets from the centre, except the centre, are zero (set
    exactly; the sinc gives them to rounding), so `_decimate2` skips them.
    """
    j = np.arange(HALFBAND_TAPS) - HALFBAND_DELAY
    h = 0.5 * np.sinc(0.5 * j) * np.kaiser(HALFBAND_TAPS, 7.86)
    h[(j % 2 == 0) & (j != 0)] = 0.0
    return h / h.sum()


_TAPS = halfband_taps()
"""The taps every `Decimator` shares (never written; the Kaiser window costs 0.25 ms a call)."""


# nogil: a per-block entry point, run on a worker thread by the fast-mode ROS node
@numba.njit(cache=True, fastmath=config.FASTMATH, nogil=True)
def _decimate2(x, st, tail, stail, n0, taps, delay, exact, y, sy):
    """One 2:1 stage for a block: y[m] = sum_j taps[j] x[2m' - j] at the even global steps.

    ``tail``/``stail`` hold the last taps.size-1 inputs of the previous block (zeros / STICK
    before t = 0) and are updated in place. ``sy`` takes the state of step 2m' - delay, the
    input sample aligned with the filter's group delay, and so do the rows r with
    ``exact[r]`` (the controls) instead of being filtered. Only the centre tap and the taps
    at odd offsets from it are used (`halfband_taps`).
    """
    nt = taps.size
    nf = x.shape[0]
    n = x.shape[1]
    h = nt - 1
    k0 = n0 + (n0 & 1)  # first even global step in the block
    i0 = k0 - n0
    n_out = (n - i0 + 1) // 2
    # polyphase, on the input extended by the tail (index j < h: tail[j], else x[j - h]):
    # output m's centre input sits at q0 + 2m; the inputs of the other non-zero taps,
    # q0 + 2m +- d (d odd), all have the other parity
    q0 = i0 + h - delay
    p0 = q0 & 1
    n_ph = (h + n) // 2 + 1
    cen = np.empty(n_ph)  # cen[j] = input[2j + p0]
    oth = np.empty(n_ph)  # oth[j] = input[2j + 1 - p0]
    for r in range(nf):
        if exact[r]:  # taken at the aligned step, like the state
            for m in range(n_out):
                ii = i0 + 2 * m - delay
                y[r, m] = x[r, ii] if ii >= 0 else tail[r, h + ii]
            continue
        if not (tail[r].any() or x[r].any()):  # an unused signal: zeros, exactly
            for m in range(n_out):
                y[r, m] = 0.0
            continue
        for j in range(h + n):
            v = tail[r, j] if j < h else x[r, j - h]
            if (j & 1) == p0:
                cen[j >> 1] = v
            else:
                oth[j >> 1] = v
        # every index masked non-negative: LLVM then drops numba's wraparound code and
        # vectorises the tap loops, 10x (`bowsim_core.model.config.NON_NEGATIVE`)
        u0 = ((q0 - p0) // 2) & NON_NEGATIVE
        for t0 in range(0, n_out, 256):  # output tiles that stay in L1 across the taps
            t0 &= NON_NEGATIVE
            t1 = min(n_out, t0 + 256)
            for m in range(t0, t1):
                m &= NON_NEGATIVE
                y[r, m] = taps[delay] * cen[u0 + m]
            for d in range(1, delay + 1, 2):
                a = ((q0 + d - 1 + p0) // 2) & NON_NEGATIVE  # input[q0 + 2m + d] = oth[a + m]
                b = ((q0 - d - 1 + p0) // 2) & NON_NEGATIVE  # input[q0 + 2m - d] = oth[b + m]
                tp, tm = taps[delay - d], taps[delay + d]
                for m in range(t0, t1):
                    m &= NON_NEGATIVE
                    y[r, m] += tp * oth[a + m] + tm * oth[b + m]
    for m in range(n_out):
        ii = i0 + 2 * m - delay
        sy[m] = st[ii] if ii >= 0 else stail[h + ii]
    for r in range(nf):  # the last h inputs
        for j in range(h):
            jj = n + j  # extended index
            tail[r, j] = tail[r, jj] if jj < h else x[r, jj - h]
    for j in range(h):  # the last h states; loops, not slice copies (no shape-check code)
        jj = n + j
        stail[j] = stail[jj] if jj < h else st[jj - h]
    return n_out


class Decimator:
    """Streaming decimation of SignalBlocks from f_s to f_s / 2**k (a cascade of half-bands).

    Every float field is filtered by the half-band FIR of `halfband_taps`, except the controls
    (`EXACT_FIELDS`); the state of output sample m, and the controls, are those of the input
    step aligned with the cascade's group delay (each stage takes its step 2m - 27), so output
    sample m describes physical time (2**k m - D) / f_s with D = 27 (2**k - 1) input steps.
    Inputs before t = 0 are taken as 0 (state stick), controls as their first value, so the
    controls are the model's exactly: no ringing, β stays in (0, 0.5). Blocks must be fed in
    order; any cut of a run gives the same output.

    :param fs: input rate (Hz); fs / out_rate must be a power of 2.
    :param out_rate: output rate (Hz), 44.1 kHz by default.
    :param fields: the float fields to decimate (`OUT_FIELDS` by default; each field is
        filtered on its own, so a subset gives those fields bit for bit). `__call__` needs
        them all; `decimate` takes any subset, the empty one too (the states only).
    """

    def __init__(self, fs: float, out_rate: float = config.OUTPUT_RATE_DEFAULT,
                 fields: tuple[str, ...] = OUT_FIELDS) -> None:
        ratio = fs / out_rate
        stages = int(round(np.log2(ratio))) if ratio >= 1 else -1
        if stages < 0 or abs(2.0 ** stages - ratio) > 1e-9 * ratio:
            raise ParameterError("numerics.fs", fs, f"{out_rate:g} Hz x 2**k",
                                 "decimation to the output rate needs a power-of-2 ratio")
        self.fs, self.out_rate, self.stages = float(fs), float(out_rate), stages
        self.taps = _TAPS
        self.fields = tuple(fields)
        self._exact = np.array([name in EXACT_FIELDS for name in self.fields], np.uint8)
        self.reset()

    def reset(self) -> None:
        """Forget the filter history (back to t = 0)."""
        nt, nf = self.taps.size, len(self.fields)
        self._tails = [np.zeros((nf, nt - 1)) for _ in range(self.stages)]
        self._stails = [np.full(nt - 1, STICK, np.uint8) for _ in range(self.stages)]
        self._next = [0] * (self.stages + 1)

    def __call__(self, block: SignalBlock) -> SignalBlock:
        """Decimate the next block of the run; returns the output-rate SignalBlock."""
        first, st, x = self.decimate(block)
        return SignalBlock(first_sample=first, sample_rate=self.out_rate,
                           state=np.ascontiguousarray(st),
                           **{name: np.ascontiguousarray(x[r])
                              for r, name in enumerate(OUT_FIELDS)})

    def decimate(self, block: SignalBlock) -> tuple[int, np.ndarray, np.ndarray]:
        """Decimate the next block of the run.

        Returns (first output sample, states, rows of ``fields`` at the output rate).
        """
        if block.first_sample != self._next[0]:
            raise ValueError(f"Decimator expects step {self._next[0]}, got block at "
                             f"{block.first_sample}")
        x = np.empty((len(self.fields), len(block)))
        if self.fields == OUT_FIELDS:  # one GIL-free copy (the fast-mode node's path)
            stack_rows(tuple(getattr(block, name) for name in OUT_FIELDS), x)
        else:
            for r, name in enumerate(self.fields):
                x[r] = getattr(block, name)
        st = block.state
        first = block.first_sample
        for k in range(self.stages):
            n0 = self._next[k]
            if n0 == 0 and x.shape[1]:  # a control before t = 0 is its first value
                self._tails[k][self._exact == 1] = x[self._exact == 1, :1]
            y = np.empty((x.shape[0], (x.shape[1] + 1) // 2 + 1))
            sy = np.empty(y.shape[1], np.uint8)
            m = _decimate2(x, st, self._tails[k], self._stails[k], n0, self.taps,
                           HALFBAND_DELAY, self._exact, y, sy)
            self._next[k] = n0 + x.shape[1]
            x, st = y[:, :m], sy[:m]
            first = (n0 + 1) // 2
        self._next[0] = block.first_sample + len(block)
        return first, st, x


