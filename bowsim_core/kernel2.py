"""The per-step loop of the full model (physics core II, spec §7-10), compiled with numba.

This is the general §10 algorithm with every feature toggle of §1.1: the X string, torsion, the
Y string (dual polarisation), the hair's transverse line and the bilateral Y contact
(Eq. 7-8), the longitudinal hair inside the implicit load line (L1, Eq. 9'-10'), the rigid,
modal_1d or modal_2d bridge (§6.2) and the bow-stick modes at the tip (Eq. 11', trapezoidal
form of §9.1). The base model (no core II feature) runs the specialised loop of
`bowsim_core.kernel` instead, so it pays nothing for the branches here; both loops share the
convolver bank (`bowsim_core.fftconv`), the friction solve and the bridge junction, and are
each checked against the per-sample references in ``tests/naive.py``.

State layout (as in `bowsim_core.kernel`): departure histories are channels ``CH_*`` of the
convolver bank, a convolver turns a channel into an arrival and the ``roles`` table maps each
physical role ``R_*`` to its convolver (-1 if absent); scalars are ``pv`` (``P_*``), ``flags``
(``F_*``), ``cs`` (``S_*``) and ``istate`` (``I_*``).

Lumping (§4.3.5): the bridge-side round trip sits on the return leg (X and Y share it), so the
bridge signals lead physical time by tau_B/2. The hair's tip segments are two one-way legs when
the stick modes are on (contact -> tip on ``R_TIP_*``, tip -> contact on ``R_UTIP``/``R_CTIP``),
and one round trip to a rigid tip otherwise; the frog is always rigid.
"""

from __future__ import annotations

import numba
import numpy as np

from bowsim_core import config
from bowsim_core.fftconv import _arrival, _block_updates, _min_block, _push
from bowsim_core.kernel import (
    CH_E,
    F_FORWARD_SLIP,
    F_MODAL,
    F_PROBE_SIDE,
    F_TORSION,
    I_STATE,
    R_PROBE,
    R_TB,
    R_TF,
    R_XB,
    R_XF,
    S_F,
    S_PROBE_X,
    S_VB,
    _carry_out,
    _departures,
    _one_pole,
    _push_x,
    _record_x,
    _scalars,
    _x_contact,
)

# The channels CH_DB .. CH_TF (0-4), roles R_XB .. R_PROBE (0-4), parameters P_Z0 .. P_ALPHA
# (0-8), flags F_TORSION .. F_PROBE_SIDE (0-3) and the state slots S_VB, S_F, S_PROBE_X (0-2)
# and I_STATE are those of `bowsim_core.kernel`; the full model numbers its own after them.

# --- channels (departure histories) ---------------------------------------------------------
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
R_YB = 5  # a_B^Y = r_B * d_B^Y (rigid) or p_B * e_Y (modal)
R_YF = 6  # a_F^Y = r_F * d_F^Y
R_PROBE_Y = 7  # Y probe, same filter as R_PROBE on the Y departures
R_CFR = 8  # c_fr: frog round trip of c_fr^out
R_CTIP = 9  # c_tip: tip round trip of c_tip^out (rigid tip) or tip -> contact leg of u_T^out
R_UFR = 10  # u_fr: frog round trip of u_fr^out
R_UTIP = 11  # u_tip: tip round trip of u_tip^out (rigid tip) or tip -> contact leg of u_L^out
R_TIP_T = 12  # u_T^in at the tip: contact -> tip leg of c_tip^out (stick modes)
R_TIP_L = 13  # u_L^in at the tip: contact -> tip leg of u_tip^out (stick modes)
N_ROLES = 14

# --- float parameters pv (P_ZC includes Z_bL0 if the longitudinal hair is on) ---------------
P_ZBT = 9  # transverse hair impedance Z_bt0 = sqrt(T_h mu_h)
P_ZBL = 10  # longitudinal hair impedance Z_bL0
N_PV = 11

# --- int flags (F_MODAL: modal_1d or modal_2d, the body arrays say which) --------------------
F_DUAL = 4  # Y string + transverse hair + Eq. (7)-(8)
F_HAIR_L = 5  # longitudinal hair, Eq. (9')-(10')
F_STICK = 6  # stick modes at the tip, Eq. (11')
N_FLAGS = 7

# --- carried float state cs ------------------------------------------------------------------
S_PROBE_Y = 3  # probe displacement Y (m)
N_CS = 4

# --- output rows: every float field of SignalBlock, in its order -----------------------------
FULL_FIELDS = (
    "bow_point_velocity", "torsion_velocity",
    "probe_displacement_x", "probe_displacement_y", "probe_velocity_x", "probe_velocity_y",
    "bridge_force_x", "bridge_force_y", "bridge_velocity_x", "bridge_velocity_y",
    "friction_force", "sliding_velocity", "contact_velocity", "effective_force",
    "effective_bow_velocity", "fluctuating_force", "match_velocity", "nominal_force",
    "nominal_bow_velocity", "beta",
)
(O_VTR, O_W, O_PDX, O_PDY, O_PVX, O_PVY, O_FBX, O_FBY, O_VBX, O_VBY, O_F, O_S, O_VC,
 O_FEFF, O_VBEFF, O_FFLUC, O_VMATCH, O_FNOM, O_VB, O_BETA) = range(len(FULL_FIELDS))
X_ROWS = (O_VTR, O_W, O_PDX, O_PVX, O_FBX, O_VBX, O_F, O_S, O_VC, O_FNOM, O_VB)
"""The rows of `bowsim_core.kernel._record_x` in this layout."""

# --- rows of a modal junction array (bridge body or stick tip), see `modal_arrays` ----------
M_QR, M_QI, M_ER, M_EI, M_GR, M_GI, M_COS, M_SIN = range(8)
N_MODAL_ROWS = 8


def modal_arrays(body):
    """Pack a `bowsim_core.body.ModalBody` for `_modes_step`: (modes [8, K], mats [4, 2]).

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


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _modes_step(modes, mats, i_x, i_y):
    """One step of the trapezoidal, jointly solved modal junction (§6.2, §9.1).

    The equations of `bowsim_core.body.body_step` on split real/imaginary rows (so the mode
    loops vectorise): V_pred = (Re sum q cos, Re sum q sin), F = M (i - V_pred),
    V = V_pred + Gamma F, q <- E (q + g (F_x cos + F_y sin)). Returns (F_x, F_y, V_x, V_y);
    the state rows of ``modes`` are updated in place.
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


# nogil: a per-block entry point, run on a worker thread by the fast-mode ROS node
@numba.njit(cache=True, fastmath=config.FASTMATH, nogil=True)
def _kernel_full(n0, v_b, F_nom, f_drive, beta, ci, head, parts, fdl, outbuf, hist, nh, roles,
                 pv, flags, cs, istate, body, body_m, tip, tip_m, out, state_out):
    """Advance the full model by ``v_b.size`` steps from global step ``n0`` (spec §10).

    Parameters
    ----------
    n0 : int
        Global index of the first step of the block.
    v_b, F_nom, f_drive : float64 arrays [N]
        Bow speed (m/s), nominal force (N) before smoothing, and the X force at the bow (N)
        used while the contact is free (F_eff = 0; impulse responses of linear tests).
    beta : float
        Bow position (fraction of L), recorded only.
    ci, head, parts, fdl, outbuf, hist, nh :
        Convolver bank (`bowsim_core.fftconv`).
    roles, pv, flags, cs, istate :
        Role table ``R_*``, parameters ``P_*``, switches ``F_*``, carried state ``S_*``/``I_*``.
    body, body_m : float64 arrays
        Bridge body (modal_1d or modal_2d) packed by `modal_arrays`; its q rows are updated.
    tip, tip_m : float64 arrays
        Stick-mode tip (`ModalBody.from_stick_table`, §9.1) packed likewise.
    out : float64 array [len(FULL_FIELDS), N]
        Output rows ``O_*`` in SI units.
    state_out : uint8 array [N]
        Contact state per step.
    """
    (Z0, Zc, mu_s, mu_d, v0, h, alpha, inv2Z0, inv2Zt, inv2Zc,
     inv2Zeff) = _scalars(pv)
    Zbt, ZbL = pv[P_ZBT], pv[P_ZBL]
    inv2Zbt = 0.5 / Zbt
    inv2ZbL = 0.5 / ZbL
    w_s = Z0 / (Z0 + Zbt)  # Eq. (7) weights
    w_h = Zbt / (Z0 + Zbt)
    torsion = flags[F_TORSION] != 0
    modal = flags[F_MODAL] != 0
    forward_slip = flags[F_FORWARD_SLIP] != 0
    probe_finger = flags[F_PROBE_SIDE] != 0
    dual = flags[F_DUAL] != 0
    hair_l = flags[F_HAIR_L] != 0
    stick = flags[F_STICK] != 0
    c_xb, c_xf, c_tb, c_tf, c_p = roles[R_XB], roles[R_XF], roles[R_TB], roles[R_TF], \
        roles[R_PROBE]
    c_yb, c_yf, c_py = roles[R_YB], roles[R_YF], roles[R_PROBE_Y]
    c_cfr, c_ctip, c_ufr, c_utip = roles[R_CFR], roles[R_CTIP], roles[R_UFR], roles[R_UTIP]
    c_tip_t, c_tip_l = roles[R_TIP_T], roles[R_TIP_L]
    vb_s, F_s, y_px, y_py = cs[S_VB], cs[S_F], cs[S_PROBE_X], cs[S_PROBE_Y]
    prev = istate[I_STATE]
    b_min = _min_block(ci)
    for i in range(v_b.size):
        n = n0 + i
        if b_min > 0 and (n & (b_min - 1)) == 0:
            _block_updates(ci, parts, fdl, outbuf, hist, nh, n)
        # 1. controls
        vb_s = _one_pole(vb_s, v_b[i], alpha)
        F_s = _one_pole(F_s, F_nom[i], alpha)
        # 2. arrivals at the bow
        a_B = _arrival(ci, head, outbuf, hist, nh, c_xb, n)
        a_F = _arrival(ci, head, outbuf, hist, nh, c_xf, n)
        b_B = 0.0
        b_F = 0.0
        if torsion:
            b_B = _arrival(ci, head, outbuf, hist, nh, c_tb, n)
            b_F = _arrival(ci, head, outbuf, hist, nh, c_tf, n)
        # 3. bilateral Y contact (§7.3, Eq. 7-8), solved before the X friction
        a_BY = 0.0
        a_FY = 0.0
        d_BY = 0.0
        F_fluc = 0.0
        V_match = 0.0
        if dual:
            a_BY = _arrival(ci, head, outbuf, hist, nh, c_yb, n)
            a_FY = _arrival(ci, head, outbuf, hist, nh, c_yf, n)
            c_fr = _arrival(ci, head, outbuf, hist, nh, c_cfr, n)
            c_tip = _arrival(ci, head, outbuf, hist, nh, c_ctip, n)
            V_Yh = a_BY + a_FY
            V_match = w_s * V_Yh + w_h * (c_fr + c_tip)  # (7)
            F_fluc = 2.0 * Z0 * (V_match - V_Yh)  # (8), force of the hair on the string, +Y
            d_BY = a_FY + F_fluc * inv2Z0
            _push(hist, nh, CH_DBY, n, d_BY)
            _push(hist, nh, CH_DFY, n, a_BY + F_fluc * inv2Z0)
            _push(hist, nh, CH_CFR, n, c_tip - F_fluc * inv2Zbt)
            _push(hist, nh, CH_CTIP, n, c_fr - F_fluc * inv2Zbt)
        u_fr = 0.0
        u_tip = 0.0
        if hair_l:
            u_fr = _arrival(ci, head, outbuf, hist, nh, c_ufr, n)
            u_tip = _arrival(ci, head, outbuf, hist, nh, c_utip, n)
        u_h = u_fr + u_tip
        # 4. X friction on the load line (L1), F_eff = max(0, F_nom + F_fluc)
        v_h = a_B + a_F + b_B + b_F
        F_eff = max(0.0, F_s + F_fluc)
        f, s, st = _x_contact(v_h - vb_s - u_h, F_eff, prev, f_drive[i], Zc, inv2Zc, mu_s,
                              mu_d, v0, forward_slip)
        prev = st
        # 5. X-side departures
        d_B, d_F, t_B, t_F = _departures(a_B, a_F, b_B, b_F, f, inv2Z0, inv2Zt)
        _push_x(hist, nh, n, d_B, d_F, t_B, t_F, torsion)
        w = (b_B + b_F + f * inv2Zt) if torsion else 0.0
        V_bEff = vb_s
        if hair_l:  # the hair takes the reaction -f (Eq. 9'-10')
            _push(hist, nh, CH_UTIP, n, u_fr - f * inv2ZbL)
            _push(hist, nh, CH_UFR, n, u_tip - f * inv2ZbL)
            V_bEff = vb_s + u_h - f * inv2ZbL
        # 6. bridge junction (§6.2), X and Y jointly
        if modal:
            F_x, F_y, V_x, V_y = _modes_step(body, body_m, d_B, d_BY)
            _push(hist, nh, CH_E, n, V_x - d_B)
            if dual:
                _push(hist, nh, CH_EY, n, V_y - d_BY)
        else:
            F_x = 2.0 * Z0 * d_B
            F_y = 2.0 * Z0 * d_BY
            V_x = 0.0
            V_y = 0.0
        # 7. stick-mode tip (Eq. 11', trapezoidal form): i = 2 u_in, u_out = U - u_in
        if stick:
            uL_in = 0.0
            uT_in = 0.0
            if hair_l:
                uL_in = _arrival(ci, head, outbuf, hist, nh, c_tip_l, n)
            if dual:
                uT_in = _arrival(ci, head, outbuf, hist, nh, c_tip_t, n)
            _, _, U_L, U_T = _modes_step(tip, tip_m, 2.0 * uL_in, 2.0 * uT_in)
            if hair_l:
                _push(hist, nh, CH_BL, n, U_L - uL_in)
            if dual:
                _push(hist, nh, CH_BT, n, U_T - uT_in)
        # probes (see bowsim_core.simulator): the outgoing wave over 2D plus the arrival
        v_tr = a_B + a_F + f * inv2Z0
        if c_p >= 0:
            v_px = _arrival(ci, head, outbuf, hist, nh, c_p, n)
            v_px += a_F if probe_finger else a_B
        else:
            v_px = v_tr
        y_px += h * v_px
        v_py = 0.0
        if dual:
            if c_py >= 0:
                v_py = _arrival(ci, head, outbuf, hist, nh, c_py, n)
                v_py += a_FY if probe_finger else a_BY
            else:
                v_py = V_match
        y_py += h * v_py
        # 8. record (§12)
        _record_x(out, i, X_ROWS, v_tr, w, y_px, v_px, F_x, V_x, f, s, v_h + f * inv2Zeff,
                  F_s, vb_s)
        out[O_PDY, i] = y_py
        out[O_PVY, i] = v_py
        out[O_FBY, i] = F_y
        out[O_VBY, i] = V_y
        out[O_FEFF, i] = F_eff
        out[O_VBEFF, i] = V_bEff
        out[O_FFLUC, i] = F_fluc
        out[O_VMATCH, i] = V_match
        out[O_BETA, i] = beta
        state_out[i] = st
    _carry_out(cs, istate, vb_s, F_s, y_px, S_PROBE_Y, y_py, prev)
