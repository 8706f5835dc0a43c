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
# Physics core I kernel (spec §10): per-sample reference of bowsim_core.model.kernel
# ============================================================================================


def _sawtooth_naive(t, f0, v_b, beta):
    """w(t) = A (frac((t + P0/2)/P0) - 1/2), A = -v_b/beta (spec §11)."""
    P0 = 1.0 / f0
    x = (t + 0.5 * P0) / P0
    return -v_b / beta * (x - math.floor(x) - 0.5)


def kernel_naive(params, beta, v_b, F, f_drive=None, smoothing_s=0.0):
    """Slow reference of the base model (X string, torsion, rigid or modal_1d body).

    Same algorithm as ``bowsim_core.model.kernel`` written the plain way: every arrival is a direct
    sum over the dense reflection function (``ReflectionFilter.taps()``) and a full departure
    history; the §11 histories come from the sawtooth formula; the modal_1d bridge is the §6.2
    trapezoidal update mode by mode; the friction is the closed form of
    ``bowsim_core.model.friction.solve_contact`` run as plain Python (it is checked against a
    brute-force root finder in tests/test_friction.py).

    Returns a dict of arrays named like ``SignalBlock`` fields (X signals only) plus ``state``.
    """
    from bowsim_core.io.data import load_body_table
    from bowsim_core.model.friction import solve_contact
    from bowsim_core.model.reflection import design_one_way, string_filters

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


# ============================================================================================
# Physics core II (spec §7-10): per-sample reference of bowsim_core.model.kernel (every toggle)
# ============================================================================================


class _Line:
    """One waveguide segment written the plain way: a dense reflection function and the full
    departure history it reads (index H + n is step n; zeros before t = 0 unless set)."""

    def __init__(self, filt, size):
        self.r = filt.taps()
        self.d = np.zeros(size)

    def arrival(self, k):  # sum_{j >= 1} r[j] d[k - j]: d[k-1], d[k-2], ..., d[k-r.size+1]
        return float(np.dot(self.r[1:], self.d[k - 1:k - self.r.size:-1]))


class _Modes:
    """Modal junction of spec §6.2 / §9.1 (trapezoidal, joint solve), mode by mode.

    ``Z`` is the 2x2 impedance matrix (2 Z0 I at the bridge, diag(Z_bL0, Z_bt0) at the tip);
    ``step(i)`` returns (F, V) for the 2-vector of inputs i (the waves arriving at the bridge,
    or twice the waves arriving at the tip).
    """

    def __init__(self, f_hz, Q, m_kg, theta_rad, fs, Z):
        h = 1.0 / fs
        self.modes = []
        for f, q_, m, t in zip(f_hz, Q, m_kg, theta_rad, strict=True):
            w = 2 * math.pi * f
            sig = w / (2 * q_)
            wd = w * math.sqrt(1 - 1 / (4 * q_ * q_))
            self.modes.append(dict(E=complex(math.exp(-sig * h) * math.cos(wd * h),
                                             math.exp(-sig * h) * math.sin(wd * h)),
                                   g=(h / m) * complex(1.0, sig / wd), c=math.cos(t),
                                   s=math.sin(t), m=m, q=0j))
        self.Gam = np.zeros((2, 2))
        for md in self.modes:
            u = np.array([md["c"], md["s"]])
            self.Gam += 0.5 * h / md["m"] * np.outer(u, u)
        self.Z = np.asarray(Z, dtype=float)

    def step(self, i):
        V_pred = np.array([sum(md["q"].real * md["c"] for md in self.modes),
                           sum(md["q"].real * md["s"] for md in self.modes)])
        F = np.linalg.solve(np.eye(2) + self.Z @ self.Gam, self.Z @ (np.asarray(i) - V_pred))
        V = V_pred + self.Gam @ F
        for md in self.modes:
            md["q"] = md["E"] * (md["q"] + md["g"] * (F[0] * md["c"] + F[1] * md["s"]))
        return F, V


def _bridge_modes(params):
    """The §6.2 bridge as `_Modes` (None for a rigid one): modal_2d with the table's angles,
    modal_1d with the X-projected masses m / cos^2 theta at theta = 0 (the Y string then sees
    a rigid bridge: V_Y = 0, F_br,Y = 2 Z0 i_Y)."""
    from bowsim_core.io.data import load_body_table

    feat = params.features
    if feat.body == "rigid":
        return None
    tab = load_body_table(params.body.table)
    th, m_k = np.radians(tab.theta_deg), np.asarray(tab.m_kg, float)
    f_k, Q_k = tab.f_hz, tab.Q
    if feat.body == "modal_1d":
        c = np.cos(th)
        keep = np.abs(c) >= 1e-6
        f_k, Q_k, m_k, th = f_k[keep], Q_k[keep], m_k[keep] / c[keep] ** 2, th[keep] * 0
    return _Modes(f_k, Q_k, m_k, th, params.numerics.fs, 2 * params.string.Z0 * np.eye(2))


class _Bow:
    """What lies along the bow and does not depend on beta (spec §7.2-7.3, §8, §9.1): the
    hair lines as `_Line`s (zero before t = 0), the stick-mode tip as `_Modes`, the bilateral
    Y contact (Eq. 7-8) and the longitudinal hair's departures (Eq. 9'-10'). Shared by the
    fixed- and the moving-bow references; every method takes the step n."""

    def __init__(self, params, n_steps):
        from bowsim_core.io.data import load_stick_table
        from bowsim_core.model import config
        from bowsim_core.model.reflection import hair_filters

        feat, hp = params.features, params.hair
        self.dual, self.hair_l, self.stick = (feat.dual_polarization, feat.hair_longitudinal,
                                              feat.stick_modes)
        self.Z0, self.Zbt, self.ZbL = params.string.Z0, hp.Z_bt0, hp.Z_bL0
        filt = hair_filters(params, config.HAIR_ENERGY_WINDOW)
        self.H = max((f.end for f in filt.values()), default=0) + 1
        segs = ("frog", "tip_out", "tip_back") if self.stick else ("frog", "tip")
        self.seg = {f"{kind}_{seg}": _Line(filt[f"hair_{kind}_{seg}"], self.H + n_steps)
                    for kind, on in (("t", self.dual), ("l", self.hair_l)) if on
                    for seg in segs}
        if self.stick:
            tab = load_stick_table(params.stick.table)
            Q = tab.Q if params.stick.Q is None else np.full(len(tab), params.stick.Q)
            self.tip = _Modes(tab.f_hz, Q, tab.m_kg, np.radians(tab.theta_deg),
                              params.numerics.fs,
                              np.diag([self.ZbL if self.hair_l else 0.0,
                                       self.Zbt if self.dual else 0.0]))

    def extend(self, n_steps):
        """Room for n_steps more steps (a fixed-beta run continued by the moving bow)."""
        for line in self.seg.values():
            line.d = np.concatenate([line.d, np.zeros(n_steps)])

    def _legs(self, kind):
        """(frog round trip, the line arriving from the tip, the line leaving toward it)."""
        if self.stick:
            return self.seg[kind + "_frog"], self.seg[kind + "_tip_back"], self.seg[
                kind + "_tip_out"]
        return self.seg[kind + "_frog"], self.seg[kind + "_tip"], self.seg[kind + "_tip"]

    def contact_y(self, n, a_BY, a_FY):
        """Eq. (7)-(8) for the Y arrivals: (V_match, F_fluc), the hair's departures written;
        (0, 0) without dual polarisation."""
        if not self.dual:
            return 0.0, 0.0
        k = self.H + n
        frog, back, out = self._legs("t")
        c_fr, c_tip = frog.arrival(k), back.arrival(k)
        V_Yh, V_bth = a_BY + a_FY, c_fr + c_tip
        V_match = (self.Z0 * V_Yh + self.Zbt * V_bth) / (self.Z0 + self.Zbt)
        F_fluc = 2 * self.Z0 * (V_match - V_Yh)
        frog.d[k] = c_tip - F_fluc / (2 * self.Zbt)
        out.d[k] = c_fr - F_fluc / (2 * self.Zbt)
        return V_match, F_fluc

    def hair_arrivals(self, n):
        """(u_fr, u_tip), zero without the longitudinal hair."""
        if not self.hair_l:
            return 0.0, 0.0
        frog, back, _ = self._legs("l")
        return frog.arrival(self.H + n), back.arrival(self.H + n)

    def hair_departures(self, n, u_fr, u_tip, f):
        """Eq. (9'-10'): the hair takes -f; returns V_bEff - v_b (0 without the hair)."""
        if not self.hair_l:
            return 0.0
        frog, _, out = self._legs("l")
        frog.d[self.H + n] = u_tip - f / (2 * self.ZbL)
        out.d[self.H + n] = u_fr - f / (2 * self.ZbL)
        return u_fr + u_tip - f / (2 * self.ZbL)

    def tip_step(self, n):
        """The stick-mode tip on the one-way legs, Eq. (11') trapezoidal."""
        if not self.stick:
            return
        k = self.H + n
        uL = self.seg["l_tip_out"].arrival(k) if self.hair_l else 0.0
        uT = self.seg["t_tip_out"].arrival(k) if self.dual else 0.0
        _, U = self.tip.step([2 * uL, 2 * uT])
        if self.hair_l:
            self.seg["l_tip_back"].d[k] = U[0] - uL
        if self.dual:
            self.seg["t_tip_back"].d[k] = U[1] - uT


FULL_NAMES = ("bow_point_velocity", "torsion_velocity", "probe_displacement_x",
              "probe_displacement_y", "probe_velocity_x", "probe_velocity_y", "bridge_force_x",
              "bridge_force_y", "bridge_velocity_x", "bridge_velocity_y", "friction_force",
              "sliding_velocity", "contact_velocity", "effective_force",
              "effective_bow_velocity", "fluctuating_force", "match_velocity", "nominal_force",
              "nominal_bow_velocity", "beta")
"""Every float field of ``SignalBlock``, as the references return them."""


def _impedances(params):
    """(Z0, Z_t, Z_eff of (T1), Z_c of the load line (L1))."""
    s, feat = params.string, params.features
    inv_c = 1 / s.Z0 + (1 / s.Z_t if feat.torsion else 0.0)
    return s.Z0, s.Z_t, 1 / inv_c, 1 / (inv_c + (1 / params.hair.Z_bL0 if
                                               feat.hair_longitudinal else 0.0))


def kernel_full_naive(params, beta, v_b, F, f_drive=None, smoothing_s=0.0, keep_state=False):
    """Slow reference of the full model (spec §10 with every toggle of §1.1).

    Written independently of ``bowsim_core.model.kernel``: each segment is a `_Line` (dense taps,
    full history), the bridge and the stick-mode tip are `_Modes` (the §6.2 / §9.1 formulas
    mode by mode with a 2x2 solve), the friction is ``solve_contact`` run as plain Python.
    modal_1d uses the X-projected masses with theta = 0 (Y then sees a rigid bridge: V_Y = 0).

    Returns a dict of arrays named like every ``SignalBlock`` float field plus ``state``; with
    ``keep_state`` also the state at the end (for ``moving_naive(..., fixed=...)``: the `_Bow`,
    the bridge `_Modes`, the carried scalars and every string and torsion departure).
    """
    from bowsim_core.model.friction import solve_contact
    from bowsim_core.model.reflection import design_one_way, string_filters

    solve = solve_contact.py_func
    s, fr, num, feat = params.string, params.friction, params.numerics, params.features
    fs, h = num.fs, 1.0 / num.fs
    n_steps = len(v_b)
    f_drive = np.zeros(n_steps) if f_drive is None else np.asarray(f_drive, float)
    modal, dual, torsion = feat.body != "rigid", feat.dual_polarization, feat.torsion
    filt = dict(string_filters(params, beta))
    x_b, x_p = beta * s.L, num.probe_position
    dist = abs(x_p - x_b)
    probe_finger = x_p > x_b
    if 2 * dist / s.c0 * fs >= 8:
        stiff = (s.T, s.B, s.m_s) if feat.bending_stiffness else None
        filt["probe"] = design_one_way(2 * dist, s.c0, s.Q, fs, num.f_c, s.c0 / (2 * s.L),
                                       stiff)
    H = max(f.end for f in filt.values()) + 1
    size = H + n_steps

    def line(name):
        return _Line(filt[name], size)

    XB, XF = line("string_bridge"), line("string_finger")  # XB reads e_X (modal) or d_B
    vb0 = float(v_b[0])
    for k in range(H):
        t = (k - H) / fs
        d_B0 = -_sawtooth_naive(t + 0.5 * beta / s.f0, s.f0, vb0, beta)
        XB.d[k] = -d_B0 if modal else d_B0
        XF.d[k] = _sawtooth_naive(t - 0.5 * beta / s.f0, s.f0, vb0, beta)
    if torsion:
        TB, TF = line("torsion_bridge"), line("torsion_finger")
    P = line("probe") if "probe" in filt else None
    if P is not None:  # the probe reads the X departures toward it, sawtooth before t = 0
        P.d[:H] = XF.d[:H] if probe_finger else (-XB.d[:H] if modal else XB.d[:H])
    if dual:
        YB, YF = line("string_bridge"), line("string_finger")
        PY = line("probe") if P is not None else None
    bow = _Bow(params, n_steps)
    bridge = _bridge_modes(params)
    Z0, Zt, Zeff, Zc = _impedances(params)
    alpha = 1 - math.exp(-1 / (smoothing_s * fs)) if smoothing_s > 0 else 1.0
    vb_s, F_s = vb0, float(F[0])
    prev = STICK
    y_x = y_y = 0.0
    out = {k: np.zeros(n_steps) for k in FULL_NAMES}
    out["state"] = np.zeros(n_steps, np.uint8)
    deps = np.zeros((6, n_steps))  # d_B, d_F, d_B^Y, d_F^Y, t_B, t_F per step
    for n in range(n_steps):
        k = H + n
        vb_s += alpha * (v_b[n] - vb_s)
        F_s += alpha * (F[n] - F_s)
        a_B, a_F = XB.arrival(k), XF.arrival(k)
        b_B, b_F = (TB.arrival(k), TF.arrival(k)) if torsion else (0.0, 0.0)
        a_BY, a_FY = (YB.arrival(k), YF.arrival(k)) if dual else (0.0, 0.0)
        V_match, F_fluc = bow.contact_y(n, a_BY, a_FY)  # Eq. (7)-(8), before the X friction
        d_BY, d_FY = a_FY + F_fluc / (2 * Z0), a_BY + F_fluc / (2 * Z0)
        if dual:
            YF.d[k] = d_FY
            if not modal:
                YB.d[k] = d_BY
        u_fr, u_tip = bow.hair_arrivals(n)
        # X friction, load line (L1)
        v_h = a_B + a_F + b_B + b_F
        F_eff = max(0.0, F_s + F_fluc)
        s_h = v_h - vb_s - (u_fr + u_tip)
        f, s_, st = solve(s_h, Zc, F_eff, prev, fr.mu_s, fr.mu_d, fr.v0, feat.forward_slip)
        if st == FREE:
            f = f_drive[n]
            s_ = s_h + f / (2 * Zc)
        prev = st
        d_B = a_F + f / (2 * Z0)
        XF.d[k] = a_B + f / (2 * Z0)
        if torsion:
            TB.d[k] = b_F + f / (2 * Zt)
            TF.d[k] = b_B + f / (2 * Zt)
        deps[:, n] = (d_B, XF.d[k], d_BY, d_FY, TB.d[k] if torsion else 0.0,
                      TF.d[k] if torsion else 0.0)
        V_bEff = vb_s + bow.hair_departures(n, u_fr, u_tip, f)
        # bridge
        if modal:
            Fb, Vb = bridge.step([d_B, d_BY])
            XB.d[k] = Vb[0] - d_B
            if dual:
                YB.d[k] = Vb[1] - d_BY
        else:
            XB.d[k] = d_B
            Fb, Vb = (2 * Z0 * d_B, 2 * Z0 * d_BY), (0.0, 0.0)
        bow.tip_step(n)
        # probes
        if P is not None:
            v_px = P.arrival(k) + (a_F if probe_finger else a_B)
            P.d[k] = XF.d[k] if probe_finger else d_B
        else:
            v_px = a_B + a_F + f / (2 * Z0)
        v_py = 0.0
        if dual:
            if PY is not None:
                v_py = PY.arrival(k) + (a_FY if probe_finger else a_BY)
                PY.d[k] = YF.d[k] if probe_finger else d_BY
            else:
                v_py = V_match
        y_x += h * v_px
        y_y += h * v_py
        vals = (a_B + a_F + f / (2 * Z0), (b_B + b_F + f / (2 * Zt)) if torsion else 0.0,
                y_x, y_y, v_px, v_py, Fb[0], Fb[1], Vb[0], Vb[1], f, s_,
                v_h + f / (2 * Zeff), F_eff, V_bEff, F_fluc, V_match, F_s, vb_s, beta)
        for name, v in zip(FULL_NAMES, vals, strict=True):
            out[name][n] = v
        out["state"][n] = st
    if keep_state:
        return out, dict(n=n_steps, beta=beta, bow=bow, bridge=bridge, prev=prev, vb_s=vb_s,
                         F_s=F_s, y_x=y_x, y_y=y_y, deps=deps)
    return out


# ============================================================================================
# Moving bow (spec §4.5): per-sample reference of bowsim_core.model.kernel and .moving
# ============================================================================================


class _StringLine:
    """One string polarisation's bidirectional line (X, or Y with the same end designs as X,
    §7.1), every array dense over the whole run (index B0 + n is step n): the waves arriving
    at the bridge and the nut (``TB``, ``TN``, written by the bow at fractional arrival
    times), the departures toward the bridge (``dB``: the lumped read and the switch back to
    the line), the end-filter inputs (``uB``, ``uN``) and outputs (``FB``, ``FN``)."""

    def __init__(self, size):
        for name in ("TB", "TN", "dB", "uB", "uN", "FB", "FN"):
            setattr(self, name, np.zeros(size))


def moving_naive(params, beta, v_b, F, f_drive=None, smoothing_s=0.0, fixed=None):
    """Slow reference of the moving bow (spec §4.5) for every feature set.

    Written the plain way: every line, end-filter input and end-filter output is a dense
    array over the whole run (index B0 + n is step n, with P pre-roll steps of §11 sawtooth
    departures before t = 0), the fractional positions are recomputed from the spec's
    geometry each step, the fractional-delay weights are the 8-tap table interpolated between
    phases, every end filter is a direct dot product with the dense design of
    ``bowsim_core.model.moving.tables`` (shared, as ``kernel_naive`` shares the string
    filters), the control rate and the cross-fades are written out per step and end, the
    bridge is `_Modes` (`_bridge_modes`: modal_2d with the real angles, solved jointly for X
    and Y), and the friction is ``solve_contact`` run as plain Python. ``beta`` is the raw bow
    position per step (smoothed here, then used one control period late). The string's
    bridge side is a line or lumped (no line: the §4.3.4 pure fractional delay of its round
    trip, sigma_B u(n - 2 beta L f_s / c0) read from the bridge-output history, with the whole
    string's loss in the nut-end filter), chosen per control period from the period's lowest
    beta with the hysteresis of ``config.MOVING_LINE_HYSTERESIS``; the torsional bridge-side
    read is the cubic Lagrange interpolator below 5 samples. With dual polarisation the Y
    string has its own lines (`_StringLine`) with the X end-filter designs, structure and
    switch handling; the hair lines, the Y contact and the stick tip are the `_Bow` of
    ``kernel_full_naive`` (they do not depend on beta).

    ``fixed``: the state of a fixed-beta run of the first k steps (``kernel_full_naive(...,
    keep_state=True)[1]``, same params, the same controls over those steps): the moving bow
    takes it over at step k as ``MovingModel.take_over`` does (lines laid from the last
    string and torsion departures with the bridge passive, designs at the fixed beta, the
    hair, the tip, the modes and the carried scalars continued), and only steps k ... are
    returned. ``v_b``, ``F``, ``f_drive`` and ``beta`` always cover the whole run from step 0.

    Returns a dict of arrays named like every ``SignalBlock`` float field plus ``state``
    (``beta`` the smoothed, delayed bow position used).
    """
    from bowsim_core.model import config
    from bowsim_core.model.friction import solve_contact
    from bowsim_core.model.moving import beta_range, frac_delay_table, tables

    solve = solve_contact.py_func
    s, fr, num, feat = params.string, params.friction, params.numerics, params.features
    fs, h = num.fs, 1.0 / num.fs
    n_total = len(v_b)
    n_first = 0 if fixed is None else fixed["n"]
    beta = np.asarray(beta, float)
    f_drive = np.zeros(n_total) if f_drive is None else np.asarray(f_drive, float)
    modal, torsion, dual = feat.body != "rigid", feat.torsion, feat.dual_polarization
    tab = frac_delay_table()
    nph = tab.shape[0] - 1
    LX, LT = s.L * fs / s.c0, s.L * fs / s.c_t
    lo, hi = beta_range(params)
    b_line = (config.MOVING_MIN_LINE_DELAY + config.MOVING_HOLD_X_BRIDGE_MIN) / (
        config.MOVING_KAPPA_X_BRIDGE * s.L * fs / s.c0)
    M = config.MOVING_CONTROL_PERIOD
    quanta = (config.MOVING_BETA_QUANTUM, config.MOVING_BETA_QUANTUM_NUT,
              config.MOVING_BETA_QUANTUM_NUT)  # string bridge end, string nut end, torsion

    lump = [False]  # the string's bridge-side structure (a list: changed inside functions)

    def delays(b):  # one-way line delays to the virtual ends; 2 D_TB (bowsim_core.model.lines)
        hold_b = config.MOVING_HOLD_X_BRIDGE_MIN + (1 - config.MOVING_KAPPA_X_BRIDGE) * b * LX
        return (0.0 if lump[0] else b * LX - hold_b,
                (1 - b) * LX - config.MOVING_HOLD_X_NUT * LX, 2 * b * LT,
                (1 - b) * LT - config.MOVING_HOLD_T_NUT)

    def weights(p):  # taps at floor(p) - 3 .. floor(p) + 4 for the fractional step p
        fl = math.floor(p)
        x = (p - fl) * nph
        j = min(int(x), nph - 1)
        return int(fl) - 3, tab[j] + (x - j) * (tab[j + 1] - tab[j])

    P = 6000
    B0 = P + config.MOVING_FFT_LENGTH  # array index of step 0 (room for the filters' reach)
    N = B0 + n_total + 1000
    pols = [_StringLine(N) for _ in range(2 if dual else 1)]  # X, then Y
    TTN, uTN, FTN = np.zeros(N), np.zeros(N), np.zeros(N)  # torsion at the nut
    tB = np.zeros(N)  # torsional departures toward the bridge

    def read(arr, p):
        i0, w = weights(p + B0)
        return float(np.dot(w, arr[i0:i0 + 8]))

    def splat(arr, p, v, first=0):  # only into indices >= first
        i0, w = weights(p + B0)
        for t in range(8):
            if i0 + t >= first:
                arr[i0 + t] += w[t] * v

    def read_short(arr, p, n):  # cubic Lagrange on four computed steps around p
        i0 = min(math.floor(p) - 1, n - 4)
        x = p - i0
        w = [-(x - 1) * (x - 2) * (x - 3) / 6, x * (x - 2) * (x - 3) / 2,
             -x * (x - 1) * (x - 3) / 2, x * (x - 1) * (x - 2) / 6]
        return float(np.dot(w, arr[B0 + i0:B0 + i0 + 4]))

    def quant(b, e):
        q = quanta[e]
        return min(max(round(b / q) * q, lo), hi - q)

    def fir(r, u, k):  # sum_{j >= 1} r[j] u[k - j]
        return float(np.dot(r[1:], u[k - 1:k - r.size:-1]))

    # (end-filter input, output, design slot): Y uses the X designs (§7.1)
    ends = [(p_, e) for p_ in pols for e in ("B", "N")]
    ends = [(getattr(p_, "u" + e), getattr(p_, "F" + e), 0 if e == "B" else 1) for p_, e in ends]
    if torsion:
        ends.append((uTN, FTN, 2))
    n_slots = 3 if torsion else 2
    if fixed is None:
        bow, body = _Bow(params, n_total), _bridge_modes(params)
    else:
        bow, body = fixed["bow"], fixed["bridge"]
        bow.extend(n_total - n_first)
    Z0, Zt, Zeff, Zc = _impedances(params)

    def outputs(n, fades):
        """The ends' outputs at step n (inputs up to n - 1), after the control-rate update of
        step n."""
        k = B0 + n
        for u, out_, slot in ends:
            old, new, start = fades[slot]
            if new is None:  # the idle bridge end
                continue
            w = min(1.0, (n - start) / M)
            y_new = fir(new, u, k)
            out_[k] = y_new if w >= 1.0 else fir(old, u, k) + w * (y_new - fir(old, u, k))

    def lines(n, b, dep, live, fades):
        """Write the departures (d_B, d_F, d_B^Y, d_F^Y, t_B, t_F) of step n, run the bridge
        (or, not ``live``, the passive one of the pre-roll) and store the end-filter inputs;
        returns the bridge's (F, V)."""
        k = B0 + n
        dxb, dxf, _, dtf = delays(b)
        i_br = [0.0, 0.0]
        for y, p_ in enumerate(pols):
            if not lump[0]:
                splat(p_.TB, n + dxb, dep[2 * y])
            splat(p_.TN, n + dxf, dep[2 * y + 1])
            p_.dB[k] = dep[2 * y]
            i_br[y] = dep[2 * y] if lump[0] else p_.TB[k]
        if torsion:
            splat(TTN, n + dtf, dep[5])
            tB[k] = dep[4]
        if body is not None and live:
            Fb, Vb = body.step(i_br)
            u_br = (Vb[0] - i_br[0], Vb[1] - i_br[1])
        else:  # rigid (sigma = -1 in the filter) or the modal bridge at rest (e = -i)
            Fb, Vb = (2 * Z0 * i_br[0], 2 * Z0 * i_br[1]), (0.0, 0.0)
            u_br = (-i_br[0], -i_br[1]) if modal else tuple(i_br)
        for y, p_ in enumerate(pols):
            p_.uB[k], p_.uN[k] = u_br[y], p_.TN[k]
        uTN[k] = TTN[k]
        return Fb, Vb

    def design_taps(e, b):  # the string's bridge end is idle (None) while lumped
        if lump[0] and e == 0:
            return None
        return tables(params).taps(e, b, lump[0] and e < 2)  # as the loop installs them

    b0 = float(beta[0]) if fixed is None else float(fixed["beta"])
    vb0 = float(v_b[0])
    lump[0] = b0 < b_line
    design = [quant(b0, e) for e in range(n_slots)]
    fades = []  # per slot: (old taps, new taps, step at which the fade started)
    for e in range(n_slots):
        r = design_taps(e, design[e])
        fades.append((r, r, -(10 ** 9)))
    for m in range(n_first - P, n_first):  # lay the departures before the first step
        if m >= 0:  # the fixed-beta run's (take-over)
            dep = fixed["deps"][:, m]
        else:  # §11: sawtooth X departures for t < 0
            t = m / fs
            dep = np.zeros(6)
            dep[0] = -_sawtooth_naive(t + 0.5 * b0 / s.f0, s.f0, vb0, b0)
            dep[1] = _sawtooth_naive(t - 0.5 * b0 / s.f0, s.f0, vb0, b0)
        outputs(m, fades)
        lines(m, b0, dep, False, fades)
    alpha = 1 - math.exp(-1 / (smoothing_s * fs)) if smoothing_s > 0 else 1.0
    b_used = np.full(n_total + M, b0)  # smoothed beta, used one control period late
    b_s = b0
    for n in range(n_first, n_total):
        b_s += alpha * (beta[n] - b_s)
        b_used[n + M] = b_s
    if fixed is None:
        vb_s, F_s, prev, y_x, y_y = vb0, float(F[0]), STICK, 0.0, 0.0
    else:
        vb_s, F_s, prev, y_x, y_y = (fixed[k] for k in ("vb_s", "F_s", "prev", "y_x", "y_y"))
    n_out = n_total - n_first
    out = {k: np.zeros(n_out) for k in FULL_NAMES}
    out["state"] = np.zeros(n_out, np.uint8)
    sigma_B = 1.0 if modal else -1.0
    for n in range(n_first, n_total):
        vb_s += alpha * (v_b[n] - vb_s)
        F_s += alpha * (F[n] - F_s)
        b_s = b_used[n]
        if n % M == 0:  # control rate: the bridge side's structure, then the redesigns
            low = b_used[n:n + M].min()
            edge = b_line * (1 + config.MOVING_LINE_HYSTERESIS) if lump[0] else b_line
            if (low < edge) != lump[0]:
                lump[0] = not lump[0]
                for e in (0, 1):  # both string ends, designed anew without a fade
                    design[e] = quant(b_s, e)
                    r = design_taps(e, design[e])
                    fades[e] = (r, r, -(10 ** 9))
                k = B0 + n
                for p_ in pols:
                    if lump[0]:  # the line's content is dropped
                        p_.TB[k:] = 0.0
                        continue
                    # the last departures are laid into the line again (steps >= n)
                    dxb = delays(b_s)[0]
                    back = math.ceil(dxb) + 4
                    for m in range(n - back, n):
                        splat(p_.TB, m + dxb, p_.dB[B0 + m], first=k)
                    for m in range(n - back, n + 1):  # the outputs the first reads touch
                        p_.FB[B0 + m] = fir(fades[0][1], p_.uB, B0 + m)
            for e in range(n_slots):
                old, new, start = fades[e]
                fades[e] = (new, new, start)
                if quant(b_s, e) != design[e]:
                    design[e] = quant(b_s, e)
                    fades[e] = (new, design_taps(e, design[e]), n)
        outputs(n, fades)
        dxb, dxf, dtb2, dtf = delays(b_s)
        a = []  # (a_B, a_F) per polarisation
        for p_ in pols:
            if lump[0]:  # §4.3.4 pure (fractional) delay of the whole bridge-side round trip
                a_B = sigma_B * read(p_.uB, n - 2 * b_s * LX)
            else:
                a_B = read(p_.FB, n - dxb)
            a.append((a_B, read(p_.FN, n - dxf)))
        (a_B, a_F), (a_BY, a_FY) = a[0], (a[1] if dual else (0.0, 0.0))
        if torsion:
            b_B = -read(tB, n - dtb2) if dtb2 >= 5 else -read_short(tB, n - dtb2, n)
        else:
            b_B = 0.0
        b_F = read(FTN, n - dtf) if torsion else 0.0
        # probes at x_p on the nut-side lines, clear of the bow: both travelling waves there
        P_x = num.probe_position * fs / s.c0
        d_p = LX - config.MOVING_HOLD_X_NUT * LX - P_x
        on_line = (P_x - b_s * LX >= config.MOVING_PROBE_MIN_GAP
                   and d_p >= config.MOVING_MIN_LINE_DELAY)
        v_p = [read(p_.TN, n + d_p) + read(p_.FN, n - d_p) for p_ in pols] if on_line else None
        V_match, F_fluc = bow.contact_y(n, a_BY, a_FY)  # Eq. (7)-(8), before the X friction
        u_fr, u_tip = bow.hair_arrivals(n)
        v_h = a_B + a_F + b_B + b_F
        F_eff = max(0.0, F_s + F_fluc)
        s_h = v_h - vb_s - (u_fr + u_tip)
        f, s_, st = solve(s_h, Zc, F_eff, prev, fr.mu_s, fr.mu_d, fr.v0, feat.forward_slip)
        if st == FREE:
            f = f_drive[n]
            s_ = s_h + f / (2 * Zc)
        prev = st
        g, gY = f / (2 * Z0), F_fluc / (2 * Z0)
        V_bEff = vb_s + bow.hair_departures(n, u_fr, u_tip, f)
        Fb, Vb = lines(n, b_s, (a_F + g, a_B + g, a_FY + gY, a_BY + gY, b_F + f / (2 * Zt),
                                b_B + f / (2 * Zt)), True, fades)
        bow.tip_step(n)
        if v_p is None:  # the bow-point velocity (X) and V_match (Y)
            v_p = [a_B + a_F + g, V_match]
        v_px, v_py = v_p[0], (v_p[1] if dual else 0.0)
        y_x += h * v_px
        y_y += h * v_py
        vals = (a_B + a_F + g, (b_B + b_F + f / (2 * Zt)) if torsion else 0.0, y_x, y_y, v_px,
                v_py, Fb[0], Fb[1], Vb[0], Vb[1], f, s_, v_h + f / (2 * Zeff), F_eff, V_bEff,
                F_fluc, V_match, F_s, vb_s, b_s)
        for name, v in zip(FULL_NAMES, vals, strict=True):
            out[name][n - n_first] = v
        out["state"][n - n_first] = st
    return out
