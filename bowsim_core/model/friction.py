"""Bow-string friction (spec §5): hyperbolic law, load-line intersections and hysteresis.

Hyperbolic law, closed-form load-line intersections and the McIntyre-Woodhouse hysteresis rule.

Sign conventions (spec §2): f is the friction force on the string along X; s is the sliding
velocity (string contact point minus hair contact point), s < 0 in the Helmholtz flyback.
The load line (§5.2, Eq. L1) is s = s_h + f/(2 Z_c) with the history sliding velocity
s_h = v_h - (v_b + u_h) and 1/Z_c = 1/Z0 (+ 1/Z_t) (+ 1/Z_bL0).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from bowsim_core import jit_cache
from bowsim_core.model import config
from bowsim_core.model.states import FREE, SLIP_BACKWARD, SLIP_FORWARD, STICK

jit_cache.configure()  # before the first cached kernel


def mu(u, mu_s: float, mu_d: float, v0: float):
    """Hyperbolic friction coefficient (spec §5.1).

    Parameters
    ----------
    u : float or ndarray
        Sliding speed |s| >= 0 (m/s).
    mu_s, mu_d : float
        Static and dynamic (limiting) friction coefficients.
    v0 : float
        Velocity scale of the hyperbola (m/s).

    Returns
    -------
    float or ndarray
        mu(u) = mu_d + (mu_s - mu_d) v0 / (v0 + u).
    """
    return mu_d + (mu_s - mu_d) * v0 / (v0 + np.abs(u))


def load_line_impedance(Z0: float, Z_t: float | None = None,
                        Z_bL0: float | None = None) -> float:
    """Load-line impedance Z_c of Eq. (L1): 1/Z_c = 1/Z0 (+ 1/Z_t) (+ 1/Z_bL0).

    Parameters
    ----------
    Z0 : float
        String transverse impedance (N s/m).
    Z_t : float or None
        Torsional surface impedance (N s/m) if torsion is on.
    Z_bL0 : float or None
        Longitudinal hair impedance (N s/m) if the longitudinal hair line is on.

    Returns
    -------
    float
        Z_c (N s/m): 0.421 with torsion, 0.381 with torsion and longitudinal hair (§5.2).
    """
    inv = 1.0 / Z0
    for z in (Z_t, Z_bL0):
        if z is not None:
            inv += 1.0 / z
    return 1.0 / inv


@njit(cache=True, fastmath=config.FASTMATH, inline="always")
def _outer_root(s_h, Z_c, F_eff, mu_s, mu_d, v0):
    """Outer (smaller) root s < 0 of the backward-slip quadratic (spec §5.3), or NaN.

    2 Z_c s^2 - B' s + C = 0 with B' = 2 Z_c (v0 + s_h) + F_eff mu_d and
    C = v0 (2 Z_c s_h + F_eff mu_s); evaluated without cancellation.
    """
    Bp = 2.0 * Z_c * (v0 + s_h) + F_eff * mu_d
    C = v0 * (2.0 * Z_c * s_h + F_eff * mu_s)
    D = Bp * Bp - 8.0 * Z_c * C
    if D < 0.0:
        return np.nan
    sq = np.sqrt(D)
    if Bp > 0.0:
        s = 2.0 * C / (Bp + sq)
    else:
        s = (Bp - sq) / (4.0 * Z_c)
    if s < 0.0:
        return s
    return np.nan


@njit(cache=True, fastmath=config.FASTMATH, inline="always")
def solve_contact(s_h, Z_c, F_eff, prev_state, mu_s, mu_d, v0, forward_slip):
    """Solve the friction junction for one time step (spec §5.3-5.4).

    Parameters
    ----------
    s_h : float
        History sliding velocity v_h - (v_b + u_h) (m/s).
    Z_c : float
        Load-line impedance of Eq. (L1) (N s/m).
    F_eff : float
        Effective normal force (N); F_eff <= 0 gives the free state.
    prev_state : int
        State of the previous step (``bowsim_core.model.states``); FREE counts as STICK.
    mu_s, mu_d, v0 : float
        Hyperbolic friction law (§5.1).
    forward_slip : bool
        If False the slip+ branch does not exist: whenever f_st < -mu_s F_eff the contact is
        held in stick with f = f_st (§5.4, our interpretation [E]).

    Returns
    -------
    f : float
        Friction force on the string along X (N).
    s : float
        Sliding velocity s = s_h + f/(2 Z_c) (m/s); exactly 0 in stick.
    state : int
        STICK, SLIP_BACKWARD, SLIP_FORWARD or FREE.
    """
    if not F_eff > 0.0:
        return 0.0, s_h, FREE
    two_z = 2.0 * Z_c
    f_st = -two_z * s_h
    limit = mu_s * F_eff
    stick_ok = abs(f_st) <= limit
    # outer roots of both branches (NaN where none); forward by symmetry s_h -> -s_h
    s_back = _outer_root(s_h, Z_c, F_eff, mu_s, mu_d, v0)
    s_fwd = np.nan
    if forward_slip:
        s_fwd = -_outer_root(-s_h, Z_c, F_eff, mu_s, mu_d, v0)
    back_ok = not np.isnan(s_back)
    fwd_ok = not np.isnan(s_fwd)

    # hysteresis rule: keep the previous state while its intersection exists
    if prev_state == SLIP_BACKWARD and back_ok:
        return two_z * (s_back - s_h), s_back, SLIP_BACKWARD
    if prev_state == SLIP_FORWARD and fwd_ok:
        return two_z * (s_fwd - s_h), s_fwd, SLIP_FORWARD
    if stick_ok:
        return f_st, 0.0, STICK
    # stick infeasible: exactly one branch has its single valid root (sign of f_st)
    if f_st > 0.0:
        return two_z * (s_back - s_h), s_back, SLIP_BACKWARD
    if forward_slip:
        return two_z * (s_fwd - s_h), s_fwd, SLIP_FORWARD
    return f_st, 0.0, STICK
