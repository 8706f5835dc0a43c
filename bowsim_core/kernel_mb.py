"""The per-step loop of the base model with a moving bow (spec §4.5 recommended method, §10).

Used only when beta varies within a run (`bowsim_core.moving`); fixed-beta runs keep the
reflection-function loop of `bowsim_core.kernel`.

Each wave type has one bidirectional delay line from bridge to nut, stored as time rings:

* ``rail[0]`` / ``rail[1]``: X waves travelling toward the (virtual) bridge / nut end,
  indexed by the step at which they arrive there; ``rail[2]``: torsion toward the nut.
  The bow *writes* its departures into them at the fractional arrival time n + D
  (D = the line delay from the bow to that end, in samples) with the band-limited kernel
  (`_splat`, the transpose of `_read`); a slot is consumed and cleared when its step comes.
* ``uh[s]``: the end-filter inputs (double-written rings): the wave leaving the bridge
  junction (s = 0: e for the modal bridge, the arriving wave for the rigid one), the wave
  arriving at the nut (s = 1) and the torsional wave arriving at the nut (s = 2).
* ``fo[s]``: the end-filter outputs, i.e. the waves leaving each end toward the bow, indexed
  by step; the bow *reads* its arrivals at n - D with `_read`.
* ``thist``: row 0 the torsional departures toward the bridge, row 1 the X departures d_B
  (kept for the switch back to the X bridge line, `bowsim_core.moving`). The torsional
  bridge-side segment is 2.3-29 samples long, often shorter than the 8-tap kernel's reach, so
  it is the §4.3.4 pure (here fractional) delay: b_B[n] = -t_B(n - 2 D_tB), read directly
  with the 8-tap kernel when 2 D_tB >= 5 and with a centred 4-tap Lagrange interpolator
  (`_read_short`) below; its loss and low-pass sit in the nut-end filter, which carries the
  whole line's constant-Q loss.

X bridge side, two structures (``gp[G_LUMP]``, switched at control rate by
`bowsim_core.moving`): the delay line above, while every line delay is >= 4 samples; or, at
small beta, *lumped*: no line, the wave d_B leaving the bow reaches the bridge junction in the
same step (§4.3.5) and the whole bridge-side round trip is the §4.3.4 pure delay, here
fractional: a_B[n] = sigma_B u(n - 2 D_XB) read from the end-filter input ring (sigma_B = -1
rigid, +1 for the modal bridge's e), with its loss in the nut-end filter; the bridge-end
filter is then idle.

End filters (spec §4.3.5 lumping): the segment reflection functions with the part of their
delay that the lines carry removed (`bowsim_core.moving.end_filter`), applied by direct
sums. They are redesigned at control rate and each output cross-fades from the old to the new
filter over one control period (``fk[s, 0]`` old, ``fk[s, 1]`` new).

Timing: with every line delay D >= 4 samples (half the kernel), a read at n - D only touches
outputs up to step n (computed one step ahead), and a write at n + D only touches steps > n.
The bridge junction runs on the wave arriving at the virtual bridge at step n; the bridge
signals therefore lead physical time by the delay kept in the bridge-end filter
(`bowsim_core.moving` docstring).
"""

from __future__ import annotations

import math

import numba

from bowsim_core import config
from bowsim_core.kernel import (
    F_FORWARD_SLIP,
    F_MODAL,
    F_TORSION,
    I_STATE,
    P_G00,
    P_M00,
    P_Z0,
    S_F,
    S_PROBE_X,
    S_VB,
    S_VPRED,
    X_ROWS,
    _body_1d,
    _carry_out,
    _departures,
    _one_pole,
    _record_x,
    _scalars,
    _x_contact,
)

# --- geometry parameters gp (samples) --------------------------------------------------------
G_LX = 0  # one-way X delay of the whole string, L f_s / c0
G_LT = 1  # one-way torsional delay, L f_s / c_t
G_HXF = 2  # one-way delay kept in the X nut-end filter
G_KAPPA = 3  # fraction of the X bridge-side delay carried by the line
G_HXB_MIN = 4  # one-way delay kept in the X bridge-end filter at beta = 0
G_HTF = 5  # one-way delay kept in the torsional nut-end filter
G_LUMP = 6  # 1.0: the X bridge side is lumped (a §4.3.4 fractional pure delay, no line)
G_PROBE = 7  # the probe's distance from the bridge, x_p f_s / c0
N_GP = 8

# --- end-filter slots -------------------------------------------------------------------------
E_XB, E_XN, E_TN = 0, 1, 2
N_ENDS = 3

# --- junction modes of `_lines` ---------------------------------------------------------------
J_RIGID, J_MODAL, J_PASSIVE = 0, 1, 2  # J_PASSIVE: modal bridge at rest, e = -i (§11 history)


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def line_delays(beta, gp):
    """Line delays (samples) from the bow at ``beta``: (D_XB, D_XF, 2 D_TB, D_TF).

    D_XB and D_XF are the X line delays to the virtual bridge and nut ends (the physical
    delays minus what the end filters keep, see ``bowsim_core.moving``; D_XB = 0 with the
    bridge side lumped), 2 D_TB the whole torsional bridge-side round trip, D_TF the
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
    """Where the band-limited kernel sits at the fractional step p: (first step, phase row j
    of ``tab``, fraction toward row j + 1)."""
    fl = math.floor(p)
    nph = tab.shape[0] - 1
    x = (p - fl) * nph
    j = min(int(x), nph - 1)
    return int(fl) - 3, j, x - j


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _read(ring, row, mask, p, tab):
    """Band-limited value of ``ring[row]`` (indexed by step) at the fractional step p."""
    i0, j, fr = _phase(p, tab)
    acc = 0.0
    for t in range(tab.shape[1]):
        w = tab[j, t] + fr * (tab[j + 1, t] - tab[j, t])
        acc += w * ring[row, (i0 + t) & mask]
    return acc


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _read_short(ring, row, mask, p, n):
    """Value of ``ring[row]`` at the fractional step p <= n - 2 from steps <= n - 1 only: the
    cubic Lagrange interpolator on the four steps around p (centred for p <= n - 2)."""
    i0 = min(math.floor(p) - 1, n - 4)
    x = p - i0
    return (-(x - 1.0) * (x - 2.0) * (x - 3.0) / 6.0 * ring[row, i0 & mask]
            + x * (x - 2.0) * (x - 3.0) / 2.0 * ring[row, (i0 + 1) & mask]
            - x * (x - 1.0) * (x - 3.0) / 2.0 * ring[row, (i0 + 2) & mask]
            + x * (x - 1.0) * (x - 2.0) / 6.0 * ring[row, (i0 + 3) & mask])


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _splat(ring, row, mask, p, value, tab):
    """Add ``value`` to ``ring[row]`` at the fractional step p (the transpose of `_read`)."""
    i0, j, fr = _phase(p, tab)
    for t in range(tab.shape[1]):
        w = tab[j, t] + fr * (tab[j + 1, t] - tab[j, t])
        ring[row, (i0 + t) & mask] += w * value


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _fir(fk, fi, s, which, uh, nu, k):
    """Output at step k of end filter ``fk[s, which]`` (reversed taps) on the ring uh[s]."""
    off = fi[s, which, 0]
    ln = fi[s, which, 1]
    start = (k - off - ln + 1) & (nu - 1)
    acc = 0.0
    for j in range(ln):
        acc += fk[s, which, j] * uh[s, start + j]
    return acc


@numba.njit(cache=True, fastmath=config.FASTMATH)
def _lines(n, beta, d_B, d_F, t_B, t_F, torsion, jmode, rail, uh, fo, thist, fk, fi, fade,
           gp, tab, body, pv, v_pred):
    """Write the bow's departures at step n, run both ends, compute the end outputs at n+1.

    Returns (F_br,X, V_B,X, V_pred for the next step).
    """
    mask = rail.shape[1] - 1
    nu = uh.shape[1] // 2
    lumped = gp[G_LUMP] != 0.0
    dxb, dxf, _, dtf = line_delays(beta, gp)
    if not lumped:
        _splat(rail, 0, mask, n + dxb, d_B, tab)
    _splat(rail, 1, mask, n + dxf, d_F, tab)
    nt = n & (thist.shape[1] - 1)
    thist[1, nt] = d_B
    if torsion:
        _splat(rail, 2, mask, n + dtf, t_F, tab)
        thist[0, nt] = t_B
    # bridge junction on the wave arriving at the virtual bridge (§6.2)
    k = n & mask
    i_x = d_B if lumped else rail[0, k]
    rail[0, k] = 0.0
    if jmode == J_MODAL:
        qr, qi, Er, Ei, gr, gi = body[0], body[1], body[2], body[3], body[4], body[5]
        F_x, V_x, v_pred = _body_1d(qr, qi, Er, Ei, gr, gi, pv[P_M00], pv[P_G00], i_x, v_pred)
        u = V_x - i_x
    elif jmode == J_PASSIVE:
        F_x, V_x, u = 2.0 * pv[P_Z0] * i_x, 0.0, -i_x
    else:
        F_x, V_x, u = 2.0 * pv[P_Z0] * i_x, 0.0, i_x  # rigid: sigma = -1 is in the filter
    m = n & (nu - 1)
    uh[E_XB, m] = u
    uh[E_XB, m + nu] = u
    uh[E_XN, m] = rail[1, k]
    uh[E_XN, m + nu] = rail[1, k]
    rail[1, k] = 0.0
    if torsion:
        uh[E_TN, m] = rail[2, k]
        uh[E_TN, m + nu] = rail[2, k]
        rail[2, k] = 0.0
    # end-filter outputs at step n + 1, cross-faded over the control period (§4.5)
    k1 = n + 1
    n_end = N_ENDS if torsion else 2
    for s in range(1 if lumped else 0, n_end):
        w = 1.0
        if fade[s, 0] != 0:
            w = min(1.0, (k1 - fade[s, 1]) / fade[s, 2])
        y = _fir(fk, fi, s, 1, uh, nu, k1)
        if w < 1.0:
            y0 = _fir(fk, fi, s, 0, uh, nu, k1)
            y = y0 + w * (y - y0)
        fo[s, k1 & mask] = y
    return F_x, V_x, v_pred


@numba.njit(cache=True, fastmath=config.FASTMATH)
def _preroll(n0, beta, d_B, d_F, t_B, t_F, torsion, passive, rail, uh, fo, thist, fk, fi, fade,
             gp, tab, body, pv):
    """Lay down the line state from prescribed departures at steps n0 .. n0 + d_B.size - 1.

    The bridge is passive: rigid, or (``passive``) the modal bridge at rest with e = -i, as
    in §11.
    """
    jmode = J_PASSIVE if passive else J_RIGID
    for i in range(d_B.size):
        _lines(n0 + i, beta, d_B[i], d_F[i], t_B[i], t_F[i], torsion, jmode, rail, uh, fo,
               thist, fk, fi, fade, gp, tab, body, pv, 0.0)


# nogil: a per-block entry point, run on a worker thread by the fast-mode ROS node
@numba.njit(cache=True, fastmath=config.FASTMATH, nogil=True)
def _kernel_mb(n0, v_b, F_nom, beta, f_drive, rail, uh, fo, thist, fk, fi, fade, gp, tab,
               pv, flags, cs, istate, body, out, state_out, i_out):
    """Advance the moving-bow model by ``v_b.size`` steps from global step n0 (spec §10).

    Parameters are those of `bowsim_core.kernel._kernel`, plus ``beta`` (the smoothed bow
    position per step), the line state (module docstring), the end filters ``fk`` (float64
    [3, 2, max_len], reversed taps; old and new) with ``fi`` (int64 [3, 2, 2]: offset,
    length), ``fade`` (int64 [3, 3]: per end, fading flag, step at which the fade starts and
    its length),
    ``gp`` (geometry, ``G_*``) and the fractional-delay table ``tab`` (phases + 1, taps).
    Step i is written to column ``i_out + i`` of ``out`` and ``state_out``. The probe
    velocity is read off the X nut-side line at physical time (`bowsim_core.moving`), or is
    the bow-point velocity v_tr where the probe is not on that line, clear of the bow.
    """
    (_, Zc, mu_s, mu_d, v0, h, alpha, inv2Z0, inv2Zt, inv2Zc,
     inv2Zeff) = _scalars(pv)
    torsion = flags[F_TORSION] != 0
    jmode = J_MODAL if flags[F_MODAL] != 0 else J_RIGID
    forward_slip = flags[F_FORWARD_SLIP] != 0
    vb_s, F_s, y_probe, v_pred = cs[S_VB], cs[S_F], cs[S_PROBE_X], cs[S_VPRED]
    prev = istate[I_STATE]
    mask = rail.shape[1] - 1
    tmask = thist.shape[1] - 1
    lumped = gp[G_LUMP] != 0.0  # changes only between calls (control rate)
    sigma_B = -1.0 if jmode == J_RIGID else 1.0  # lumped X bridge side (§4.3.4)
    sinc_min = config.MOVING_MIN_LINE_DELAY + 1.0  # 2 D_TB at which the 8-tap read fits
    umask = uh.shape[1] // 2 - 1
    probe_gap = config.MOVING_PROBE_MIN_GAP
    for i in range(v_b.size):
        n = n0 + i
        bt = beta[i]
        # 1. controls (one-pole smoothing, §4.5)
        vb_s = _one_pole(vb_s, v_b[i], alpha)
        F_s = _one_pole(F_s, F_nom[i], alpha)
        # 2. arrivals at the bow, read at the fractional positions (§4.5)
        dxb, dxf, dtb2, dtf = line_delays(bt, gp)
        if lumped:
            a_B = sigma_B * _read(uh, E_XB, umask, n - 2.0 * bt * gp[G_LX], tab)
        else:
            a_B = _read(fo, E_XB, mask, n - dxb, tab)
        a_F = _read(fo, E_XN, mask, n - dxf, tab)
        b_B = 0.0
        b_F = 0.0
        if torsion:
            if dtb2 >= sinc_min:
                b_B = -_read(thist, 0, tmask, n - dtb2, tab)
            else:
                b_B = -_read_short(thist, 0, tmask, n - dtb2, n)
            b_F = _read(fo, E_TN, mask, n - dtf, tab)
        # probe velocity at x_p, physical time, where x_p lies on the X nut-side line clear
        # of the bow's writes: the wave toward the nut that will arrive at the virtual nut
        # end d_p later, plus the wave that left it d_p ago
        d_p = gp[G_LX] - gp[G_HXF] - gp[G_PROBE]
        on_line = (gp[G_PROBE] - bt * gp[G_LX] >= probe_gap
                   and d_p >= config.MOVING_MIN_LINE_DELAY)
        if on_line:
            v_p = _read(rail, 1, mask, n + d_p, tab) + _read(fo, E_XN, mask, n - d_p, tab)
        # 4. X friction on the load line (L1)
        v_h = a_B + a_F + b_B + b_F
        f, s, st = _x_contact(v_h - vb_s, max(0.0, F_s), prev, f_drive[i], Zc, inv2Zc, mu_s,
                              mu_d, v0, forward_slip)
        prev = st
        # 5. departures, written into the lines; 6. both ends
        d_B, d_F, t_B, t_F = _departures(a_B, a_F, b_B, b_F, f, inv2Z0, inv2Zt)
        F_x, V_x, v_pred = _lines(n, bt, d_B, d_F, t_B, t_F, torsion, jmode, rail, uh, fo,
                                  thist, fk, fi, fade, gp, tab, body, pv, v_pred)
        v_tr = a_B + a_F + f * inv2Z0
        if not on_line:
            v_p = v_tr
        y_probe += h * v_p
        # 8. record (§12)
        c = i_out + i
        w = (b_B + b_F + f * inv2Zt) if torsion else 0.0
        _record_x(out, c, X_ROWS, v_tr, w, y_probe, v_p, F_x, V_x, f, s, v_h + f * inv2Zeff,
                  F_s, vb_s)
        state_out[c] = st
    _carry_out(cs, istate, vb_s, F_s, y_probe, S_VPRED, v_pred, prev)


@numba.njit(cache=True, fastmath=config.FASTMATH)
def _smooth(x, s0, alpha, out):
    """One-pole smoothing out[i] = s += alpha (x[i] - s) from s = s0; returns the last s."""
    s = s0
    for i in range(x.size):
        s = _one_pole(s, x[i], alpha)
        out[i] = s
    return s
