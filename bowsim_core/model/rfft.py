"""Real FFTs of the partitioned convolution's block updates (spec §4.4), written for numba.

The transforms run on split real/imaginary rows, the layout of the convolver's frequency-domain
delay line (`bowsim_core.model.fftconv`), so a block update needs no complex arrays, and the
kernels call no FFT library: a process that loads them from numba's cache imports none (the
rocket-fft extension they used imported scipy.fft at each process's first kernel call, 0.08 s;
docs/modules.md).

A real transform of size N = 2m packs the even and odd samples into one complex sequence of
length m (z[q] = x[2q] + i x[2q+1]), transforms it by an iterative radix-2 decimation in time
(input gathered in bit-reversed order straight into the first two stages, one twiddle-free
radix-4 pass; the later stages two per pass), and separates the two halves' spectra with the
twiddles W_N^k = exp(-2 pi i k / N):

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
def first_pass(p0r, p0i, p1r, p1i, p2r, p2i, p3r, p3i):
    """Stages h = 1 (w = 1) and h = 2 (w = 1, -i) of a DIT on four points p0 .. p3 (re, im).

    Returns the four results as (re, im) x 4. The transforms gather their bit-reversed input
    straight into it; benchmarks/lockstep_ceiling.py runs it on lane-minor rows.
    """
    a0r = p0r + p1r
    a0i = p0i + p1i
    a1r = p0r - p1r
    a1i = p0i - p1i
    a2r = p2r + p3r
    a2i = p2i + p3i
    a3r = p2r - p3r
    a3i = p2i - p3i
    return (a0r + a2r, a0i + a2i,
            a1r + a3i, a1i - a3r,  # a3 * (-i) = (a3i, -a3r)
            a0r - a2r, a0i - a2i,
            a1r - a3i, a1i + a3r)


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _bfly(ar, ai, br, bi, wr, wi):
    """Radix-2 butterfly (a + w b, a - w b) with twiddle w = wr + i wi, as (re, im, re, im)."""
    tr = wr * br - wi * bi
    ti = wr * bi + wi * br
    return ar + tr, ai + ti, ar - tr, ai - ti


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _butterfly(zr, zi, a, b, wr, wi):
    """Radix-2 butterfly in place: z[a], z[b] <- z[a] +- w z[b] (`_bfly`)."""
    zr[a], zi[a], zr[b], zi[b] = _bfly(zr[a], zi[a], zr[b], zi[b], wr, wi)


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _pass_pair(zr, zi, m, h, lanes):
    """Radix-2 stages h and 2h in one pass: each four points h apart stay in registers.

    Point q of lane l is at q * lanes + l (the transforms: one lane).
    """
    hl = h * lanes
    for g in range(0, m, 4 * h):
        for j in range(h):
            t1 = (h + j) & NON_NEGATIVE  # W_2h^j
            t2 = (2 * h + j) & NON_NEGATIVE  # W_4h^j
            t3 = (t2 + h) & NON_NEGATIVE  # W_4h^(j+h)
            for lane in range(lanes):
                i0 = ((g + j) * lanes + lane) & NON_NEGATIVE
                i1 = (i0 + hl) & NON_NEGATIVE
                i2 = (i1 + hl) & NON_NEGATIVE
                i3 = (i2 + hl) & NON_NEGATIVE
                y0r, y0i, y1r, y1i = _bfly(zr[i0], zi[i0], zr[i1], zi[i1], TW[0, t1], TW[1, t1])
                y2r, y2i, y3r, y3i = _bfly(zr[i2], zi[i2], zr[i3], zi[i3], TW[0, t1], TW[1, t1])
                zr[i0], zi[i0], zr[i2], zi[i2] = _bfly(y0r, y0i, y2r, y2i, TW[0, t2], TW[1, t2])
                zr[i1], zi[i1], zr[i3], zi[i3] = _bfly(y1r, y1i, y3r, y3i, TW[0, t3], TW[1, t3])


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def stages(zr, zi, m, lanes):
    """Stages h = 4, 8, .. m/2 of an in-place complex FFT (exponent -1) of length m >= 4.

    After `first_pass` on every four points of the bit-reversed input; point q of lane l at
    q * lanes + l (the transforms call it with one lane; benchmarks/lockstep_ceiling.py with
    lanes side by side). The stages run two per pass (`_pass_pair`), half the passes over the
    data for the same arithmetic. The pairs h = 4, 8 and 16, 32 are compiled for that h: LLVM's
    vector loops take 8 doubles or more per iteration here, so on inner loops of 4 or 16 they
    would never or hardly run, and the loop code around them cost more than the butterflies.
    Every index is masked non-negative (`bowsim_core.model.config.NON_NEGATIVE`), so LLVM
    vectorises the longer stages.
    """
    h = 4
    if m >= 16:
        _pass_pair(zr, zi, m, 4, lanes)
        h = 16
    if m >= 64:
        _pass_pair(zr, zi, m, 16, lanes)
        h = 64
    while 4 * h <= m:
        _pass_pair(zr, zi, m, h, lanes)
        h *= 4
    if h < m:  # an odd number of stages: the last one alone
        for g in range(0, m, 2 * h):
            for j in range(h):
                t = (h + j) & NON_NEGATIVE
                for lane in range(lanes):
                    a = ((g + j) * lanes + lane) & NON_NEGATIVE
                    _butterfly(zr, zi, a, (a + h * lanes) & NON_NEGATIVE, TW[0, t], TW[1, t])


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _store4(zr, zi, g, v):
    """Store the four results of `first_pass` at points g .. g+3."""
    g &= NON_NEGATIVE
    zr[g], zi[g], zr[g + 1], zi[g + 1], zr[g + 2], zi[g + 2], zr[g + 3], zi[g + 3] = v


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _inverse_pack(spec, m, k):
    """Point k of the packed conjugate conj(E[k] + i O[k]) of spectrum rows ``spec`` (N = 2m)."""
    k &= NON_NEGATIVE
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
    return er - o_i, -(ei + o_r)  # the forward transform of the conjugate


@numba.njit(cache=True, fastmath=config.FASTMATH)
def rfft_rows(x, x0, m, z, out, o0):
    """Write the spectrum X[0..m] of the 2m real samples ``x[x0:x0 + 2m]`` into ``out``.

    Real parts go to ``out[0, o0:o0 + m + 1]``, imaginary parts to ``out[1, ...]``; ``z`` is a
    (2, >= m) scratch array. Units are those of x.
    """
    zr = z[0]
    zi = z[1]
    for g in range(0, m, 4):  # z[r] = x[2q] + i x[2q+1] at r = rev(q), i.e. q = rev(r)
        q0 = (x0 + 2 * REV[m + g]) & NON_NEGATIVE
        q1 = (x0 + 2 * REV[m + g + 1]) & NON_NEGATIVE
        q2 = (x0 + 2 * REV[m + g + 2]) & NON_NEGATIVE
        q3 = (x0 + 2 * REV[m + g + 3]) & NON_NEGATIVE
        _store4(zr, zi, g, first_pass(x[q0], x[q0 + 1], x[q1], x[q1 + 1], x[q2], x[q2 + 1],
                                      x[q3], x[q3 + 1]))
    stages(zr, zi, m, 1)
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
    for g in range(0, m, 4):  # the conjugate's pack at bit-reversed points r = rev(k)
        p0r, p0i = _inverse_pack(spec, m, REV[m + g])
        p1r, p1i = _inverse_pack(spec, m, REV[m + g + 1])
        p2r, p2i = _inverse_pack(spec, m, REV[m + g + 2])
        p3r, p3i = _inverse_pack(spec, m, REV[m + g + 3])
        _store4(zr, zi, g, first_pass(p0r, p0i, p1r, p1i, p2r, p2i, p3r, p3i))
    stages(zr, zi, m, 1)
    s = 1.0 / m
    for q in range(q0, m):
        yq = (y0 + 2 * (q - q0)) & NON_NEGATIVE
        y[yq] = zr[q] * s
        y[yq + 1] = -zi[q] * s
