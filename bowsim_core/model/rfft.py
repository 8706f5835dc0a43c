"""Real FFTs of the partitioned convolution's block updates (spec §4.4), written for numba.

The transforms run on split real/imaginary rows, the layout of the convolver's frequency-domain
delay line (`bowsim_core.model.fftconv`), so a block update needs no complex arrays, and the
kernels call no FFT library: a process that loads them from numba's cache imports none (the
rocket-fft extension they used imported scipy.fft at each process's first kernel call, 0.08 s;
docs/modules.md).

A real transform of size N = 2m packs the even and odd samples into one complex sequence of
length m (z[q] = x[2q] + i x[2q+1]), transforms it by an iterative radix-2 decimation in time
(input in bit-reversed order, the first two stages as one twiddle-free radix-4 pass), and
separates the two halves' spectra with the twiddles W_N^k = exp(-2 pi i k / N):

    X[k] = E[k] + W_N^k O[k],  E[k] = (Z[k] + Z*[m-k]) / 2,  O[k] = -i (Z[k] - Z*[m-k]) / 2.

The inverse runs the same steps backwards on the conjugate. Unnormalised forward, 1/N inverse,
as numpy.fft.rfft / irfft; they agree with numpy to a few ulp (tests/test_rfft.py).
"""

from __future__ import annotations

import numba
import numpy as np

from bowsim_core import jit_cache
from bowsim_core.model import config
from bowsim_core.model.config import NON_NEGATIVE

jit_cache.configure()  # before the first cached kernel

MAX_HALF = 1024  # largest m = N/2 (block size B = m): blocks up to 1024 samples
MIN_HALF = 4  # smallest m: the radix-4 first pass needs four points


def _tables(m_max: int) -> tuple[np.ndarray, np.ndarray]:
    """Return the twiddle table ``TW`` and the bit-reversal table ``REV`` up to m_max.

    ``TW[:, h + j] = exp(-i pi j / h)`` (real, imaginary rows) for h = 1, 2, .., m_max and
    j < h; ``REV[m + q]`` is q < m with its log2 m bits reversed, for every m. Stage h of a
    transform of any size uses ``TW[:, h:2h]``; the size-2m separation uses
    ``TW[:, m:2m]`` = W_{2m}^k.
    """
    tw = np.zeros((2, 2 * m_max))
    rev = np.zeros(2 * m_max, dtype=np.int64)
    h = 1
    while h <= m_max:
        angle = np.pi * np.arange(h) / h
        tw[0, h:2 * h] = np.cos(angle)
        tw[1, h:2 * h] = -np.sin(angle)
        bits = h.bit_length() - 1
        q = np.arange(h)
        r = np.zeros(h, dtype=np.int64)
        for b in range(bits):
            r |= ((q >> b) & 1) << (bits - 1 - b)
        rev[h:2 * h] = r
        h *= 2
    return tw, rev


TW, REV = _tables(MAX_HALF)  # numba freezes them into the compiled code


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def four_points(zr, zi, i0, i1, i2, i3):
    """Stages h = 1 (w = 1) and h = 2 (w = 1, -i) of a DIT, in place, on the points i0 .. i3.

    The first pass of `_dit` (i0 .. i3 = g .. g+3). benchmarks/lockstep_ceiling.py runs it and
    `butterfly` on lane-minor rows.
    """
    a0r = zr[i0] + zr[i1]
    a0i = zi[i0] + zi[i1]
    a1r = zr[i0] - zr[i1]
    a1i = zi[i0] - zi[i1]
    a2r = zr[i2] + zr[i3]
    a2i = zi[i2] + zi[i3]
    a3r = zr[i2] - zr[i3]
    a3i = zi[i2] - zi[i3]
    zr[i0] = a0r + a2r
    zi[i0] = a0i + a2i
    zr[i2] = a0r - a2r
    zi[i2] = a0i - a2i
    zr[i1] = a1r + a3i  # a3 * (-i) = (a3i, -a3r)
    zi[i1] = a1i - a3r
    zr[i3] = a1r - a3i
    zi[i3] = a1i + a3r


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def butterfly(zr, zi, a, b, wr, wi):
    """Radix-2 butterfly in place with twiddle w = wr + i wi: z[a], z[b] <- z[a] +- w z[b]."""
    tr = wr * zr[b] - wi * zi[b]
    ti = wr * zi[b] + wi * zr[b]
    ur = zr[a]
    ui = zi[a]
    zr[b] = ur - tr
    zi[b] = ui - ti
    zr[a] = ur + tr
    zi[a] = ui + ti


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _dit(zr, zi, m):
    """In-place complex FFT (exponent -1) of length m >= 4 of bit-reversed input (zr, zi).

    Every index is masked non-negative (`bowsim_core.model.config.NON_NEGATIVE`), so LLVM
    vectorises the butterflies.
    """
    for g in range(0, m, 4):
        g &= NON_NEGATIVE
        four_points(zr, zi, g, g + 1, g + 2, g + 3)
    h = 4
    while h < m:
        for g in range(0, m, 2 * h):
            for j in range(h):
                t = (h + j) & NON_NEGATIVE
                wr = TW[0, t]
                wi = TW[1, t]
                a = (g + j) & NON_NEGATIVE
                butterfly(zr, zi, a, (a + h) & NON_NEGATIVE, wr, wi)
        h *= 2


@numba.njit(cache=True, fastmath=config.FASTMATH)
def rfft_rows(x, x0, m, z, out, o0):
    """Write the spectrum X[0..m] of the 2m real samples ``x[x0:x0 + 2m]`` into ``out``.

    Real parts go to ``out[0, o0:o0 + m + 1]``, imaginary parts to ``out[1, ...]``; ``z`` is a
    (2, >= m) scratch array. Units are those of x.
    """
    zr = z[0]
    zi = z[1]
    for q in range(m):
        r = REV[m + q] & NON_NEGATIVE
        xq = (x0 + 2 * q) & NON_NEGATIVE
        zr[r] = x[xq]
        zi[r] = x[xq + 1]
    _dit(zr, zi, m)
    out[0, o0] = zr[0] + zi[0]
    out[1, o0] = 0.0
    out[0, o0 + m] = zr[0] - zi[0]
    out[1, o0 + m] = 0.0
    for k in range(1, m):
        mk = (m - k) & NON_NEGATIVE
        ar = zr[k]
        ai = zi[k]
        br = zr[mk]
        bi = -zi[mk]
        er = 0.5 * (ar + br)
        ei = 0.5 * (ai + bi)
        o_r = 0.5 * (ai - bi)  # O = -i (Z[k] - Z*[m-k]) / 2
        o_i = -0.5 * (ar - br)
        wr = TW[0, m + k]
        wi = TW[1, m + k]
        ok = (o0 + k) & NON_NEGATIVE
        out[0, ok] = er + wr * o_r - wi * o_i
        out[1, ok] = ei + wr * o_i + wi * o_r


@numba.njit(cache=True, fastmath=config.FASTMATH)
def irfft_rows(spec, m, z, y, y0, q0):
    """Write samples 2 q0 .. 2m-1 of the real inverse (1/N, N = 2m) of a spectrum into y.

    ``spec[0]``, ``spec[1]`` are the real and imaginary rows of X[0..m]; the samples go to
    ``y[y0:y0 + 2(m - q0)]``; ``z`` is a (2, >= m) scratch array. The convolution needs only
    the second half (q0 = m/2).
    """
    zr = z[0]
    zi = z[1]
    for k in range(m):
        mk = (m - k) & NON_NEGATIVE
        ar = spec[0, k]
        ai = spec[1, k]
        br = spec[0, mk]
        bi = -spec[1, mk]
        er = 0.5 * (ar + br)
        ei = 0.5 * (ai + bi)
        dr = 0.5 * (ar - br)
        di = 0.5 * (ai - bi)
        wr = TW[0, m + k]
        wi = -TW[1, m + k]  # W_N^-k
        o_r = dr * wr - di * wi
        o_i = dr * wi + di * wr
        r = REV[m + k] & NON_NEGATIVE
        zr[r] = er - o_i  # conj(E + i O): the forward transform of the conjugate
        zi[r] = -(ei + o_r)
    _dit(zr, zi, m)
    s = 1.0 / m
    for q in range(q0, m):
        yq = (y0 + 2 * (q - q0)) & NON_NEGATIVE
        y[yq] = zr[q] * s
        y[yq + 1] = -zi[q] * s
