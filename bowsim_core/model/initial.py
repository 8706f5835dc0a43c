"""Initial conditions: the §11 "proper sawtooth" and ``rest``.

The sawtooth is ideal Helmholtz motion at t = 0, mid-stick; ``rest`` has every wave, mode and
line at rest (an attack from a string at rest, issue 18).
"""

from __future__ import annotations

import numpy as np

from bowsim_core.errors import ParameterError

SAWTOOTH, REST = "sawtooth", "rest"
INITIAL_CONDITIONS = (SAWTOOTH, REST)
"""The initial conditions of a run (`Simulator`'s ``initial``)."""


def check_initial(initial: object) -> str:
    """Return ``initial`` if it is one of `INITIAL_CONDITIONS`, else raise a ParameterError.

    The error names ``initial``.
    """
    if initial not in INITIAL_CONDITIONS:
        raise ParameterError("initial", initial, " or ".join(map(repr, INITIAL_CONDITIONS)),
                             message=f"initial = {initial!r} is not one of "
                             + ", ".join(INITIAL_CONDITIONS))
    return str(initial)


def sawtooth_w(t, P0: float, v_b: float, beta: float):
    """Travelling sawtooth w(t) = A (frac((t + P0/2)/P0) - 1/2), A = -v_b/beta (spec §11).

    Parameters
    ----------
    t : float or ndarray
        Time (s).
    P0 : float
        Nominal string period 1/f0 (s).
    v_b : float
        Bow speed (m/s).
    beta : float
        Bow position (fraction of L).

    Returns
    -------
    float or ndarray
        Velocity wave (m/s).
    """
    x = (np.asarray(t, dtype=np.float64) + 0.5 * P0) / P0
    return (-v_b / beta) * (x - np.floor(x) - 0.5)


def sawtooth_departures(n, fs: float, f0: float, v_b: float, beta: float):
    """X departures at steps n < 0 that put the string in ideal Helmholtz motion (spec §11).

    d_B(t) = -w(t + beta P0/2), d_F(t) = +w(t - beta P0/2); the modal bridge's outgoing wave
    is e(t) = -d_B(t) (the body starts at rest). With these histories the bow-point velocity
    v_tr = a_B + a_F is v_b for a fraction 1 - beta of the period and -v_b (1 - beta)/beta
    for the rest, and t = 0 lies in the middle of a stick phase.

    Parameters
    ----------
    n : int ndarray
        Step indices (negative), t = n / fs.
    fs : float
        Internal sample rate (Hz).
    f0 : float
        Nominal fundamental (Hz), P0 = 1/f0.
    v_b, beta : float
        Bow speed (m/s) and bow position of the run.

    Returns
    -------
    d_B, d_F : ndarray
        Departure waves toward the bridge and toward the nut (m/s).
    """
    t = np.asarray(n, dtype=np.float64) / fs
    P0 = 1.0 / f0
    d_B = -sawtooth_w(t + 0.5 * beta * P0, P0, v_b, beta)
    d_F = sawtooth_w(t - 0.5 * beta * P0, P0, v_b, beta)
    return d_B, d_F


def start_departures(initial: str, n, fs: float, f0: float, v_b: float, beta: float):
    """Return the X departures (d_B, d_F) at steps n < 0 for ``initial`` (m/s).

    They are the §11 sawtooth of `sawtooth_departures`, or zeros for ``rest``.
    """
    if initial == REST:
        zeros = np.zeros(np.shape(n))
        return zeros, zeros.copy()
    return sawtooth_departures(n, fs, f0, v_b, beta)
