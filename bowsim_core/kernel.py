"""The per-step loop of the bowed-string model (spec §10), compiled with numba.

One call advances the model by a block of N steps. All state lives in arrays owned by the
caller (`bowsim_core.simulator`), so a run cut into blocks of any sizes gives bit-identical
results to one long call.

This loop is the base model only (X string, torsion, rigid or modal_1d bridge). The full
model (physics core II: Y string, hair lines, modal_2d, stick modes) runs the general loop of
`bowsim_core.kernel2` with the same state layout, extended by more channels and roles.

State layout:

* **Channels** are departure histories (rings in ``hist``, see `bowsim_core.fftconv`): the
  waves leaving a junction into a waveguide segment. Base model: ``CH_DB`` (X wave leaving the
  bow toward the bridge, d_B), ``CH_DF`` (toward the nut, d_F), ``CH_E`` (X wave leaving the
  modal bridge, e), ``CH_TB`` / ``CH_TF`` (torsion, t_B / t_F).
* **Convolvers** turn a channel into an arrival with one reflection function each; the
  ``roles`` table maps a physical role (``R_*``) to a convolver index, -1 if absent.
* **Scalars**: ``pv`` (float parameters, ``P_*``), ``flags`` (``F_*``), ``cs`` (carried float
  state: smoothed controls and the probe displacement), ``istate`` (carried int state).

Lumping (spec §4.3.5): the whole bridge-side round trip sits on the return leg, so the wave
d_B leaving the bow reaches the bridge junction in the same step; every bridge signal
(bridge force and velocity) therefore *leads* physical time by tau_B/2 = beta*L/c0.
"""

from __future__ import annotations

import numba

from bowsim_core import config
from bowsim_core.fftconv import _arrival, _block_updates, _min_block, _push
from bowsim_core.friction import solve_contact
from bowsim_core.states import FREE

# --- channels (rings in hist) ---------------------------------------------------------------
CH_DB = 0  # d_B^X: X wave leaving the bow toward the bridge (m/s)
CH_DF = 1  # d_F^X: X wave leaving the bow toward the nut
CH_E = 2  # e_X: X wave leaving the modal bridge (lumped, §4.3.5)
CH_TB = 3  # t_B: torsional surface-velocity wave toward the bridge
CH_TF = 4  # t_F: toward the nut
N_CH_BASE = 5

# --- convolver roles ------------------------------------------------------------------------
R_XB = 0  # a_B^X = r_B * d_B (rigid) or p_B * e (modal)
R_XF = 1  # a_F^X = r_F * d_F
R_TB = 2  # b_B = r_tB * t_B
R_TF = 3  # b_F = r_tF * t_F
R_PROBE = 4  # probe: the bow departure toward the probe over 2|x_p - x_b| (feed-forward)
N_ROLES_BASE = 5

# --- float parameters pv ---------------------------------------------------------------------
P_Z0 = 0  # string impedance Z0 (N s/m)
P_ZT = 1  # torsional impedance Z_t
P_ZC = 2  # load-line impedance Z_c, Eq. (L1)
P_ZEFF = 3  # Z_eff, Eq. (T1)
P_MU_S = 4
P_MU_D = 5
P_V0 = 6
P_H = 7  # time step h = 1/f_s (s)
P_ALPHA = 8  # one-pole control smoothing coefficient (1 = none)
P_M00 = 9  # modal_1d junction gain M = 2 Z0 / (1 + 2 Z0 Gamma) (§6.2)
P_G00 = 10  # modal_1d half-jump Gamma = (h/2) sum_k 1/m_k
N_PV = 11

# --- int flags -------------------------------------------------------------------------------
F_TORSION = 0
F_MODAL = 1  # body is modal_1d (modal_2d runs in bowsim_core.kernel2)
F_FORWARD_SLIP = 2
F_PROBE_SIDE = 3  # probe on the bridge side (0: add a_B) or the finger side (1: add a_F)
N_FLAGS = 4

# --- carried float state cs ------------------------------------------------------------------
S_VB = 0  # smoothed bow speed (m/s)
S_F = 1  # smoothed nominal force (N)
S_PROBE_X = 2  # probe displacement X (m), the running integral of the probe velocity
S_VPRED = 3  # modal_1d V_pred = Re sum_k q_k for the next step (m/s)
N_CS = 4

# --- carried int state istate ----------------------------------------------------------------
I_STATE = 0  # previous contact state
N_IS = 1

# --- output rows written by the kernel (the other SignalBlock fields are derived in
# bowsim_core.simulator: zeros for the Y signals without dual polarisation, F_eff = max(0, F),
# V_bEff = v_b without the longitudinal hair, beta constant)
KERNEL_FIELDS = (
    "bow_point_velocity", "torsion_velocity", "probe_displacement_x", "probe_velocity_x",
    "bridge_force_x", "bridge_velocity_x", "friction_force", "sliding_velocity",
    "contact_velocity", "nominal_force", "nominal_bow_velocity",
)
(O_VTR, O_W, O_PDX, O_PVX, O_FBX, O_VBX, O_F, O_S, O_VC, O_FNOM,
 O_VB) = range(len(KERNEL_FIELDS))


X_ROWS = (O_VTR, O_W, O_PDX, O_PVX, O_FBX, O_VBX, O_F, O_S, O_VC, O_FNOM, O_VB)
"""The output rows `_record_x` writes, in its argument order (kernel2 has its own X_ROWS)."""

# --- per-step pieces shared by the three step loops (this one, `bowsim_core.kernel2` and the
# moving-bow loop of `bowsim_core.kernel_mb`); inlined, so they cost nothing -----------------


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _scalars(pv):
    """The shared float parameters of ``pv``: (Z0, Zc, mu_s, mu_d, v0, h, alpha) and the
    half-admittances (1/(2 Z0), 1/(2 Z_t), 1/(2 Z_c), 1/(2 Z_eff))."""
    return (pv[P_Z0], pv[P_ZC], pv[P_MU_S], pv[P_MU_D], pv[P_V0], pv[P_H], pv[P_ALPHA],
            0.5 / pv[P_Z0], 0.5 / pv[P_ZT], 0.5 / pv[P_ZC], 0.5 / pv[P_ZEFF])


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
def _departures(a_B, a_F, b_B, b_F, f, inv2Z0, inv2Zt):
    """Waves leaving the bow under the friction force f: (d_B, d_F, t_B, t_F) (§4.1, §4.2)."""
    return a_F + f * inv2Z0, a_B + f * inv2Z0, b_F + f * inv2Zt, b_B + f * inv2Zt


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _push_x(hist, nh, n, d_B, d_F, t_B, t_F, torsion):
    """Append the X (and torsional) departures of step n to their channels."""
    _push(hist, nh, CH_DB, n, d_B)
    _push(hist, nh, CH_DF, n, d_F)
    if torsion:
        _push(hist, nh, CH_TB, n, t_B)
        _push(hist, nh, CH_TF, n, t_F)


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _record_x(out, c, rows, v_tr, w, y_p, v_p, F_x, V_x, f, s, v_c, F_s, vb_s):
    """Record the X-side signals of one step (§12) in column c, rows ``rows`` (`X_ROWS`)."""
    out[rows[0], c] = v_tr
    out[rows[1], c] = w
    out[rows[2], c] = y_p
    out[rows[3], c] = v_p
    out[rows[4], c] = F_x
    out[rows[5], c] = V_x
    out[rows[6], c] = f
    out[rows[7], c] = s
    out[rows[8], c] = v_c
    out[rows[9], c] = F_s
    out[rows[10], c] = vb_s


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _carry_out(cs, istate, vb_s, F_s, y_px, k, x_k, prev):
    """Store the carried state at the end of a block: the smoothed controls, the X probe
    displacement, the loop's own slot ``k`` of ``cs`` (= x_k) and the contact state."""
    cs[S_VB] = vb_s
    cs[S_F] = F_s
    cs[S_PROBE_X] = y_px
    cs[k] = x_k
    istate[I_STATE] = prev


@numba.njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _body_1d(qr, qi, Er, Ei, gr, gi, M00, G00, i_x, v_pred):
    """§6.2 trapezoidal junction, modal_1d, on split real/imaginary mode arrays.

    The same equations as `bowsim_core.body.body_step` with cos = 1, sin = 0 (checked against
    it in tests/test_kernel_naive.py): F = M00 (i_x - V_pred), V_B = V_pred + Gamma00 F,
    q_k <- E_k (q_k + g_k F). V_pred = Re sum_k q_k of the updated modes is accumulated in the
    update loop and returned for the next step, so the step's critical path is two
    multiply-adds and the 51-mode loop vectorises off it. Returns (F, V_B, V_pred_next); q is
    updated in place.
    """
    F = M00 * (i_x - v_pred)
    v_next = 0.0
    for k in range(qr.size):
        a = qr[k] + gr[k] * F
        b = qi[k] + gi[k] * F
        qr[k] = Er[k] * a - Ei[k] * b
        qi[k] = Er[k] * b + Ei[k] * a
        v_next += qr[k]
    return F, v_pred + G00 * F, v_next


# nogil: a per-block entry point, run on a worker thread by the fast-mode ROS node
@numba.njit(cache=True, fastmath=config.FASTMATH, nogil=True)
def _kernel(n0, v_b, F_nom, f_drive, ci, head, parts, fdl, outbuf, hist, nh, roles, pv,
            flags, cs, istate, body, out, state_out):
    """Advance the model by ``v_b.size`` steps starting at global step ``n0`` (spec §10).

    Parameters
    ----------
    n0 : int
        Global index of the first step of the block.
    v_b, F_nom : float64 arrays [N]
        Bow speed (m/s) and nominal normal force (N) per step, before smoothing.
    f_drive : float64 array [N]
        Force on the string at the bow (N) used while the contact is free (F_eff = 0); zero
        in normal runs, an impulse for the linear tests of spec §16 items 1-3.
    ci, head, parts, fdl, outbuf, hist, nh :
        Convolver tables and state, and the ring length (`bowsim_core.fftconv`).
    roles : int64 array
        Convolver index of each role ``R_*`` (-1 if absent).
    pv, flags : arrays
        Parameters ``P_*`` and switches ``F_*``.
    cs, istate : arrays
        Carried state ``S_*`` and ``I_*`` (updated in place).
    body : float64 array [6, n_modes]
        modal_1d body: rows q_re, q_im (state, updated in place), E_re, E_im, g_re, g_im
        (from ``bowsim_core.body.ModalBody``; M and Gamma are in pv).
    out : float64 array [len(KERNEL_FIELDS), N]
        Output rows ``O_*`` (SI units, see `bowsim_core.simulator.SignalBlock`).
    state_out : uint8 array [N]
        Contact state per step (``bowsim_core.states``).

    Non-finite values are not tested here (that would cost a branch per step); the caller
    checks the outputs of every block.
    """
    (Z0, Zc, mu_s, mu_d, v0, h, alpha, inv2Z0, inv2Zt, inv2Zc,
     inv2Zeff) = _scalars(pv)
    torsion = flags[F_TORSION] != 0
    modal = flags[F_MODAL] != 0
    forward_slip = flags[F_FORWARD_SLIP] != 0
    c_xb, c_xf, c_tb, c_tf = roles[R_XB], roles[R_XF], roles[R_TB], roles[R_TF]
    c_p = roles[R_PROBE]
    probe_finger = flags[F_PROBE_SIDE] != 0
    qr, qi, Er, Ei, gr, gi = body[0], body[1], body[2], body[3], body[4], body[5]
    M00, G00 = pv[P_M00], pv[P_G00]
    vb_s, F_s, y_probe, v_pred = cs[S_VB], cs[S_F], cs[S_PROBE_X], cs[S_VPRED]
    prev = istate[I_STATE]
    b_min = _min_block(ci)
    for i in range(v_b.size):
        n = n0 + i
        if b_min > 0 and (n & (b_min - 1)) == 0:
            _block_updates(ci, parts, fdl, outbuf, hist, nh, n)
        # 1. controls (one-pole smoothing, §4.5; exact for constant controls)
        vb_s = _one_pole(vb_s, v_b[i], alpha)
        F_s = _one_pole(F_s, F_nom[i], alpha)
        # 2. arrivals at the bow (§4.1, §4.2)
        a_B = _arrival(ci, head, outbuf, hist, nh, c_xb, n)
        a_F = _arrival(ci, head, outbuf, hist, nh, c_xf, n)
        b_B = 0.0
        b_F = 0.0
        if torsion:
            b_B = _arrival(ci, head, outbuf, hist, nh, c_tb, n)
            b_F = _arrival(ci, head, outbuf, hist, nh, c_tf, n)
        # 4. X friction on the load line (L1); F_eff = F_nom without dual polarisation
        v_h = a_B + a_F + b_B + b_F
        f, s, st = _x_contact(v_h - vb_s, max(0.0, F_s), prev, f_drive[i], Zc, inv2Zc, mu_s,
                              mu_d, v0, forward_slip)
        prev = st
        # 5. departures
        d_B, d_F, t_B, t_F = _departures(a_B, a_F, b_B, b_F, f, inv2Z0, inv2Zt)
        _push_x(hist, nh, n, d_B, d_F, t_B, t_F, torsion)
        w = (b_B + b_F + f * inv2Zt) if torsion else 0.0
        # 6. bridge junction (§6.2): trapezoidal modal update, or rigid F_br = 2 Z0 d_B
        if modal:
            F_x, V_x, v_pred = _body_1d(qr, qi, Er, Ei, gr, gi, M00, G00, d_B, v_pred)
            _push(hist, nh, CH_E, n, V_x - d_B)
        else:
            F_x = 2.0 * Z0 * d_B
            V_x = 0.0
        # probe velocity, delayed by D = |x_p - x_b|/c0 (see bowsim_core.simulator): the
        # outgoing wave over 2D plus the arrival at the bow; v_tr if the probe is at the bow
        v_tr = a_B + a_F + f * inv2Z0
        if c_p >= 0:
            v_p = _arrival(ci, head, outbuf, hist, nh, c_p, n)
            v_p += a_F if probe_finger else a_B
        else:
            v_p = v_tr
        y_probe += h * v_p
        # 8. record (§12)
        _record_x(out, i, X_ROWS, v_tr, w, y_probe, v_p, F_x, V_x, f, s, v_h + f * inv2Zeff,
                  F_s, vb_s)
        state_out[i] = st
    _carry_out(cs, istate, vb_s, F_s, y_probe, S_VPRED, v_pred, prev)
