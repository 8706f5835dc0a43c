"""The per-step loop of the bowed-string model (spec §10), one source for every feature set.

`step_loop` (``core2``, ``moving``) returns the numba loop of one *kind*; the two flags are
compile-time constants of a closure, so each kind compiles only its own branches:

* ``core2`` False: the base model (X string, torsion, rigid or modal_1d bridge); True: every
  toggle of §1.1 (Y string and transverse hair, Eq. 7-8; longitudinal hair in the load line,
  Eq. 9'-10'; modal_2d; stick modes at the tip, Eq. 11'), with runtime flags ``F_*``;
* ``moving`` False: fixed beta, every segment a reflection function in the convolver bank
  (`bowsim_core.model.fftconv`); True: the moving bow of §4.5 (X, Y and torsion on delay lines
  with end filters, `bowsim_core.model.lines`). The hair lines and the stick tip lie along the bow,
  so they stay in the bank on both paths.

Design notes: docs/modules.md (`bowsim_core/model/kernel.py`).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numba
import numpy as np

from bowsim_core import jit_cache
from bowsim_core.model import config
from bowsim_core.model.fftconv import _arrival, _block_updates, _head_blocks, _min_block, _push
from bowsim_core.model.friction import solve_contact
from bowsim_core.model.headpass import LANES
from bowsim_core.model.lines import (
    G_HXF,
    G_LUMP,
    G_LX,
    G_PROBE,
    L_TN,
    L_XB,
    L_XN,
    L_YB,
    L_YN,
    N_LROWS,
    N_TH,
    TH_T,
    _control,
    _inputs,
    _outputs,
    _read,
    _read_short,
    _write,
    line_delays,
    line_velocity,
    string_arrivals,
)
from bowsim_core.model.probe import Probe, _probe_fir
from bowsim_core.model.states import FREE

jit_cache.configure()  # before the first cached kernel

# --- bundles --------------------------------------------------------------------------------
LoopInputs = namedtuple("LoopInputs", "F_nom v_b beta f_drive")
"""Per-step controls (float64 [N]): bow speed (m/s), nominal force (N) before smoothing, the
X force at the bow while the contact is free (N; impulse responses of linear tests) and the
bow position beta (smoothed and delayed on the moving path; recorded only on the fixed one)."""
Bank = namedtuple("Bank", "ci head parts fdl outbuf hsum hist nh")
"""The convolver bank's tables and state (`bowsim_core.model.fftconv.ConvBank`)."""
Lines = namedtuple("Lines", "rail uh fo thist fk fi fade gp tab tk ti tgrid dbeta acc")
"""The moving bow's delay lines, end filters, design tables and geometry
(`bowsim_core.model.lines`)."""
Junctions = namedtuple("Junctions", "body body_m tip tip_m")
"""Bridge body and stick-mode tip, each packed by `modal_arrays` (modes, matrices)."""
Scalars = namedtuple("Scalars", "roles pv flags cs istate")
"""Role table, float parameters, switches, carried float and int state."""

# --- channels (departure histories in the bank) ---------------------------------------------
CH_DB = 0  # d_B^X: X wave leaving the bow toward the bridge (m/s)
CH_DF = 1  # d_F^X: toward the nut
CH_E = 2  # e_X: X wave leaving the modal bridge (lumped, §4.3.5)
CH_TB = 3  # t_B: torsional surface-velocity wave toward the bridge
CH_TF = 4  # t_F: toward the nut
N_CH_BASE = 5
CH_DBY = 5  # d_B^Y: Y wave leaving the bow toward the bridge (§7.3)
CH_DFY = 6  # d_F^Y: toward the nut
CH_EY = 7  # e_Y: Y wave leaving the modal bridge
CH_CFR = 8  # c_fr^out: transverse hair wave leaving the contact toward the frog
CH_CTIP = 9  # c_tip^out: toward the tip
CH_UFR = 10  # u_fr^out: longitudinal hair wave leaving the contact toward the frog (§8)
CH_UTIP = 11  # u_tip^out: toward the tip
CH_BT = 12  # u_T^out: transverse wave leaving the stick-mode tip (§9.1)
CH_BL = 13  # u_L^out: longitudinal wave leaving the stick-mode tip
N_CH = 14

# --- convolver roles ------------------------------------------------------------------------
R_XB = 0  # a_B^X = r_B * d_B (rigid) or p_B * e (modal)
R_XF = 1  # a_F^X = r_F * d_F
R_TB = 2  # b_B = r_tB * t_B
R_TF = 3  # b_F = r_tF * t_F
R_YB = 4  # a_B^Y = r_B * d_B^Y (rigid) or p_B * e_Y (modal)
R_YF = 5  # a_F^Y = r_F * d_F^Y
R_CFR = 6  # c_fr: frog round trip of c_fr^out
R_CTIP = 7  # c_tip: tip round trip of c_tip^out (rigid tip) or tip -> contact leg of u_T^out
R_UFR = 8  # u_fr: frog round trip of u_fr^out
R_UTIP = 9  # u_tip: tip round trip of u_tip^out (rigid tip) or tip -> contact leg of u_L^out
R_TIP_T = 10  # u_T^in at the tip: contact -> tip leg of c_tip^out (stick modes)
R_TIP_L = 11  # u_L^in at the tip: contact -> tip leg of u_tip^out (stick modes)
N_ROLES = 12

# --- float parameters pv ----------------------------------------------------------------------
P_Z0 = 0  # string impedance Z0 (N s/m)
P_ZT = 1  # torsional impedance Z_t
P_ZC = 2  # load-line impedance Z_c, Eq. (L1) (with Z_bL0 if the longitudinal hair is on)
P_ZEFF = 3  # Z_eff, Eq. (T1)
P_MU_S = 4
P_MU_D = 5
P_V0 = 6
P_H = 7  # time step h = 1/f_s (s)
P_ALPHA = 8  # one-pole control smoothing coefficient (1 = none)
P_ZBT = 9  # transverse hair impedance Z_bt0 = sqrt(T_h mu_h)
P_ZBL = 10  # longitudinal hair impedance Z_bL0
N_PV = 11

# --- int flags -------------------------------------------------------------------------------
F_TORSION = 0
F_MODAL = 1  # modal_1d or modal_2d bridge (the body arrays say which)
F_FORWARD_SLIP = 2
F_PROBE_SIDE = 3  # probe on the bridge side (0: add a_B) or the finger side (1: add a_F)
F_DUAL = 4  # Y string + transverse hair + Eq. (7)-(8)
F_HAIR_L = 5  # longitudinal hair, Eq. (9')-(10')
F_STICK = 6  # stick modes at the tip, Eq. (11')
F_PROBE_FIR = 7  # fixed path: the probe filter runs after the loop (`bowsim_core.model.probe`)
N_FLAGS = 8

# --- carried float state cs, int state istate -----------------------------------------------
S_VB = 0  # smoothed bow speed (m/s)
S_F = 1  # smoothed nominal force (N)
S_PROBE_X = 2  # probe displacement X (m), the running integral of the probe velocity
S_VPRED = 3  # base model, modal_1d: V_pred = Re sum_k q_k for the next step (m/s)
S_PROBE_Y = 4  # probe displacement Y (m)
N_CS = 5
I_STATE = 0  # previous contact state
N_IS = 1

# --- output rows: the float fields of SignalBlock; the base model writes the first 11 --------
FULL_FIELDS = (
    "bow_point_velocity", "torsion_velocity", "probe_displacement_x", "probe_velocity_x",
    "bridge_force_x", "bridge_velocity_x", "friction_force", "sliding_velocity",
    "contact_velocity", "nominal_force", "nominal_bow_velocity",
    "probe_displacement_y", "probe_velocity_y", "bridge_force_y", "bridge_velocity_y",
    "effective_force", "effective_bow_velocity", "fluctuating_force", "match_velocity", "beta",
)
(O_VTR, O_W, O_PDX, O_PVX, O_FBX, O_VBX, O_F, O_S, O_VC, O_FNOM, O_VB, O_PDY, O_PVY, O_FBY,
 O_VBY, O_FEFF, O_VBEFF, O_FFLUC, O_VMATCH, O_BETA) = range(len(FULL_FIELDS))
BASE_FIELDS = FULL_FIELDS[:O_PDY]
"""The rows the base model's loop writes (the others are derived in
`bowsim_core.model.simulator`)."""

@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _record(out, c, r0, values):
    """Write sample ``c`` of consecutive output rows: ``out[r0 + k, c] = values[k]`` (§12)."""
    for k in range(len(values)):
        out[r0 + k, c] = values[k]


# --- rows of a modal junction array (bridge body or stick tip), see `modal_arrays` ----------
M_QR, M_QI, M_ER, M_EI, M_GR, M_GI, M_COS, M_SIN = range(8)
N_MODAL_ROWS = 8


def modal_arrays(body):
    """Pack a `bowsim_core.model.body.ModalBody` for the loop: (modes [8, K], mats [4, 2]).

    ``modes`` rows: q_re, q_im (state, zero), E_re, E_im, g_re, g_im, cos, sin; ``mats`` rows
    0-1 the junction matrix M and rows 2-3 the half-jump matrix Gamma. None gives empty arrays.
    """
    if body is None:
        return np.zeros((N_MODAL_ROWS, 0)), np.zeros((4, 2))
    modes = np.zeros((N_MODAL_ROWS, body.E.size))
    modes[M_ER], modes[M_EI] = body.E.real, body.E.imag
    modes[M_GR], modes[M_GI] = body.g.real, body.g.imag
    modes[M_COS], modes[M_SIN] = body.cos_t, body.sin_t
    return modes, np.vstack([body.M, body.Gamma])


_Z = np.zeros(0)
NO_LINES = Lines(rail=_Z, uh=_Z, fo=_Z, thist=_Z, fk=_Z, fi=np.zeros((0, 0, 0), np.int64),
                 fade=np.zeros((0, 0), np.int64), gp=_Z, tab=np.zeros((0, 0)),
                 tk=np.zeros((0, 0, 0)), ti=np.zeros((0, 0, 0), np.int64),
                 tgrid=np.zeros((0, 0)), dbeta=_Z, acc=_Z)
"""The empty `Lines` bundle of the fixed-beta path (same array types as the moving one; empty
arrays, so one shared bundle)."""
NO_PROBE = Probe(rev=_Z, tails=np.zeros((0, 0)), rows=np.zeros((0, 3), np.int64))
"""The empty `Probe` bundle (moving path, or the probe at the bow)."""


# --- per-step stages, inlined into the loop ----------------------------------------------


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _pair(ci, head, outbuf, hsum, hist, nh, c1, c2, n):
    """Return the outputs of convolvers c1 and c2 at step n.

    Each output is that of `bowsim_core.model.fftconv._arrival`.
    """
    return (_arrival(ci, head, outbuf, hsum, hist, nh, c1, n),
            _arrival(ci, head, outbuf, hsum, hist, nh, c2, n))


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _one_pole(s, x, alpha):
    """One step of the one-pole control smoothing (§4.5): s + alpha (x - s)."""
    return s + alpha * (x - s)


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _x_contact(s_h, F_eff, prev, f_free, Zc, inv2Zc, mu_s, mu_d, v0, forward_slip):
    """X friction on the load line (L1) for the free sliding velocity s_h: (f, s, state).

    While the contact is free (F_eff = 0) the force is the prescribed ``f_free`` (N).
    """
    f, s, st = solve_contact(s_h, Zc, F_eff, prev, mu_s, mu_d, v0, forward_slip)
    if st == FREE:
        f = f_free
        s = s_h + f * inv2Zc
    return f, s, st


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _body_1d(modes, mats, i_x, v_pred):
    """§6.2 trapezoidal junction, modal_1d, on split real/imaginary mode rows.

    The equations of `bowsim_core.model.body.body_step` with cos = 1, sin = 0 (checked against it in
    tests/test_kernel_naive.py): F = M00 (i_x - V_pred), V_B = V_pred + Gamma00 F,
    q_k <- E_k (q_k + g_k F). V_pred = Re sum_k q_k of the updated modes is accumulated in the
    update loop and returned for the next step, so the step's critical path is two
    multiply-adds and the mode loop vectorises off it. Returns (F, V_B, V_pred_next).
    """
    qr, qi = modes[M_QR], modes[M_QI]
    Er, Ei, gr, gi = modes[M_ER], modes[M_EI], modes[M_GR], modes[M_GI]
    F = mats[0, 0] * (i_x - v_pred)
    v_next = 0.0
    for k in range(qr.size):
        a = qr[k] + gr[k] * F
        b = qi[k] + gi[k] * F
        q_re = Er[k] * a - Ei[k] * b
        qr[k] = q_re
        qi[k] = Er[k] * b + Ei[k] * a
        v_next += q_re  # not qr[k]: a load after the store (the loop ran 1.3x slower)
    return F, v_pred + mats[2, 0] * F, v_next


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _modes_step(modes, mats, i_x, i_y):
    """One step of the trapezoidal, jointly solved modal junction (§6.2, §9.1).

    The equations of `bowsim_core.model.body.body_step` on split real/imaginary rows:
    V_pred = (Re sum q cos, Re sum q sin), F = M (i - V_pred), V = V_pred + Gamma F,
    q <- E (q + g (F_x cos + F_y sin)). Returns (F_x, F_y, V_x, V_y).
    """
    qr, qi = modes[M_QR], modes[M_QI]
    Er, Ei, gr, gi = modes[M_ER], modes[M_EI], modes[M_GR], modes[M_GI]
    c, s = modes[M_COS], modes[M_SIN]
    vx = 0.0
    vy = 0.0
    for k in range(qr.size):
        vx += qr[k] * c[k]
        vy += qr[k] * s[k]
    dx = i_x - vx
    dy = i_y - vy
    F_x = mats[0, 0] * dx + mats[0, 1] * dy
    F_y = mats[1, 0] * dx + mats[1, 1] * dy
    for k in range(qr.size):
        F_k = F_x * c[k] + F_y * s[k]
        a = qr[k] + gr[k] * F_k
        b = qi[k] + gi[k] * F_k
        qr[k] = Er[k] * a - Ei[k] * b
        qi[k] = Er[k] * b + Ei[k] * a
    return (F_x, F_y, vx + mats[2, 0] * F_x + mats[2, 1] * F_y,
            vy + mats[3, 0] * F_x + mats[3, 1] * F_y)


def _make_step_loop(core2: bool, moving: bool):
    """Compile-time specialisation of the §10 loop (module docstring)."""
    # The moving path runs its bank's block updates between calls (`bowsim_core.model.moving`) and
    # has no probe filter, so nothing in its loop allocates: it compiles without numba's
    # reference counting (_nrt=False), whose atomic increments for the arrays handed to the
    # inlined line stages cost much of its step (docs/modules.md, measured figures).
    fixed = not moving

    # nogil: a per-block entry point, run on a worker thread by the fast-mode ROS node
    @numba.njit(cache=True, fastmath=config.FASTMATH, nogil=True, _nrt=fixed)
    def step_loop(n0, ctl, bank, lines, junc, sc, probe, out, state_out, i_out):
        """Advance by ``ctl.v_b.size`` steps from global step ``n0`` (spec §10).

        On the moving path ``ctl.beta`` holds one control period more than the block (the
        control-rate decisions look ahead, and the bank's block updates are the caller's:
        a call must not cross a block start, `bowsim_core.model.moving`). Step i is written to
        column ``i_out + i`` of ``out`` (rows ``O_*``, SI units) and ``state_out`` (contact
        states, `bowsim_core.model.states`); then, on the fixed path, the ``probe`` filter runs on
        the block. Returns whether the block's bridge force, contact and bow-point velocity
        (and, core II, F_fluc and V_bEff) are all finite: a non-finite state anywhere
        reaches them.
        """
        ci, head, parts, fdl, outbuf, hsum, hist, nh = bank
        pv, flags, roles, cs, istate = sc.pv, sc.flags, sc.roles, sc.cs, sc.istate
        F_nom, v_b, beta, f_drive = ctl
        Z0, Zc, mu_s, mu_d, v0, h, alpha = (pv[P_Z0], pv[P_ZC], pv[P_MU_S], pv[P_MU_D],
                                            pv[P_V0], pv[P_H], pv[P_ALPHA])
        inv2Z0, inv2Zt, inv2Zc, inv2Zeff = (0.5 / pv[P_Z0], 0.5 / pv[P_ZT], 0.5 / pv[P_ZC],
                                            0.5 / pv[P_ZEFF])
        torsion = flags[F_TORSION] != 0
        modal = flags[F_MODAL] != 0
        forward_slip = flags[F_FORWARD_SLIP] != 0
        probe_finger = flags[F_PROBE_SIDE] != 0
        dual = core2 and flags[F_DUAL] != 0
        hair_l = core2 and flags[F_HAIR_L] != 0
        stick = core2 and flags[F_STICK] != 0
        Zbt = pv[P_ZBT]
        inv2Zbt = 0.5 / Zbt if dual else 0.0
        inv2ZbL = 0.5 / pv[P_ZBL] if hair_l else 0.0
        w_s = Z0 / (Z0 + Zbt)  # Eq. (7) weights
        w_h = Zbt / (Z0 + Zbt)
        c_xb, c_xf, c_tb, c_tf = roles[R_XB], roles[R_XF], roles[R_TB], roles[R_TF]
        c_yb, c_yf = roles[R_YB], roles[R_YF]
        probe_fir = not moving and flags[F_PROBE_FIR] != 0
        c_cfr, c_ctip, c_ufr, c_utip = roles[R_CFR], roles[R_CTIP], roles[R_UFR], roles[R_UTIP]
        c_tip_t, c_tip_l = roles[R_TIP_T], roles[R_TIP_L]
        body, body_m, tip, tip_m = junc
        vb_s, F_s, y_px, y_py, v_pred = (cs[S_VB], cs[S_F], cs[S_PROBE_X], cs[S_PROBE_Y],
                                         cs[S_VPRED])
        prev = istate[I_STATE]
        b_min = _min_block(ci)
        # moving bow (§4.5): ring masks, structure and the probe's place on the nut-side line
        rail, uh, fo, thist, fk, fi, fade, gp, tab, acc = (lines.rail, lines.uh, lines.fo,
                                                           lines.thist, lines.fk, lines.fi,
                                                           lines.fade, lines.gp, lines.tab,
                                                           lines.acc)
        nr = fo.size // N_LROWS
        mask = nr - 1
        nt = thist.size // N_TH
        lumped = moving and gp[G_LUMP] != 0.0  # changes only at control rate
        period = config.MOVING_CONTROL_PERIOD
        sigma_B = 1.0 if modal else -1.0  # the lumped bridge side's sign (§4.3.4)
        sinc_min = config.MOVING_MIN_LINE_DELAY + 1.0  # 2 D_TB at which the 8-tap read fits
        for i in range(v_b.size):
            n = n0 + i
            bt = beta[i]
            if fixed and b_min > 0 and (n & (b_min - 1)) == 0:
                _block_updates(ci, parts, fdl, outbuf, hist, nh, n)
            if (n & (LANES - 1)) == 0:
                _head_blocks((ci, head, hsum, hist, nh), n)
            # 1. controls (one-pole smoothing, §4.5; exact for constant controls)
            vb_s = _one_pole(vb_s, v_b[i], alpha)
            F_s = _one_pole(F_s, F_nom[i], alpha)
            if moving and n % period == 0:  # control rate (§4.5): the whole period's beta
                # is known, one period late (`bowsim_core.model.moving`)
                low = bt
                for k in range(i + 1, i + period):
                    low = min(low, beta[k])
                _control(n, bt, low, torsion, dual, lines)
                lumped = gp[G_LUMP] != 0.0
            # 2. arrivals at the bow (§4.1, §4.2): reflection functions, or the lines read at
            # the bow's fractional positions (§4.5)
            b_B = 0.0
            b_F = 0.0
            a_BY = 0.0
            a_FY = 0.0
            if moving:
                delays = line_delays(bt, gp)
                _outputs(rail, uh, fo, fk, fi, fade, gp, acc, n, delays, torsion, dual)
                dxb, dxf, dtb2, dtf = delays
                a_B, a_F = string_arrivals(fo, uh, tab, gp, L_XB, L_XN, n, bt, dxb, dxf, lumped,
                                           sigma_B)
                if torsion:
                    if dtb2 >= sinc_min:
                        b_B = -_read(thist, TH_T * nt, nt - 1, n - dtb2, tab)
                    else:
                        b_B = -_read_short(thist, TH_T * nt, nt - 1, n - dtb2, n)
                    b_F = _read(fo, L_TN * nr, mask, n - dtf, tab)
                if dual:
                    a_BY, a_FY = string_arrivals(fo, uh, tab, gp, L_YB, L_YN, n, bt, dxb, dxf,
                                                 lumped, sigma_B)
            else:
                a_B, a_F = _pair(ci, head, outbuf, hsum, hist, nh, c_xb, c_xf, n)
                if torsion:
                    b_B, b_F = _pair(ci, head, outbuf, hsum, hist, nh, c_tb, c_tf, n)
                if dual:
                    a_BY, a_FY = _pair(ci, head, outbuf, hsum, hist, nh, c_yb, c_yf, n)
            # 3. bilateral Y contact (§7.3, Eq. 7-8), solved before the X friction
            d_BY = 0.0
            d_FY = 0.0
            F_fluc = 0.0
            V_match = 0.0
            if dual:
                c_fr, c_tip = _pair(ci, head, outbuf, hsum, hist, nh, c_cfr, c_ctip, n)
                V_Yh = a_BY + a_FY
                V_match = w_s * V_Yh + w_h * (c_fr + c_tip)  # (7)
                F_fluc = 2.0 * Z0 * (V_match - V_Yh)  # (8), force of the hair on the string
                d_BY = a_FY + F_fluc * inv2Z0
                d_FY = a_BY + F_fluc * inv2Z0
                if not moving:
                    _push(hist, nh, CH_DBY, n, d_BY)
                    _push(hist, nh, CH_DFY, n, d_FY)
                _push(hist, nh, CH_CFR, n, c_tip - F_fluc * inv2Zbt)
                _push(hist, nh, CH_CTIP, n, c_fr - F_fluc * inv2Zbt)
            u_fr = 0.0
            u_tip = 0.0
            if hair_l:
                u_fr, u_tip = _pair(ci, head, outbuf, hsum, hist, nh, c_ufr, c_utip, n)
            u_h = u_fr + u_tip
            # 4. X friction on the load line (L1), F_eff = max(0, F_nom + F_fluc)
            v_h = a_B + a_F + b_B + b_F
            F_eff = max(0.0, F_s + F_fluc)
            f, s, st = _x_contact(v_h - vb_s - u_h, F_eff, prev, f_drive[i], Zc, inv2Zc, mu_s,
                                  mu_d, v0, forward_slip)
            prev = st
            # 5. departures (§4.1, §4.2)
            d_B = a_F + f * inv2Z0
            d_F = a_B + f * inv2Z0
            t_B = b_F + f * inv2Zt
            t_F = b_B + f * inv2Zt
            if not moving:
                _push(hist, nh, CH_DB, n, d_B)
                _push(hist, nh, CH_DF, n, d_F)
                if torsion:
                    _push(hist, nh, CH_TB, n, t_B)
                    _push(hist, nh, CH_TF, n, t_F)
            w = (b_B + b_F + f * inv2Zt) if torsion else 0.0
            V_bEff = vb_s
            if hair_l:  # the hair takes the reaction -f (Eq. 9'-10')
                _push(hist, nh, CH_UTIP, n, u_fr - f * inv2ZbL)
                _push(hist, nh, CH_UFR, n, u_tip - f * inv2ZbL)
                V_bEff = vb_s + u_h - f * inv2ZbL
            # 6. bridge junction (§6.2) on the waves arriving there: this step's departures
            # (lumped) or the lines' ends
            i_x = d_B
            i_y = d_BY
            if moving:
                i_x, i_y = _write(rail, thist, gp, tab, n, delays, d_B, d_F, d_BY, d_FY, t_B,
                                  t_F, torsion, dual)
            F_y = 2.0 * Z0 * i_y
            V_y = 0.0
            if modal and core2:
                F_x, F_y, V_x, V_y = _modes_step(body, body_m, i_x, i_y)
            elif modal:
                F_x, V_x, v_pred = _body_1d(body, body_m, i_x, v_pred)
            else:
                F_x = 2.0 * Z0 * i_x
                V_x = 0.0
            if moving:  # the waves leaving the bridge (rigid: sigma = -1 is in the end filter)
                if modal:
                    _inputs(rail, uh, n, V_x - i_x, V_y - i_y, torsion, dual)
                else:
                    _inputs(rail, uh, n, i_x, i_y, torsion, dual)
            elif modal:
                _push(hist, nh, CH_E, n, V_x - d_B)
                if dual:
                    _push(hist, nh, CH_EY, n, V_y - d_BY)
            # 7. stick-mode tip (Eq. 11', trapezoidal form): i = 2 u_in, u_out = U - u_in
            if stick:
                uL_in = 0.0
                uT_in = 0.0
                if hair_l:
                    uL_in = _arrival(ci, head, outbuf, hsum, hist, nh, c_tip_l, n)
                if dual:
                    uT_in = _arrival(ci, head, outbuf, hsum, hist, nh, c_tip_t, n)
                _, _, U_L, U_T = _modes_step(tip, tip_m, 2.0 * uL_in, 2.0 * uT_in)
                if hair_l:
                    _push(hist, nh, CH_BL, n, U_L - uL_in)
                if dual:
                    _push(hist, nh, CH_BT, n, U_T - uT_in)
            # probes (`bowsim_core.model.simulator`, `bowsim_core.model.moving`): fixed path, the
            # outgoing wave over 2D plus the arrival; moving path, the two waves on the nut-side
            # line at x_p in physical time; else v_tr (Y: V_match) at the bow
            v_tr = a_B + a_F + f * inv2Z0
            v_px = v_tr
            v_py = V_match
            if probe_fir:  # the probe rows take (arrival, departure toward x_p): the
                # feed-forward filter and the integral follow per block (`bowsim_core.model.probe`)
                v_px = a_F if probe_finger else a_B
                r_px = d_F if probe_finger else d_B
                r_py = 0.0
                if dual:
                    v_py = a_FY if probe_finger else a_BY
                    r_py = d_FY if probe_finger else d_BY
            elif moving:
                d_p = gp[G_LX] - gp[G_HXF] - gp[G_PROBE]
                if (gp[G_PROBE] - bt * gp[G_LX] >= config.MOVING_PROBE_MIN_GAP
                        and d_p >= config.MOVING_MIN_LINE_DELAY):
                    v_px = line_velocity(rail, fo, tab, L_XN, n, d_p)
                    if dual:
                        v_py = line_velocity(rail, fo, tab, L_YN, n, d_p)
            if not probe_fir:
                y_px += h * v_px
                y_py += h * v_py
                r_px = y_px
                r_py = y_py
            # 8. record (§12)
            c = i_out + i
            _record(out, c, O_VTR, (v_tr, w, r_px, v_px, F_x, V_x, f, s, v_h + f * inv2Zeff,
                                    F_s, vb_s))
            if core2:
                _record(out, c, O_PDY, (r_py, v_py, F_y, V_y, F_eff, V_bEff, F_fluc, V_match,
                                        bt))
            state_out[c] = st
        cs[S_VB] = vb_s
        cs[S_F] = F_s
        cs[S_PROBE_X] = y_px
        cs[S_PROBE_Y] = y_py
        cs[S_VPRED] = v_pred
        istate[I_STATE] = prev
        for r in range(probe.rows.shape[0] if fixed else 0):
            r_v, r_y, s_y = probe.rows[r, 0], probe.rows[r, 1], probe.rows[r, 2]
            cs[s_y] = _probe_fir(probe.rev, probe.tails[r], out[r_v], out[r_y], h, cs[s_y])
        for c in range(i_out, i_out + v_b.size):
            if not (math.isfinite(out[O_FBX, c]) and math.isfinite(out[O_VC, c])
                    and math.isfinite(out[O_VTR, c])):
                return False
            if core2 and not (math.isfinite(out[O_FFLUC, c])
                              and math.isfinite(out[O_VBEFF, c])):
                return False
        return True

    return step_loop


_LOOPS: dict[tuple[bool, bool], object] = {}


def step_loop(core2: bool, moving: bool):
    """Return the compiled §10 loop of one kind (module docstring); built once per process."""
    key = (bool(core2), bool(moving))
    if key not in _LOOPS:
        _LOOPS[key] = _make_step_loop(*key)
    return _LOOPS[key]
