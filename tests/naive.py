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
