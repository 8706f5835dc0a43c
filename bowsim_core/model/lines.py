"""The moving bow's delay lines (spec §4.5 recommended method): per-step stages of the loop.

Design notes: docs/modules.md (`bowsim_core/model/lines.py`).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from bowsim_core import jit_cache
from bowsim_core.model import config
from bowsim_core.model.headpass import LANES
from bowsim_core.model.probe import _fir_lanes

jit_cache.configure()  # before the first cached kernel

# --- geometry parameters gp (samples) --------------------------------------------------------
G_LX = 0  # one-way X delay of the whole string, L f_s / c0
G_LT = 1  # one-way torsional delay, L f_s / c_t
G_HXF = 2  # one-way delay kept in the X nut-end filter
G_KAPPA = 3  # fraction of the X bridge-side delay carried by the line
G_HXB_MIN = 4  # one-way delay kept in the X bridge-end filter at beta = 0
G_HTF = 5  # one-way delay kept in the torsional nut-end filter
G_LUMP = 6  # 1.0: the string's bridge side is lumped (a §4.3.4 fractional pure delay, no line)
G_PROBE = 7  # the probe's distance from the bridge, x_p f_s / c0
G_BMIN = 8  # the moving path's beta range [beta_min, beta_max)
G_BMAX = 9
G_BLINE = 10  # least beta of the bridge-side line (`bowsim_core.model.moving.line_beta`)
G_SWITCHES = 11  # structure switches so far (a count)
G_DONE_X = 12  # the string's nut-end outputs exist for the steps before this one
G_DONE_T = 13  # the torsional ones likewise
N_GP = 14

# --- line rows (rail, uh, fo) and departure-history rows (thist) ------------------------------
L_XB, L_XN, L_TN, L_YB, L_YN = range(5)
N_LROWS = 5
TH_T, TH_XB, TH_YB = range(3)
N_TH = 3

# --- the band-limited fractional-delay kernel (`bowsim_core.model.moving.frac_delay_table`)
TAPS = config.FRAC_DELAY_TAPS
PHASES = config.FRAC_DELAY_PHASES

# --- end-filter design slots ------------------------------------------------------------------
E_XB, E_XN, E_TN = 0, 1, 2
N_ENDS = 3

# --- design tables: the bridge end (line), the string's nut end with the line and lumped, the
# torsional nut end ---------------------------------------------------------------------------
T_XB, T_XN, T_XNL, T_TN = range(4)
N_TABLES = 4


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def line_delays(beta, gp):
    """Line delays (samples) from the bow at ``beta``: (D_XB, D_XF, 2 D_TB, D_TF).

    D_XB and D_XF are the string's line delays to the virtual bridge and nut ends (the
    physical delays minus what the end filters keep, see ``bowsim_core.model.moving``; D_XB = 0 with
    the bridge side lumped), 2 D_TB the whole torsional bridge-side round trip, D_TF the
    torsional line delay to the nut end.
    """
    d_b = beta * gp[G_LX]
    d_xb = 0.0
    if gp[G_LUMP] == 0.0:
        d_xb = d_b - gp[G_HXB_MIN] - (1.0 - gp[G_KAPPA]) * d_b
    return (d_xb, (1.0 - beta) * gp[G_LX] - gp[G_HXF], 2.0 * beta * gp[G_LT],
            (1.0 - beta) * gp[G_LT] - gp[G_HTF])


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _phase(p, tab):
    """Return where the band-limited kernel sits at the fractional step p.

    The result is (first step, phase row j of ``tab``, fraction toward row j + 1).
    """
    fl = math.floor(p)
    x = (p - fl) * PHASES
    j = min(int(x), PHASES - 1)
    return int(fl) - (TAPS // 2 - 1), j, x - j


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _read(ring, base, mask, p, tab):
    """Return the band-limited value at the fractional step p of the ring at ``ring[base:]``.

    The ring has length mask + 1 and is indexed by step.
    """
    i0, j, fr = _phase(p, tab)
    acc = 0.0
    for t in range(TAPS):  # a constant trip count: the loop unrolls
        w = tab[j, t] + fr * (tab[j + 1, t] - tab[j, t])
        acc += w * ring[base + ((i0 + t) & mask)]
    return acc


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _read_short(ring, base, mask, p, n):
    """Return the value of the ring at ``ring[base:]`` at the fractional step p <= n - 2.

    It uses steps <= n - 1 only: the cubic Lagrange interpolator on the four steps around p
    (centred for p <= n - 2).
    """
    i0 = min(math.floor(p) - 1, n - 4)
    x = p - i0
    return (-(x - 1.0) * (x - 2.0) * (x - 3.0) / 6.0 * ring[base + (i0 & mask)]
            + x * (x - 2.0) * (x - 3.0) / 2.0 * ring[base + ((i0 + 1) & mask)]
            - x * (x - 1.0) * (x - 3.0) / 2.0 * ring[base + ((i0 + 2) & mask)]
            + x * (x - 1.0) * (x - 2.0) / 6.0 * ring[base + ((i0 + 3) & mask)])


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _splat(ring, base, mask, p, value, tab):
    """Add ``value`` to the ring at ``ring[base:]`` at the fractional step p.

    This is the transpose of `_read`.
    """
    i0, j, fr = _phase(p, tab)
    for t in range(TAPS):
        w = tab[j, t] + fr * (tab[j + 1, t] - tab[j, t])
        ring[base + ((i0 + t) & mask)] += w * value


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def string_arrivals(fo, uh, tab, gp, row_b, row_n, n, beta, dxb, dxf, lumped, sigma_B):
    """Read (a_B, a_F) of one string polarisation at step n off its lines.

    Both are read at the bow's fractional positions; with the bridge side lumped, a_B is its
    §4.3.4 fractional pure delay of the bridge-output history, sign ``sigma_B``.

    The per-step stages take the `bowsim_core.model.kernel.Lines` arrays they use, not the
    bundle: with numba's reference counting on (`preroll`), a field taken from a bundle in
    an inlined stage costs an atomic pair per step.
    """
    nr = fo.size // N_LROWS
    nu = uh.size // (2 * N_LROWS)
    if lumped:
        a_B = sigma_B * _read(uh, row_b * 2 * nu, nu - 1, n - 2.0 * beta * gp[G_LX], tab)
    else:
        a_B = _read(fo, row_b * nr, nr - 1, n - dxb, tab)
    return a_B, _read(fo, row_n * nr, nr - 1, n - dxf, tab)


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def line_velocity(rail, fo, tab, row_n, n, d_p):
    """Return the string velocity at step n on the line ``row_n`` toward the nut.

    The point is d_p samples of travel short of the line's virtual end: the velocity there is the
    wave that will arrive there d_p later plus the wave that left the end d_p ago.
    """
    nr = fo.size // N_LROWS
    return (_read(rail, row_n * nr, nr - 1, n + d_p, tab)
            + _read(fo, row_n * nr, nr - 1, n - d_p, tab))


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _fir(fk, fi, slot, which, uh, row, nu, k):
    """Return the output at step k of end filter ``slot`` on the input ring of line row ``row``.

    ``which``: 0 old, 1 new. Unsigned indices: the tap loop vectorises (signed ones were 4-5x
    slower per tap).
    """
    off = fi[slot, which, 0]
    ln = fi[slot, which, 1]
    kmax = fk.size // (2 * N_ENDS)
    ks = np.uintp((2 * slot + which) * kmax)
    us = np.uintp(2 * nu * row + ((k - off - ln + 1) & (nu - 1)))
    acc = 0.0
    for j in range(np.uintp(ln)):
        acc += fk[ks + j] * uh[us + j]
    return acc


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _write(rail, thist, gp, tab, n, delays, d_B, d_F, d_BY, d_FY, t_B, t_F, torsion, dual):
    """Write the bow's departures of step n into the lines; return the arriving string waves.

    The departures go in at the bow's `line_delays` ``delays``; the return value is the string
    waves (X, Y) arriving at the bridge junction at step n: the lines' bridge ends, or (lumped)
    this step's departures toward the bridge (§4.3.5).
    """
    nr = rail.size // N_LROWS
    mask = nr - 1
    nt = thist.size // N_TH
    lumped = gp[G_LUMP] != 0.0
    dxb, dxf, _, dtf = delays
    if not lumped:
        _splat(rail, L_XB * nr, mask, n + dxb, d_B, tab)
    _splat(rail, L_XN * nr, mask, n + dxf, d_F, tab)
    kt = n & (nt - 1)
    thist[TH_XB * nt + kt] = d_B
    if torsion:
        _splat(rail, L_TN * nr, mask, n + dtf, t_F, tab)
        thist[TH_T * nt + kt] = t_B
    if dual:
        if not lumped:
            _splat(rail, L_YB * nr, mask, n + dxb, d_BY, tab)
        _splat(rail, L_YN * nr, mask, n + dxf, d_FY, tab)
        thist[TH_YB * nt + kt] = d_BY
    k = n & mask
    i_x = d_B
    i_y = d_BY
    if not lumped:
        i_x = rail[L_XB * nr + k]
        rail[L_XB * nr + k] = 0.0
        if dual:
            i_y = rail[L_YB * nr + k]
            rail[L_YB * nr + k] = 0.0
    return i_x, i_y


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _inputs(rail, uh, n, u_x, u_y, torsion, dual):
    """Store the bridge-end inputs of step n and free the nut-side slots of step n.

    The inputs are ``u_x`` and ``u_y`` (the string waves leaving the bridge junction); the
    nut-side slots' waves are already in the nut-end inputs (`_nut_outputs`).
    """
    nr = rail.size // N_LROWS
    nu = uh.size // (2 * N_LROWS)
    k = n & (nr - 1)
    m = n & (nu - 1)
    uh[2 * nu * L_XB + m] = u_x
    uh[2 * nu * L_XB + m + nu] = u_x
    rail[L_XN * nr + k] = 0.0
    if torsion:
        rail[L_TN * nr + k] = 0.0
    if dual:
        uh[2 * nu * L_YB + m] = u_y
        uh[2 * nu * L_YB + m + nu] = u_y
        rail[L_YN * nr + k] = 0.0


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _fade_weight(fade, slot, m):
    """Weight of the new design of end ``slot`` at step m (1: no fade under way)."""
    if fade[slot, 0] == 0:
        return 1.0
    return min(1.0, (m - fade[slot, 1]) / fade[slot, 2])


@numba.njit(cache=True, fastmath=config.FASTMATH)
def _nut_run(rail, uh, fo, fk, fi, fade, acc, row, slot, m0, ln_out):
    """Compute the outputs of nut end ``slot`` on line ``row`` at steps m0 .. m0 + ln_out - 1.

    The outputs go into ``fo``, after copying the waves arriving at the nut at those steps off
    ``rail`` into the end-filter inputs. Each output is summed by
    `bowsim_core.model.probe._fir_lanes` in a padded block of `LANES`, so its value does not depend
    on the block it is computed in.
    """
    nr = fo.size // N_LROWS
    nu = uh.size // (2 * N_LROWS)
    kmax = fk.size // (2 * N_ENDS)
    nb = config.MOVING_NUT_BLOCK
    for m in range(m0, m0 + ln_out):
        x = rail[row * nr + (m & (nr - 1))]
        uh[2 * nu * row + (m & (nu - 1))] = x
        uh[2 * nu * row + (m & (nu - 1)) + nu] = x
    n_pad = -(-ln_out // LANES) * LANES
    for which in range(0 if _fade_weight(fade, slot, m0) < 1.0 else 1, 2):  # old: if fading
        off = fi[slot, which, 0]
        ln = fi[slot, which, 1]
        ks = (2 * slot + which) * kmax
        us = 2 * nu * row + ((m0 - off - ln + 1) & (nu - 1))  # the window of output m0
        _fir_lanes(fk[ks:ks + ln], uh[us:us + ln + n_pad - 1],
                   acc[which * nb:which * nb + n_pad])
    for i in range(ln_out):
        y = acc[nb + i]
        w = _fade_weight(fade, slot, m0 + i)
        if w < 1.0:
            y = acc[i] + w * (y - acc[i])
        fo[row * nr + ((m0 + i) & (nr - 1))] = y


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _nut_block(n, d, gp, done):
    """Return the number of outputs to compute from step n for a nut end.

    The nut end's outputs stop at ``gp[done]``. The number is 0 if they reach beyond n, else L,
    the largest power of two <= ``config.MOVING_NUT_BLOCK`` with L <= d - 5 (``d`` the line
    delay: the waves of steps < n + d - 4 have arrived, the bow's writes reach no earlier) that
    ends by the next control period.
    """
    if n < gp[done]:
        return 0
    period = config.MOVING_CONTROL_PERIOD
    lim = min(min(float(config.MOVING_NUT_BLOCK), d - 5.0), float(period - n % period))
    ln_out = 1
    while 2 * ln_out <= lim:
        ln_out *= 2
    gp[done] = float(n + ln_out)
    return ln_out


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _outputs(rail, uh, fo, fk, fi, fade, gp, acc, n, delays, torsion, dual):
    """Compute every end's output at step n, after the control-rate update of step n.

    The outputs are cross-faded over the control period (§4.5): the bridge ends from their inputs
    up to n - 1, the nut ends a block at a time (`_nut_block`); ``delays`` are the bow's
    `line_delays` at n.
    """
    nr = fo.size // N_LROWS
    nu = uh.size // (2 * N_LROWS)
    if gp[G_LUMP] == 0.0:
        for row in (L_XB, L_YB):  # the Y rows use the X designs (§7.1)
            if row == L_YB and not dual:
                break
            y = _fir(fk, fi, E_XB, 1, uh, row, nu, n)
            w = _fade_weight(fade, E_XB, n)
            if w < 1.0:
                y0 = _fir(fk, fi, E_XB, 0, uh, row, nu, n)
                y = y0 + w * (y - y0)
            fo[row * nr + (n & (nr - 1))] = y
    ln_out = _nut_block(n, delays[1], gp, G_DONE_X)
    if ln_out:
        _nut_run(rail, uh, fo, fk, fi, fade, acc, L_XN, E_XN, n, ln_out)
        if dual:
            _nut_run(rail, uh, fo, fk, fi, fade, acc, L_YN, E_XN, n, ln_out)
    if torsion:
        ln_out = _nut_block(n, delays[3], gp, G_DONE_T)
        if ln_out:
            _nut_run(rail, uh, fo, fk, fi, fade, acc, L_TN, E_TN, n, ln_out)


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def quantize(slot, beta, gp):
    """Return the design beta of end ``slot`` for the bow at ``beta``.

    It is rounded to the slot's step (``config.MOVING_BETA_QUANTUM*``) and kept inside the moving
    range.
    """
    q = config.MOVING_BETA_QUANTUM if slot == E_XB else config.MOVING_BETA_QUANTUM_NUT
    return min(max(round(beta / q) * q, gp[G_BMIN]), gp[G_BMAX] - q)


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def table_of(slot, lumped):
    """Return the design table of end ``slot`` (``T_*``) for the bridge-side structure."""
    if slot == E_XB:
        return T_XB
    if slot == E_TN:
        return T_TN
    return T_XNL if lumped else T_XN


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def table_cell(t, beta, tgrid):
    """(entry j, weight w of entry j + 1) of design table t at ``beta``."""
    x = (beta - tgrid[t, 0]) / tgrid[t, 1]
    j = min(max(int(math.floor(x)), 0), int(tgrid[t, 2]) - 2)
    return j, x - j


@numba.njit(cache=True, fastmath=config.FASTMATH)
def _install(lines, slot, which, beta):
    """Install in ``fk[slot, which]`` the design of end ``slot`` at ``beta``.

    The design is the linear interpolation (taps, in lag order) of the two table entries around
    it, reversed.
    """
    fk, fi, tk, ti, tgrid = lines.fk, lines.fi, lines.tk, lines.ti, lines.tgrid
    t = table_of(slot, lines.gp[G_LUMP] != 0.0)
    j, w = table_cell(t, beta, tgrid)
    o0, n0_ = ti[t, j, 0], ti[t, j, 1]
    o1, n1_ = ti[t, j + 1, 0], ti[t, j + 1, 1]
    off = min(o0, o1)
    ln = max(o0 + n0_, o1 + n1_) - off
    kmax = fk.size // (2 * N_ENDS)
    base = (2 * slot + which) * kmax
    for m in range(kmax):
        fk[base + m] = 0.0
    for lag in range(off, off + ln):
        v = 0.0
        if o0 <= lag < o0 + n0_:
            v += (1.0 - w) * tk[t, j, lag - o0]
        if o1 <= lag < o1 + n1_:
            v += w * tk[t, j + 1, lag - o1]
        fk[base + off + ln - 1 - lag] = v  # reversed: the last lag first
    fi[slot, which, 0] = off
    fi[slot, which, 1] = ln


@numba.njit(cache=True, fastmath=config.FASTMATH)
def _put(lines, slot, beta):
    """Design end ``slot`` at ``beta`` and install it without a fade."""
    bq = quantize(slot, beta, lines.gp)
    lines.dbeta[slot] = bq
    for which in range(2):
        _install(lines, slot, which, bq)
    lines.fade[slot, 0] = 0


@numba.njit(cache=True, fastmath=config.FASTMATH)
def _switch(n, beta, dual, lines):
    """Change the string's bridge-side structure at step n (`bowsim_core.model.moving`).

    Line -> lumped drops what is still on the bridge-side lines and idles the bridge end; lumped
    -> line lays the last departures into them again (into the steps not yet reached) and
    computes the bridge-end outputs that the first reads at n - D_XB touch.
    """
    rail, fo, thist, gp, tab = lines.rail, lines.fo, lines.thist, lines.gp, lines.tab
    nr = rail.size // N_LROWS
    mask = nr - 1
    nt = thist.size // N_TH
    nu = lines.uh.size // (2 * N_LROWS)
    lumped = gp[G_LUMP] == 0.0  # the new structure
    gp[G_LUMP] = 1.0 if lumped else 0.0
    gp[G_SWITCHES] += 1.0
    n_rows = 2 if dual else 1
    if lumped:
        _put(lines, np.int64(E_XN), beta)  # np.int64: a variable, not one compile per literal
        for r in range(n_rows):
            row = L_XB if r == 0 else L_YB
            for m in range(nr):
                rail[row * nr + m] = 0.0
        lines.dbeta[E_XB] = np.nan
        lines.fade[E_XB, 0] = 0
        return
    for slot in (E_XB, E_XN):
        _put(lines, slot, beta)
    d_xb = line_delays(beta, gp)[0]
    back = int(math.ceil(d_xb)) + 4
    for r in range(n_rows):
        row, th = (L_XB, TH_XB) if r == 0 else (L_YB, TH_YB)
        for m in range(n - back, n):
            i0, j, fr = _phase(m + d_xb, tab)
            for t in range(TAPS):
                if i0 + t >= n:
                    w = tab[j, t] + fr * (tab[j + 1, t] - tab[j, t])
                    rail[row * nr + ((i0 + t) & mask)] += w * thist[th * nt + (m & (nt - 1))]
        for m in range(n - back, n + 1):
            fo[row * nr + (m & mask)] = _fir(lines.fk, lines.fi, E_XB, 1, lines.uh, row, nu,
                                             m)


@numba.njit(cache=True, fastmath=config.FASTMATH)
def _control(n, beta, beta_low, torsion, dual, lines):
    """Run the control-rate update at the period start n.

    ``beta`` is the (delayed, smoothed) bow position at n and ``beta_low`` its lowest value over
    the period: choose the bridge side's structure, then per end finish the last fade and start a
    new one if the bow position, quantised for that end, moved.
    """
    gp, fk, fi, fade, dbeta = lines.gp, lines.fk, lines.fi, lines.fade, lines.dbeta
    lumped = gp[G_LUMP] != 0.0
    edge = gp[G_BLINE] * (1.0 + config.MOVING_LINE_HYSTERESIS * lumped)
    if (beta_low < edge) != lumped:
        _switch(n, beta, dual, lines)
        lumped = not lumped
    kmax = fk.size // (2 * N_ENDS)
    for slot in range(1 if lumped else 0, N_ENDS if torsion else 2):
        if fade[slot, 0] != 0:
            a = 2 * slot * kmax
            for m in range(kmax):
                fk[a + m] = fk[a + kmax + m]
            fi[slot, 0, 0] = fi[slot, 1, 0]
            fi[slot, 0, 1] = fi[slot, 1, 1]
            fade[slot, 0] = 0
        bq = quantize(slot, beta, gp)
        if bq != dbeta[slot]:
            _install(lines, slot, np.int64(1), bq)
            fade[slot, 0] = 1
            fade[slot, 1] = n
            fade[slot, 2] = config.MOVING_CONTROL_PERIOD
            dbeta[slot] = bq


@numba.njit(cache=True, fastmath=config.FASTMATH)
def preroll(n0, beta, d, torsion, dual, passive, lines):
    """Lay down the line state from prescribed departures ``d``.

    ``d`` has rows d_B, d_F, d_B^Y, d_F^Y, t_B, t_F, at steps n0 .. n0 + d.shape[1] - 1.

    The bridge is passive: rigid, or (``passive``) the modal bridge at rest with e = -i, as
    in §11.
    """
    rail, uh, fo, thist, fk, fi, fade, gp, tab, acc = (lines.rail, lines.uh, lines.fo,
                                                       lines.thist, lines.fk, lines.fi,
                                                       lines.fade, lines.gp, lines.tab,
                                                       lines.acc)
    delays = line_delays(beta, gp)
    for i in range(d.shape[1]):
        n = n0 + i
        _outputs(rail, uh, fo, fk, fi, fade, gp, acc, n, delays, torsion, dual)
        i_x, i_y = _write(rail, thist, gp, tab, n, delays, d[0, i], d[1, i], d[2, i], d[3, i],
                          d[4, i], d[5, i], torsion, dual)
        sign = -1.0 if passive else 1.0
        _inputs(rail, uh, n, sign * i_x, sign * i_y, torsion, dual)


@numba.njit(cache=True, fastmath=config.FASTMATH)
def smooth(x, s0, alpha, out):
    """One-pole smoothing out[i] = s += alpha (x[i] - s) from s = s0; returns the last s."""
    s = s0
    for i in range(x.size):
        s = s + alpha * (x[i] - s)
        out[i] = s
    return s
