"""Slow, obviously correct reference implementations for the jitted kernels of bowsim_core.

Each section belongs to one part of the core; keep them separated.
"""

from __future__ import annotations

import math

import numpy as np

# ============================================================================================
# Friction (spec §5) and body (spec §6.2) references
# ============================================================================================

STICK, SLIP_BACKWARD, SLIP_FORWARD, FREE = 0, 1, 2, 3


def _mu(u, mu_s, mu_d, v0):
    return mu_d + (mu_s - mu_d) * v0 / (v0 + abs(u))


def _branch_outer_root(s_h, Z_c, F, mu_s, mu_d, v0, sign):
    """Outer root of the friction equation on one slip branch, by sampling and bisection.

    Branch sign = -1 is slip- (s < 0, friction +F mu), +1 is slip+ (s > 0). The residual
    g(s) = 2 Z_c (s - s_h) + sign F mu(|s|) is evaluated on a dense grid of the open branch
    half-line; the outer root is the root farthest from s = 0. Returns (root or None, gap):
    ``gap`` is the largest |g| between the grid's extremum and 0 in units of F, so callers
    can recognise near-tangent (ambiguous) cases.
    """

    def g(s):
        return 2.0 * Z_c * (s - s_h) + sign * F * _mu(s, mu_s, mu_d, v0)

    # |s| of any root is below |s_h| + F mu_s/(2 Z_c) + 1; sample densely, geometric near 0
    far = abs(s_h) + F * mu_s / (2.0 * Z_c) + 1.0
    u = np.geomspace(1e-12, far, 40000)
    s = sign * u
    vals = 2.0 * Z_c * (s - s_h) + sign * F * (mu_d + (mu_s - mu_d) * v0 / (v0 + u))
    # outer = farthest from 0: scan from the far end inward for the first sign change
    idx = np.nonzero(np.sign(vals[1:]) != np.sign(vals[:-1]))[0]
    # concave (slip-) / convex (slip+) residual: tangency where its extremum or edge is ~0
    gap = min(abs(np.max(-sign * vals)), abs(vals[0])) / F
    if idx.size == 0:
        return None, gap
    k = idx[-1]
    lo, hi = s[k], s[k + 1]
    glo = g(lo)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        gm = g(mid)
        if gm == 0.0:
            lo = hi = mid
            break
        if (gm > 0) == (glo > 0):
            lo, glo = mid, gm
        else:
            hi = mid
    return 0.5 * (lo + hi), gap


def solve_contact_naive(s_h, Z_c, F_eff, prev_state, mu_s, mu_d, v0, forward_slip):
    """Reference friction solve (spec §5.3-5.4) by brute-force root finding.

    Returns (f, s, state, gap) where ``gap`` (in units of F_eff) measures how close any branch
    is to a tangent intersection, so a test can skip cases the grid cannot decide.
    """
    if F_eff <= 0.0:
        return 0.0, s_h, FREE, math.inf
    f_st = -2.0 * Z_c * s_h
    stick_ok = abs(f_st) <= mu_s * F_eff
    s_b, gap_b = _branch_outer_root(s_h, Z_c, F_eff, mu_s, mu_d, v0, -1.0)
    s_f, gap_f = (None, math.inf)
    if forward_slip:
        s_f, gap_f = _branch_outer_root(s_h, Z_c, F_eff, mu_s, mu_d, v0, +1.0)
    gap = min(gap_b, gap_f)
    prev = STICK if prev_state == FREE else prev_state

    def slip(root, state):
        return 2.0 * Z_c * (root - s_h), root, state, gap

    if prev == SLIP_BACKWARD and s_b is not None:
        return slip(s_b, SLIP_BACKWARD)
    if prev == SLIP_FORWARD and s_f is not None:
        return slip(s_f, SLIP_FORWARD)
    if stick_ok:
        return f_st, 0.0, STICK, gap
    if f_st > 0 and s_b is not None:
        return slip(s_b, SLIP_BACKWARD)
    if f_st < 0 and s_f is not None:
        return slip(s_f, SLIP_FORWARD)
    return f_st, 0.0, STICK, gap  # forward slip disabled: held in stick (§5.4)


def body_response_naive(f_hz, Q, m_kg, theta_deg, fs, Z0, i_x, i_y):
    """Reference bridge junction (spec §6.2) written directly from the formulas, mode by mode.

    Runs the trapezoidal, jointly solved update for input wave sequences i_x, i_y and returns
    the bridge forces and velocities (F_x, F_y, V_x, V_y) as lists.
    """
    h = 1.0 / fs
    th = [math.radians(t) for t in theta_deg]
    modes = []
    for f, q_, m, t in zip(f_hz, Q, m_kg, th, strict=True):
        w = 2 * math.pi * f
        sig = w / (2 * q_)
        wd = w * math.sqrt(1 - 1 / (4 * q_ * q_))
        modes.append({"E": complex(math.exp(-sig * h) * math.cos(wd * h),
                                   math.exp(-sig * h) * math.sin(wd * h)),
                      "g": (h / m) * complex(1.0, sig / wd), "c": math.cos(t),
                      "s": math.sin(t), "m": m, "q": 0j})
    gam = [[0.0, 0.0], [0.0, 0.0]]
    for md in modes:
        gam[0][0] += 0.5 * h * md["c"] ** 2 / md["m"]
        gam[0][1] += 0.5 * h * md["c"] * md["s"] / md["m"]
        gam[1][1] += 0.5 * h * md["s"] ** 2 / md["m"]
    gam[1][0] = gam[0][1]
    A = np.eye(2) + 2 * Z0 * np.array(gam)
    out = ([], [], [], [])
    for ix, iy in zip(i_x, i_y, strict=True):
        vp = np.array([sum(md["q"].real * md["c"] for md in modes),
                       sum(md["q"].real * md["s"] for md in modes)])
        F = np.linalg.solve(A, 2 * Z0 * (np.array([ix, iy]) - vp))
        V = vp + np.array(gam) @ F
        for md in modes:
            md["q"] = md["E"] * (md["q"] + md["g"] * (F[0] * md["c"] + F[1] * md["s"]))
        for lst, v in zip(out, (F[0], F[1], V[0], V[1]), strict=True):
            lst.append(float(v))
    return out


# ============================================================================================
# Physics core I kernel (spec §10): per-sample reference of bowsim_core.kernel
# ============================================================================================


def _sawtooth_naive(t, f0, v_b, beta):
    """w(t) = A (frac((t + P0/2)/P0) - 1/2), A = -v_b/beta (spec §11)."""
    P0 = 1.0 / f0
    x = (t + 0.5 * P0) / P0
    return -v_b / beta * (x - math.floor(x) - 0.5)


def kernel_naive(params, beta, v_b, F, f_drive=None, smoothing_s=0.0):
    """Slow reference of the base model (X string, torsion, rigid or modal_1d body).

    Same algorithm as ``bowsim_core.kernel`` written the plain way: every arrival is a direct
    sum over the dense reflection function (``ReflectionFilter.taps()``) and a full departure
    history; the §11 histories come from the sawtooth formula; the modal_1d bridge is the §6.2
    trapezoidal update mode by mode; the friction is the closed form of
    ``bowsim_core.friction.solve_contact`` run as plain Python (it is checked against a
    brute-force root finder in tests/test_friction.py).

    Returns a dict of arrays named like ``SignalBlock`` fields (X signals only) plus ``state``.
    """
    from bowsim_core.data import load_body_table
    from bowsim_core.friction import solve_contact
    from bowsim_core.reflection import design_one_way, string_filters

    solve = solve_contact.py_func
    s, fr, num, feat = params.string, params.friction, params.numerics, params.features
    fs, h = num.fs, 1.0 / num.fs
    n_steps = len(v_b)
    f_drive = np.zeros(n_steps) if f_drive is None else np.asarray(f_drive, float)
    modal = feat.body != "rigid"
    filt = string_filters(params, beta)
    r_B, r_F = filt["string_bridge"].taps(), filt["string_finger"].taps()
    torsion = feat.torsion
    if torsion:
        r_tB, r_tF = filt["torsion_bridge"].taps(), filt["torsion_finger"].taps()
    x_b, x_p = beta * s.L, num.probe_position
    dist = abs(x_p - x_b)
    probe_finger = x_p > x_b
    r_p = None
    if 2 * dist / s.c0 * fs >= 8:
        stiff = (s.T, s.B, s.m_s) if feat.bending_stiffness else None
        r_p = design_one_way(2 * dist, s.c0, s.Q, fs, num.f_c, s.c0 / (2 * s.L), stiff).taps()
    H = 4096  # history samples before t = 0 (longer than every filter)
    N = H + n_steps
    d_B, d_F, e = np.zeros(N), np.zeros(N), np.zeros(N)
    t_B, t_F = np.zeros(N), np.zeros(N)
    vb0 = float(v_b[0])
    for k in range(H):
        t = (k - H) / fs
        d_B[k] = -_sawtooth_naive(t + 0.5 * beta / s.f0, s.f0, vb0, beta)
        d_F[k] = _sawtooth_naive(t - 0.5 * beta / s.f0, s.f0, vb0, beta)
        e[k] = -d_B[k]

    def conv(r, d, k):  # sum_{j >= 1} r[j] d[k - j]: d[k-1], d[k-2], ..., d[k-r.size+1]
        return float(np.dot(r[1:], d[k - 1:k - r.size:-1]))

    if modal:
        tab = load_body_table(params.body.table)
        c = np.cos(np.radians(tab.theta_deg))
        keep = np.abs(c) >= 1e-6
        f_k, Q_k, m_k = tab.f_hz[keep], tab.Q[keep], tab.m_kg[keep] / c[keep] ** 2
        w_k = 2 * np.pi * f_k
        sig = w_k / (2 * Q_k)
        wd = w_k * np.sqrt(1 - 1 / (4 * Q_k ** 2))
        E = np.exp((-sig + 1j * wd) * h)
        g = h / m_k * (1 + 1j * sig / wd)
        Gam = 0.5 * np.sum(h / m_k)
        q = np.zeros(f_k.size, complex)
    Z0, Zt = s.Z0, s.Z_t
    Zc = 1 / (1 / Z0 + 1 / Zt) if torsion else Z0
    alpha = 1 - math.exp(-1 / (smoothing_s * fs)) if smoothing_s > 0 else 1.0
    vb_s, F_s = vb0, float(F[0])
    prev = STICK
    y = 0.0
    names = ("bow_point_velocity", "torsion_velocity", "probe_velocity_x",
             "probe_displacement_x", "bridge_force_x", "bridge_velocity_x", "friction_force",
             "sliding_velocity", "contact_velocity", "effective_force")
    out = {k: np.zeros(n_steps) for k in names}
    out["state"] = np.zeros(n_steps, np.uint8)
    for n in range(n_steps):
        k = H + n
        vb_s += alpha * (v_b[n] - vb_s)
        F_s += alpha * (F[n] - F_s)
        a_B = conv(r_B, e if modal else d_B, k)
        a_F = conv(r_F, d_F, k)
        b_B = conv(r_tB, t_B, k) if torsion else 0.0
        b_F = conv(r_tF, t_F, k) if torsion else 0.0
        v_h = a_B + a_F + b_B + b_F
        F_eff = max(0.0, F_s)
        f, s_, st = solve(v_h - vb_s, Zc, F_eff, prev, fr.mu_s, fr.mu_d, fr.v0,
                          feat.forward_slip)
        if st == FREE:
            f = f_drive[n]
            s_ = v_h - vb_s + f / (2 * Zc)
        prev = st
        d_B[k] = a_F + f / (2 * Z0)
        d_F[k] = a_B + f / (2 * Z0)
        if torsion:
            t_B[k] = b_F + f / (2 * Zt)
            t_F[k] = b_B + f / (2 * Zt)
        if modal:  # §6.2, 1-D: F = 2 Z0 (i - V_pred)/(1 + 2 Z0 Gamma), V_B = V_pred + Gamma F
            V_pred = float(np.sum(q.real))
            F_x = 2 * Z0 * (d_B[k] - V_pred) / (1 + 2 * Z0 * Gam)
            V_x = V_pred + Gam * F_x
            q = E * (q + g * F_x)
            e[k] = V_x - d_B[k]
        else:
            F_x, V_x = 2 * Z0 * d_B[k], 0.0
        if r_p is not None:
            v_p = conv(r_p, d_F if probe_finger else d_B, k) + (a_F if probe_finger else a_B)
        else:
            v_p = a_B + a_F + f / (2 * Z0)
        y += h * v_p
        vals = (a_B + a_F + f / (2 * Z0), (b_B + b_F + f / (2 * Zt)) if torsion else 0.0, v_p,
                y, F_x, V_x, f, s_, v_h + f / (2 * Zc), F_eff)
        for name, v in zip(names, vals, strict=True):
            out[name][n] = v
        out["state"][n] = st
    return out
