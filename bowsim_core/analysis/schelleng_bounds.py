"""Schelleng bounds (spec §15.2): analytic F_max and F_min, and their extraction from a map.

Analytic forms, SI units throughout (forces in N, impedances in N s/m, speeds in m/s):

* F_max (Schelleng)       2 Z v_b / (β Δμ)
* F_max (hyperbolic law)  (2 Z / Δμ)(v_b / β + v0)
* F_min (Schelleng)       Z0² v_b / (2 R β² Δμ)
* F_min (Woodhouse 1993)  [2 v_b Z0² / (π² β² Δμ)] · S,
  S = max_t Σ_n Re{[1 − (−1)ⁿ e^{i n ω0 t}] Y_xx(n ω0)} / n²

Design notes: docs/modules.md (`bowsim_core/analysis/schelleng_bounds.py`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from bowsim_core.errors import ParameterError
from bowsim_core.model.states import REGIME_CODE

__all__ = [
    "GridBounds",
    "analytic_bounds",
    "body_harmonic_admittance",
    "Slope",
    "extract_bounds",
    "f_max_hyperbolic",
    "f_max_schelleng",
    "f_min_schelleng",
    "f_min_woodhouse",
    "fit_slope",
    "harmonic_admittance",
    "r_equivalent",
    "woodhouse_sum",
    "F_MAX_SLOPE_BETA_MAX",
]

F_MAX_SLOPE_BETA_MAX = 0.125
"""The F_max slope is fitted over columns with β ≤ this (spec §15.2)."""
WOODHOUSE_T_POINTS = 16384
"""Points per period on which max_t of the Woodhouse sum is searched."""


def f_max_schelleng(beta, Z, v_b, delta_mu):
    """Schelleng's maximum bow force 2 Z v_b / (β Δμ) [N] (spec §15.2; Euphonics §9.3.1).

    Parameters
    ----------
    beta : float or ndarray
        Relative bow position β.
    Z : float
        Impedance seen by the bow [N s/m]: Z0 (Schelleng), Z_eff or Z_c (torsion, hair).
    v_b : float
        Bow speed [m/s].
    delta_mu : float
        μ_s − μ_d.
    """
    return 2.0 * Z * v_b / (np.asarray(beta) * delta_mu)


def f_max_hyperbolic(beta, Z, v_b, delta_mu, v0):
    """Maximum bow force for the hyperbolic friction law, (2Z/Δμ)(v_b/β + v0) [N] (§15.2).

    ``v0`` is the friction-curve velocity scale [m/s]; other parameters as in
    :func:`f_max_schelleng`.
    """
    return 2.0 * Z / delta_mu * (v_b / np.asarray(beta) + v0)


def f_min_schelleng(beta, R, Z0, v_b, delta_mu):
    """Schelleng's minimum bow force Z0² v_b / (2 R β² Δμ) [N] for a dashpot bridge (§15.2).

    ``R`` is the bridge resistance [N s/m], ``Z0`` the string impedance [N s/m].
    """
    return Z0**2 * v_b / (2.0 * R * np.asarray(beta) ** 2 * delta_mu)


def harmonic_admittance(admittance, f0: float, f_c: float) -> np.ndarray:
    """Y_xx at the harmonics n f0, n = 1 … ⌊f_c/f0⌋ [s/kg].

    ``admittance`` is a callable taking frequencies [Hz] (ndarray) and returning complex
    Y_xx [s/kg] (e.g. a closure over ``bowsim_core.model.body.admittance``).
    """
    if not (f0 > 0 and f_c >= f0):
        raise ParameterError("f_c", f_c, f"[f0 = {f0:g}, inf) Hz")
    n = np.arange(1, int(math.floor(f_c / f0)) + 1)
    return np.asarray(admittance(n * f0), dtype=np.complex128)


def woodhouse_sum(Y_n) -> float:
    """Return the max over t of Σ_n Re{[1 − (−1)ⁿ e^{i n ω0 t}] Y_n} / n² [s/kg] (Woodhouse 1993).

    Parameters
    ----------
    Y_n : array_like of complex, shape (n_max,)
        Bridge admittance Y_xx at n ω0, n = 1 … n_max [s/kg].

    Notes
    -----
    The t-dependent part is a trigonometric polynomial in θ = ω0 t; it is evaluated on
    ``WOODHOUSE_T_POINTS`` points of one period by one inverse FFT.
    """
    Y = np.asarray(Y_n, dtype=np.complex128)
    if Y.ndim != 1 or Y.size == 0 or not np.all(np.isfinite(Y)):
        raise ParameterError("Y_n", f"array of shape {Y.shape}", "1-D, finite, non-empty")
    n = np.arange(1, Y.size + 1)
    M = max(WOODHOUSE_T_POINTS, 4 * (Y.size + 1))
    c = np.zeros(M, dtype=np.complex128)
    c[1 : Y.size + 1] = (-1.0) ** n * Y / n**2
    oscill = (np.fft.ifft(c) * M).real  # Re Σ c_n e^{i n θ_j}
    return float(np.sum(Y.real / n**2) - oscill.min())


def r_equivalent(Y_n) -> float:
    """Equivalent Schelleng resistance R_equiv = π² / (4 · woodhouse_sum(Y_n)) [N s/m]."""
    return math.pi**2 / (4.0 * woodhouse_sum(Y_n))


def f_min_woodhouse(beta, Y_n, Z0, v_b, delta_mu):
    """Minimum bow force from a bridge admittance (Woodhouse 1993; Euphonics §9.4.2) [N].

    Parameters
    ----------
    beta : float or ndarray
        Relative bow position β.
    Y_n : array_like of complex
        Y_xx at the harmonics up to the low-pass cut-off (:func:`harmonic_admittance`).
    Z0 : float
        String impedance [N s/m].
    v_b : float
        Bow speed [m/s].
    delta_mu : float
        μ_s − μ_d.
    """
    return (2.0 * v_b * Z0**2 / (math.pi**2 * np.asarray(beta) ** 2 * delta_mu)
            * woodhouse_sum(Y_n))


@dataclasses.dataclass(frozen=True)
class Slope:
    """A least-squares fit ln F = slope · ln β + intercept over ``n`` resolved columns."""

    slope: float
    intercept: float
    n: int


@dataclasses.dataclass(frozen=True)
class GridBounds:
    """Per-column Helmholtz band of a labelled map (spec §15.2).

    Attributes
    ----------
    betas, forces : ndarray
        The grid, shapes (n_β,) and (n_F,).
    j_lo, j_hi : ndarray of int, shape (n_β,)
        First and last force index of the largest contiguous Helmholtz run; a column with no
        Helmholtz cell has j_lo = n_F and j_hi = −1.
    F_min, F_max : ndarray, shape (n_β,)
        Geometric midpoints of the band edges [N]; NaN where unresolved (the band reaches the
        grid edge, or there is no Helmholtz cell).
    f_max_slope, f_min_slope : Slope
        Fits over the resolved columns (F_max only over β ≤ 0.125).
    """

    betas: np.ndarray
    forces: np.ndarray
    j_lo: np.ndarray
    j_hi: np.ndarray
    F_min: np.ndarray
    F_max: np.ndarray
    f_max_slope: Slope
    f_min_slope: Slope


def fit_slope(betas, F) -> Slope:
    """Least-squares slope of ln F against ln β over the finite entries of F.

    Returns NaN slope and intercept if fewer than two columns are resolved.
    """
    betas, F = np.asarray(betas, float), np.asarray(F, float)
    ok = np.isfinite(F)
    if np.count_nonzero(ok) < 2:
        return Slope(math.nan, math.nan, int(np.count_nonzero(ok)))
    slope, intercept = np.polyfit(np.log(betas[ok]), np.log(F[ok]), 1)
    return Slope(float(slope), float(intercept), int(np.count_nonzero(ok)))


def _largest_run(is_h: np.ndarray) -> tuple[int, int]:
    """(j_lo, j_hi) of the longest run of True (ties: the lower run); (n, −1) if none."""
    best, best_len, start = (is_h.size, -1), 0, None
    for j, h in enumerate(np.append(is_h, False)):
        if h and start is None:
            start = j
        elif not h and start is not None:
            if j - start > best_len:  # strictly longer: ties keep the lower run
                best_len, best = j - start, (start, j - 1)
            start = None
    return best


def extract_bounds(codes, betas, forces) -> GridBounds:
    """F_min, F_max, j_lo and j_hi per column, and the slopes, from a labelled grid (§15.2).

    Parameters
    ----------
    codes : array_like of int, shape (n_β, n_F)
        Regime codes (``REGIME_CODE``), ``codes[i, j]`` for β_i and F_j.
    betas : array_like, shape (n_β,)
        Increasing β values.
    forces : array_like, shape (n_F,)
        Increasing bow forces [N].
    """
    codes = np.asarray(codes)
    betas, forces = np.asarray(betas, float), np.asarray(forces, float)
    if codes.shape != (betas.size, forces.size):
        raise ParameterError("codes", f"shape {codes.shape}",
                             f"shape (n_beta, n_F) = {(betas.size, forces.size)}")
    n_F = forces.size
    j_lo = np.empty(betas.size, dtype=int)
    j_hi = np.empty(betas.size, dtype=int)
    F_min = np.full(betas.size, math.nan)
    F_max = np.full(betas.size, math.nan)
    for i in range(betas.size):
        j_lo[i], j_hi[i] = _largest_run(codes[i] == REGIME_CODE["helmholtz"])
        if j_hi[i] < 0:
            continue
        if j_lo[i] > 0:
            F_min[i] = math.sqrt(forces[j_lo[i] - 1] * forces[j_lo[i]])
        if j_hi[i] < n_F - 1:
            F_max[i] = math.sqrt(forces[j_hi[i]] * forces[j_hi[i] + 1])
    low_beta = betas <= F_MAX_SLOPE_BETA_MAX
    return GridBounds(betas, forces, j_lo, j_hi, F_min, F_max,
                      fit_slope(betas[low_beta], F_max[low_beta]), fit_slope(betas, F_min))


def body_harmonic_admittance(params) -> np.ndarray:
    """Y_xx of the model's body table at n f0 up to the low-pass cut-off [s/kg]."""
    from bowsim_core.io.data import load_body_table
    from bowsim_core.model.body import admittance

    table = load_body_table(params.body.table)
    return harmonic_admittance(lambda f: admittance(f, table)[0], params.string.f0,
                               params.numerics.f_c)


def analytic_bounds(params, betas, v_b: float) -> dict[str, np.ndarray]:
    """Return the §15.2 comparison curves of a model at the given β values [N].

    Keys: ``F_max_schelleng`` (Z0), ``F_max_hyperbolic`` (Z_c of the load line, §5.2) and,
    for a modal body, ``F_min_schelleng`` (R = 1/Re Y_xx(f0), the body's resistance at the
    fundamental) and ``F_min_woodhouse`` (the admittance formula over the harmonics up to f_c).
    """
    from bowsim_core.model.friction import load_line_impedance

    fr, st, ft = params.friction, params.string, params.features
    dmu = fr.mu_s - fr.mu_d
    Z_c = load_line_impedance(st.Z0, st.Z_t if ft.torsion else None,
                              params.hair.Z_bL0 if ft.hair_longitudinal else None)
    out = {"F_max_schelleng": f_max_schelleng(betas, st.Z0, v_b, dmu),
           "F_max_hyperbolic": f_max_hyperbolic(betas, Z_c, v_b, dmu, fr.v0)}
    if params.features.body != "rigid":
        Y = body_harmonic_admittance(params)
        out["F_min_schelleng"] = f_min_schelleng(betas, 1.0 / Y[0].real, st.Z0, v_b, dmu)
        out["F_min_woodhouse"] = f_min_woodhouse(betas, Y, st.Z0, v_b, dmu)
    return out
