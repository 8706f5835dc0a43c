"""Exact streaming convolution of departure histories with reflection functions (spec §4.4).

Every reflection function r (spec §4.3.2) is stored as an ``offset`` o >= 1 plus a compact
kernel, ``r[o + i] = kernel[i]``. Its output at step n (the arrival at the bow) is

    a[n] = sum_{j >= o} r[j] d[n - j]  (departures up to n - o only),

split into directly summed heads and FFT-partitioned tails; a head's lags >= `LANES` are
summed for `LANES` steps at once (`bowsim_core.model.headpass`).

Design notes: docs/modules.md (`bowsim_core/model/fftconv.py`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from bowsim_core import jit_cache
from bowsim_core.model import config
from bowsim_core.model.config import NON_NEGATIVE
from bowsim_core.model.headpass import LANES, head_pass, near_sum
from bowsim_core.model.rfft import MAX_HALF, MIN_HALF, irfft_rows, rfft_rows

jit_cache.configure()  # before the first cached kernel

# columns of the convolver table ci
C_CH = 0  # input channel (row of hist)
C_OFFSET = 1  # first lag o of the kernel
C_BLOCK = 2  # partition / block size B (power of 2)
C_HEAD_START = 3  # start of the reversed head taps in `head`
C_HEAD_LEN = 4  # number of head taps (lags o .. o+len-1)
C_PART_START = 5  # start of the partition spectra in `parts`
C_N_PART = 6  # number of FFT partitions
C_P_FIRST = 7  # index p of the first FFT partition (>= 1)
C_FDL_START = 8  # start of this convolver's FDL in `fdl`
C_FDL_SIZE = 9  # number of segment spectra kept (= last partition index)
C_OUT_START = 10  # start of this convolver's block output in `outbuf`
C_FAR = 11  # far head taps (lags >= LANES, `_head_blocks`): the first C_FAR of the reversed head
C_NEAR_TAPS = 12  # start in `head` of the near taps at lags LANES .. 1 (zero outside o .. LANES-1)
N_COLS = 13

# Cost model for `choose_block` (ns, measured with numba 0.68 on the dev machine): one direct
# tap, one complex multiply-add per FFT bin, and the fixed cost of one block update (rfft +
# irfft of size 2B plus bookkeeping) for each block size B. The block costs were measured with
# the rocket-fft transforms; `bowsim_core.model.rfft`'s block updates cost 0.96 of theirs. The
# head pass (`_head_blocks`) made direct taps cheaper, but a lower tap cost measured slower.
_NS_PER_TAP = 0.085
_NS_PER_CMAC = 0.48
_NS_BLOCK = {16: 1180.0, 32: 1040.0, 64: 1540.0, 128: 2420.0, 256: 5140.0, 512: 10800.0}


def _layout(offset: int, length: int, block: int) -> tuple[int, int, int]:
    """Return (head_len, p_first, n_part) of a kernel at lags offset..offset+length-1."""
    last = offset + length - 1
    head_len = max(0, min(block, last + 1) - offset)
    first_tail = max(offset, block)
    if first_tail > last:
        return head_len, 1, 0
    p_first = first_tail // block
    p_last = last // block
    return head_len, p_first, p_last - p_first + 1


def choose_block(offset: int, length: int) -> int:
    """Block size B minimising the modelled cost per step; 0 means an all-direct sum.

    Parameters
    ----------
    offset : int
        First lag of the kernel (samples, >= 1).
    length : int
        Number of kernel taps.
    """
    best, best_cost = 0, _NS_PER_TAP * length
    for block, ns_block in _NS_BLOCK.items():
        head_len, _, n_part = _layout(offset, length, block)
        cost = _NS_PER_TAP * head_len
        if n_part:
            cost += (_NS_PER_CMAC * n_part * (block + 1) + ns_block) / block
        if cost < best_cost:
            best, best_cost = block, cost
    return best


@dataclass
class ConvBank:
    """Static tables and mutable state of a set of convolvers (see the module docstring)."""

    ci: np.ndarray  # int64 [n_conv, N_COLS]
    head: np.ndarray  # float64
    parts: np.ndarray  # float64 [2, ...]: real and imaginary rows of the partition spectra
    fdl: np.ndarray  # float64 [2, ...] (state): segment spectra, real and imaginary rows
    outbuf: np.ndarray  # float64 (state)
    hsum: np.ndarray  # float64 [n_conv * LANES] (state): far head sums of the head block
    hist: np.ndarray  # float64 [n_ch * 2*NH] (state): channel ch at ch*2*NH .. (ch+1)*2*NH
    nh: int  # ring length NH (samples, a power of 2) of every channel history

    def channel(self, ch: int) -> np.ndarray:
        """View of the double-written ring of channel ch (length 2*NH)."""
        return self.hist[ch * 2 * self.nh:(ch + 1) * 2 * self.nh]


def build_bank(specs: list[tuple[int, int, np.ndarray]], n_ch: int,
               block_override: int | None = None) -> ConvBank:
    """Build the convolver tables.

    Parameters
    ----------
    specs : list of (channel, offset, kernel)
        One entry per convolver: the input channel, the first lag o >= 1 (samples) and the
        kernel taps (``kernel[i]`` is the tap at lag o + i).
    n_ch : int
        Number of departure channels.
    block_override : int, optional
        Force this block size for every convolver (0 = all direct); tests use it.
    """
    rows, nears, heads, parts = [], [], [], []
    head_pos = LANES * len(specs)  # `head`: the near taps of every convolver, then the heads
    part_pos = fdl_pos = out_pos = 0
    need = 16
    for ch, offset, kernel in specs:
        kernel = np.ascontiguousarray(kernel, dtype=np.float64)
        offset = int(offset)
        if offset < 1:
            raise ValueError(f"convolver offset = {offset} must be >= 1 (no delay-free loop)")
        block = choose_block(offset, kernel.size) if block_override is None else block_override
        if block == 0:
            block = 1 << int(np.ceil(np.log2(offset + kernel.size)))  # head covers everything
        head_len, p_first, n_part = _layout(offset, kernel.size, block)
        if n_part and (block & (block - 1) or not MIN_HALF <= block <= MAX_HALF):
            raise ValueError(f"FFT block size = {block} must be a power of 2 in "
                             f"[{MIN_HALF}, {MAX_HALF}] (bowsim_core.model.rfft)")
        lmax = offset + head_len - 1
        n_near = max(0, min(head_len, LANES - offset))
        # reversed head: head[j] is the tap at lag lmax - j
        heads.append(kernel[:head_len][::-1].copy())
        near = np.zeros(LANES)  # near[k]: the tap at lag LANES - k
        if n_near:
            near[LANES - offset - n_near + 1:LANES - offset + 1] = kernel[:n_near][::-1]
        nears.append(near)
        spectra = []
        for j in range(n_part):
            p = p_first + j
            seg = np.zeros(2 * block)
            lo, hi = p * block, (p + 1) * block
            k_lo, k_hi = max(lo, offset) - offset, min(hi, offset + kernel.size) - offset
            seg[k_lo + offset - lo:k_hi + offset - lo] = kernel[k_lo:k_hi]
            spectra.append(np.fft.rfft(seg))
        fdl_size = p_first + n_part - 1 if n_part else 0
        parts.extend(spectra)
        rows.append([ch, offset, block, head_pos, head_len, part_pos, n_part, p_first,
                     fdl_pos, fdl_size, out_pos, head_len - n_near, LANES * len(rows)])
        head_pos += head_len
        part_pos += n_part * (block + 1)
        fdl_pos += fdl_size * (block + 1)
        out_pos += block
        need = max(need, lmax + LANES, (fdl_size + 2) * block if n_part else 0)
    nh = 1 << int(np.ceil(np.log2(need)))
    allp = np.concatenate(parts) if parts else None
    return ConvBank(
        ci=np.array(rows, dtype=np.int64).reshape(-1, N_COLS),
        head=np.concatenate(nears + heads) if heads else np.zeros(0),
        parts=np.stack([allp.real, allp.imag]) if parts else np.zeros((2, 0)),
        fdl=np.zeros((2, fdl_pos)),
        outbuf=np.zeros(out_pos),
        hsum=np.zeros(len(rows) * LANES),
        hist=np.zeros(n_ch * 2 * nh),
        nh=nh,
    )


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _push(hist, nh, ch, n, value):
    """Store departure ``value`` of channel ``ch`` at step n in the double-written ring."""
    k = 2 * nh * ch + (n & (nh - 1))
    hist[k] = value
    hist[k + nh] = value


@numba.njit(cache=True, fastmath=config.FASTMATH)
def _segment_spectrum(ci, fdl, hist, nh, c, m, z):
    """FDL entry S_m = rfft(d[(m-1)B .. (m+1)B)) of convolver c (stored as re/im rows)."""
    ch, block = ci[c, C_CH], ci[c, C_BLOCK]
    start = 2 * nh * ch + (((m - 1) * block) & (nh - 1))
    slot = ci[c, C_FDL_START] + (m % ci[c, C_FDL_SIZE]) * (block + 1)
    rfft_rows(hist, start, block, z, fdl, slot)


@numba.njit(cache=True, fastmath=config.FASTMATH)
def _block_update(ci, parts, fdl, outbuf, hist, nh, c, n, z, acc):
    """At a block start n (n % B == 0): push S_{m0-1}, then the tail output of block m0.

    ``z`` (2, >= B) and ``acc`` (2, >= B + 1) are scratch arrays.
    """
    block = ci[c, C_BLOCK]
    n_part = ci[c, C_N_PART]
    m0 = n // block
    nb = block + 1
    _segment_spectrum(ci, fdl, hist, nh, c, m0 - 1, z)
    size = ci[c, C_FDL_SIZE]
    for k in range(nb):
        acc[0, k] = 0.0
        acc[1, k] = 0.0
    p_first, ps, fs = ci[c, C_P_FIRST], ci[c, C_PART_START], ci[c, C_FDL_START]
    for j in range(n_part):
        # split real/imaginary rows, indices masked non-negative: the multiply-accumulate
        # vectorises (`bowsim_core.model.config.NON_NEGATIVE`)
        so = (fs + ((m0 - p_first - j) % size) * nb) & NON_NEGATIVE
        ho = (ps + j * nb) & NON_NEGATIVE
        for k in range(nb):
            sr, si = fdl[0, so + k], fdl[1, so + k]
            hr, hi = parts[0, ho + k], parts[1, ho + k]
            acc[0, k] += sr * hr - si * hi
            acc[1, k] += sr * hi + si * hr
    # the block's outputs are the second half of the inverse (overlap-save)
    irfft_rows(acc, block, z, outbuf, ci[c, C_OUT_START], block // 2)


@numba.njit(cache=True, fastmath=config.FASTMATH)
def _prime(ci, fdl, hist, nh):
    """Fill every FDL from the histories for t < 0 (after a reset), so step 0 is a block start."""
    for c in range(ci.shape[0]):
        if ci[c, C_N_PART] == 0:
            continue
        z = np.empty((2, ci[c, C_BLOCK]))
        for p in range(2, ci[c, C_FDL_SIZE] + 1):
            _segment_spectrum(ci, fdl, hist, nh, c, -p, z)


@numba.njit(cache=True, fastmath=config.FASTMATH)
def _min_block(ci):
    """Smallest block size among the convolvers with FFT partitions (0 if none)."""
    b = 0
    for c in range(ci.shape[0]):
        if ci[c, C_N_PART] > 0 and (b == 0 or ci[c, C_BLOCK] < b):
            b = ci[c, C_BLOCK]
    return b


@numba.njit(cache=True, fastmath=config.FASTMATH)
def _block_updates(ci, parts, fdl, outbuf, hist, nh, n):
    """Run the block update of every convolver whose block starts at step n.

    Call it at the top of step n (before any `_arrival`) whenever n is a multiple of
    `_min_block`. It is kept out of line on purpose: a call into the FFT code inside the
    per-step loop body would stop LLVM from vectorising the direct sums.
    """
    b_max = 0
    for c in range(ci.shape[0]):  # the largest block with partitions (a direct-only
        if ci[c, C_N_PART] > 0:  # convolver's C_BLOCK spans its whole kernel)
            b_max = max(b_max, ci[c, C_BLOCK])
    z = np.empty((2, b_max))  # the FFTs' scratch and the spectra's sum, shared by the
    acc = np.empty((2, b_max + 1))  # convolvers: two allocations a call, not two a convolver
    for c in range(ci.shape[0]):
        if ci[c, C_N_PART] > 0 and (n & (ci[c, C_BLOCK] - 1)) == 0:
            _block_update(ci, parts, fdl, outbuf, hist, nh, c, n, z, acc)


@numba.njit(cache=True, fastmath=config.FASTMATH)
def _head_blocks(hb, n):
    """Far head sums of steps n .. n+LANES-1 of every convolver (n % LANES == 0).

    Call it at the top of step n, before any `_arrival`. The far lags (>= LANES) of those
    steps only read departures up to n - 1, so one `head_pass` per convolver computes them.
    ``hb`` is the tuple (ci, head, hsum, hist, nh).
    """
    ci, head, hsum, hist, nh = hb
    for c in range(ci.shape[0]):
        far = ci[c, C_FAR]
        lmax = ci[c, C_OFFSET] + ci[c, C_HEAD_LEN] - 1
        xs = 2 * nh * ci[c, C_CH] + ((n - lmax) & (nh - 1))
        head_pass(head, ci[c, C_HEAD_START], hist, xs, far, hsum, c * LANES)


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _arrival(ci, head, outbuf, hsum, hist, nh, c, n):
    """Output of convolver c at step n (after `_block_updates` and `_head_blocks` ran for it).

    The block output, the far head sum, and the near head taps (lags o .. LANES-1, whose
    departures are up to LANES-1 steps newer than the head block's start) as one 8-tap
    `near_sum` over the departures n-LANES .. n-1 (the taps outside o .. LANES-1 are zero).
    Straight-line code on purpose: no array slices (reference-count traffic) and no branches
    (either made the direct sums 10-20x slower once inlined into the step loop). A convolver
    without FFT partitions reads its all-zero block output.
    """
    y = outbuf[ci[c, C_OUT_START] + (n & (ci[c, C_BLOCK] - 1))]
    far = hsum[c * LANES + (n & (LANES - 1))]
    xs = 2 * nh * ci[c, C_CH] + ((n - LANES) & (nh - 1))
    return y + far + near_sum(head, ci[c, C_NEAR_TAPS], hist, xs)
