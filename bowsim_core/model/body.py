"""Body (bridge) model: modal admittance and the time-domain junction.

Modal admittance (spec §6.1) and the trapezoidal, jointly solved time-domain junction (§6.2).

Mode k has frequency f_k, quality factor Q_k, effective mass m_k along its own direction and
angle theta_k from +X toward +Y. Each mode carries a complex modal velocity q_k. With
sigma_k = omega_k/(2 Q_k), omega_dk = omega_k sqrt(1 - 1/(4 Q_k^2)), s_k = -sigma_k + i omega_dk:

    E_k = exp(s_k h),   g_k = (h/m_k)(1 + i sigma_k/omega_dk)            (corrected gain, §13.2)
    Gamma = 1/2 sum_k (h/m_k) [cos^2, cos sin; cos sin, sin^2]
    M = (I + 2 Z0 Gamma)^-1 2 Z0

Per step, with the waves i = (i_X, i_Y) arriving at the bridge:
V_pred = (Re sum q_k cos, Re sum q_k sin); F = M (i - V_pred); V_B = V_pred + Gamma F;
q_k <- E_k (q_k + g_k (F_X cos + F_Y sin)). The caller forms e = V_B - i (Eq. 2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from bowsim_core import jit_cache
from bowsim_core.errors import ParameterError
from bowsim_core.io.data import ModalTable
from bowsim_core.model import config

jit_cache.configure()  # before the first cached kernel

__all__ = ["admittance", "ModalBody", "body_step", "body_drive", "impulse_response"]

_MODES = ("modal_1d", "modal_2d")


def _check_mode(mode: str) -> None:
    if mode not in _MODES:
        raise ParameterError("mode", mode, "one of " + ", ".join(_MODES))


def _check_positive(name: str, value: float) -> None:
    if not (np.isfinite(value) and value > 0):
        raise ParameterError(name, value, "(0, inf)")


def admittance(f_hz, table: ModalTable, mode: str = "modal_2d"):
    """Driving-point admittance matrix of the modal body at the bridge, Eq. (1').

    G_k(omega) = i omega / (m_k (omega_k^2 - omega^2 + i omega omega_k/Q_k)) (e^{+i omega t},
    Re G_k >= 0; the seed's Eq. (1) has the opposite damping sign, §13.1), and
    Y_xx = sum cos^2 G_k, Y_yy = sum sin^2 G_k, Y_xy = Y_yx = sum cos sin G_k.

    Parameters
    ----------
    f_hz : float or ndarray
        Frequencies (Hz).
    table : ModalTable
        Body modes.
    mode : {"modal_2d", "modal_1d"}
        ``modal_1d`` keeps only X with the X-projected masses m/cos^2 theta (theta -> 0):
        Y_xx is unchanged, Y_yy = Y_xy = 0.

    Returns
    -------
    (Y_xx, Y_yy, Y_xy) : complex ndarrays shaped like ``f_hz`` (s/kg).
    """
    _check_mode(mode)
    f = np.asarray(f_hz, dtype=np.float64)
    w = 2.0 * np.pi * f[..., None]
    wk = 2.0 * np.pi * table.f_hz
    G = 1j * w / (table.m_kg * (wk ** 2 - w ** 2 + 1j * w * wk / table.Q))
    c, s = np.cos(table.theta_rad), np.sin(table.theta_rad)
    Y_xx = G @ (c * c)
    if mode == "modal_1d":
        zero = np.zeros_like(Y_xx)
        return Y_xx, zero, zero.copy()
    return Y_xx, G @ (s * s), G @ (c * s)


@dataclass(frozen=True, eq=False)
class ModalBody:
    """Discrete modal body at sample rate fs, ready for :func:`body_step` (§6.2).

    Attributes
    ----------
    E, g : complex128 ndarray
        Per-mode pole factor exp(s_k h) and corrected force gain (h/m_k)(1 + i sigma_k/omega_dk).
    cos_t, sin_t : float64 ndarray
        Mode direction cosines (1 and 0 for ``modal_1d``).
    m : float64 ndarray
        Modal masses used (X-projected m/cos^2 theta for ``modal_1d``) (kg).
    Gamma, M : float64 (2, 2) ndarray
        Half-jump matrix Gamma and junction matrix M = (I + 2 Z0 Gamma)^-1 2 Z0 (bridge) or
        (I + Z Gamma)^-1 Z with Z = diag(Z_bL0, Z_bt0) (stick tip).
    fs, Z0 : float
        Sample rate (Hz) and string impedance (N s/m; 0 for the stick tip).
    mode : str
        ``"modal_1d"``, ``"modal_2d"`` or ``"stick"`` (:meth:`from_stick_table`).
    """

    E: np.ndarray
    g: np.ndarray
    cos_t: np.ndarray
    sin_t: np.ndarray
    m: np.ndarray
    Gamma: np.ndarray
    M: np.ndarray
    fs: float
    Z0: float
    mode: str

    @classmethod
    def from_table(cls, table: ModalTable, fs: float, Z0: float,
                   mode: str = "modal_1d") -> ModalBody:
        """Discretise a mode table (§6.2).

        :param table: body modes.
        :param fs: sample rate (Hz).
        :param Z0: string impedance (N s/m); the factor 2 Z0 is the playing length plus the
            semi-infinite afterlength.
        :param mode: ``"modal_1d"`` (X only, masses m/cos^2 theta; modes with
            |cos theta| < 1e-6 are dropped) or ``"modal_2d"``.
        """
        _check_mode(mode)
        _check_positive("Z0", Z0)
        th = table.theta_rad
        c, s, m = np.cos(th), np.sin(th), np.asarray(table.m_kg, dtype=np.float64)
        f, Q = np.asarray(table.f_hz, dtype=np.float64), np.asarray(table.Q, dtype=np.float64)
        if mode == "modal_1d":
            keep = np.abs(c) >= config.MODAL_1D_COS_MIN
            f, Q, m = f[keep], Q[keep], m[keep] / c[keep] ** 2
            c, s = np.ones(m.size), np.zeros(m.size)
        return cls._discretise(f, Q, m, c, s, fs, 2.0 * Z0 * np.eye(2), Z0, mode)

    @classmethod
    def from_stick_table(cls, table: ModalTable, fs: float, Z_bL0: float, Z_bt0: float,
                         Q: float | None = None) -> ModalBody:
        """Discretise the bow-stick modes at the tip, trapezoidal form of §9.1.

        Then ``M = (I + Z Gamma_b)^-1 Z`` with Z = diag(Z_bL0, Z_bt0), and :func:`body_step`
        called with ``i = (2 u_L^in, 2 u_T^in)`` returns the tip forces F = (F_L, F_T) and the
        tip velocities U = (U_L, U_T); the waves leaving the tip are u^out = U - u^in. The
        angle theta_b is measured from the hair's longitudinal direction (+X) toward +Y.

        :param table: stick modes.
        :param fs: sample rate (Hz).
        :param Z_bL0: longitudinal hair impedance (N s/m); 0 if that hair line is off.
        :param Z_bt0: transverse hair impedance (N s/m); 0 if that hair line is off.
        :param Q: quality factor for every mode (10 in play, 30 free); None keeps the table's.
        """
        for name, z in (("Z_bL0", Z_bL0), ("Z_bt0", Z_bt0)):
            if not (np.isfinite(z) and z >= 0):
                raise ParameterError(name, z, "[0, inf)")
        if Q is not None:
            _check_positive("Q", Q)
        th = table.theta_rad
        m = np.asarray(table.m_kg, dtype=np.float64)
        Qs = np.full(m.size, float(Q)) if Q is not None else np.asarray(table.Q, np.float64)
        return cls._discretise(np.asarray(table.f_hz, dtype=np.float64), Qs, m, np.cos(th),
                               np.sin(th), fs, np.diag([float(Z_bL0), float(Z_bt0)]), 0.0,
                               "stick")

    @classmethod
    def _discretise(cls, f, Q, m, c, s, fs, Zmat, Z0, mode) -> ModalBody:
        _check_positive("fs", fs)
        h = 1.0 / fs
        wk = 2.0 * np.pi * f
        sig = wk / (2.0 * Q)
        wd = wk * np.sqrt(1.0 - 1.0 / (4.0 * Q * Q))
        E = np.exp((-sig + 1j * wd) * h)
        g = (h / m) * (1.0 + 1j * sig / wd)
        Gamma = 0.5 * np.array([[np.sum(h * c * c / m), np.sum(h * c * s / m)],
                                [np.sum(h * c * s / m), np.sum(h * s * s / m)]])
        M = np.linalg.solve(np.eye(2) + Zmat @ Gamma, Zmat)
        arrays = dict(E=E.astype(np.complex128), g=g.astype(np.complex128),
                      cos_t=np.ascontiguousarray(c, dtype=np.float64),
                      sin_t=np.ascontiguousarray(s, dtype=np.float64),
                      m=np.ascontiguousarray(m), Gamma=Gamma, M=M)
        for a in arrays.values():
            a.setflags(write=False)
        return cls(fs=float(fs), Z0=float(Z0), mode=mode, **arrays)

    def new_state(self) -> np.ndarray:
        """Zero modal velocities q (complex128, one per mode)."""
        return np.zeros(self.E.size, dtype=np.complex128)


@njit(cache=True, fastmath=config.FASTMATH)
def _predict(q, cos_t, sin_t):
    vx = 0.0
    vy = 0.0
    for k in range(q.size):
        vx += q[k].real * cos_t[k]
        vy += q[k].real * sin_t[k]
    return vx, vy


@njit(cache=True, fastmath=config.FASTMATH)
def _advance(q, E, g, cos_t, sin_t, F_x, F_y):
    for k in range(q.size):
        q[k] = E[k] * (q[k] + g[k] * (F_x * cos_t[k] + F_y * sin_t[k]))


@njit(cache=True, fastmath=config.FASTMATH)
def body_step(q, E, g, cos_t, sin_t, M, Gamma, i_x, i_y):
    """One step of the bridge junction (§6.2, trapezoidal joint solve); updates ``q`` in place.

    Parameters
    ----------
    q : complex128 ndarray
        Modal velocities (m/s), modified in place.
    E, g, cos_t, sin_t, M, Gamma : ndarray
        From :class:`ModalBody`.
    i_x, i_y : float
        Velocity waves arriving at the bridge this step (m/s); i_y = 0 for ``modal_1d``.

    Returns
    -------
    F_x, F_y : float
        Bridge force F_br (N), = 2 Z0 (i - V_B).
    V_x, V_y : float
        Bridge velocity V_B (m/s). The wave leaving the bridge is e = V_B - i.
    """
    vx, vy = _predict(q, cos_t, sin_t)
    dx = i_x - vx
    dy = i_y - vy
    F_x = M[0, 0] * dx + M[0, 1] * dy
    F_y = M[1, 0] * dx + M[1, 1] * dy
    V_x = vx + Gamma[0, 0] * F_x + Gamma[0, 1] * F_y
    V_y = vy + Gamma[1, 0] * F_x + Gamma[1, 1] * F_y
    _advance(q, E, g, cos_t, sin_t, F_x, F_y)
    return F_x, F_y, V_x, V_y


@njit(cache=True, fastmath=config.FASTMATH)
def body_drive(q, E, g, cos_t, sin_t, Gamma, F_x, F_y, V_x, V_y):
    """Drive the string-decoupled body with given forces (N); bridge velocities into V_x, V_y.

    The same update as :func:`body_step` with F prescribed: V_B = V_pred + Gamma F.
    """
    for n in range(F_x.size):
        vx, vy = _predict(q, cos_t, sin_t)
        V_x[n] = vx + Gamma[0, 0] * F_x[n] + Gamma[0, 1] * F_y[n]
        V_y[n] = vy + Gamma[1, 0] * F_x[n] + Gamma[1, 1] * F_y[n]
        _advance(q, E, g, cos_t, sin_t, F_x[n], F_y[n])


def impulse_response(body: ModalBody, n: int, axis: str = "x") -> tuple[np.ndarray, np.ndarray]:
    """Bridge velocity after a force impulse F[0] = 1/h along ``axis`` (string decoupled).

    Y_d(omega) = h sum_n V[n] exp(-i omega n h) is then the discrete admittance (§16 item 4).

    :param body: the discretised body.
    :param n: number of samples.
    :param axis: ``"x"`` or ``"y"``.
    :returns: (V_x, V_y), each of length n (m/s).
    """
    if axis not in ("x", "y"):
        raise ParameterError("axis", axis, "'x' or 'y'")
    F_x, F_y = np.zeros(n), np.zeros(n)
    (F_x if axis == "x" else F_y)[0] = body.fs
    V_x, V_y = np.empty(n), np.empty(n)
    body_drive(body.new_state(), body.E, body.g, body.cos_t, body.sin_t, body.Gamma, F_x, F_y,
               V_x, V_y)
    return V_x, V_y
