"""Automatic regime classification of a bowed-string waveform (spec §14).

One implementation, :func:`classify_window`, with two front ends:

* :func:`classify_run` labels a whole simulated run from its last 0.4 of the run (the last
  0.4 s of a 1.0 s run), optionally checking stationarity by classifying the two halves of that
  window separately (§14 "Window");
* :class:`StreamingClassifier` labels sliding windows (default 0.1 s, hop 10 ms) of a block
  stream, as the ROS classifier node does; a gap in ``first_sample`` drops the buffer and is
  reported, so no window ever spans it.

The thresholds are the spec's [E] choices (§14); they are named module constants below.

Design notes: docs/modules.md (`bowsim_core/analysis/classifier.py`).
"""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np

from bowsim_core import jit_cache
from bowsim_core.errors import ParameterError
from bowsim_core.model.params import BETA_ALLOWED, BETA_RANGE
from bowsim_core.model.states import FREE, REGIME_CODE, REGIMES, STICK

jit_cache.configure()  # before the first cached kernel

__all__ = [
    "Label",
    "StreamingClassifier",
    "classify_run",
    "classify_window",
    "min_window",
    "warm_up",
    "RUN_WINDOW_FRACTION",
]

# --- thresholds of spec §14 [E] ----------------------------------------------------------
RUN_WINDOW_FRACTION = 0.4
"""classify_run analyses the last 0.4 of the run (0.4 s of a 1 s run)."""
FREE_F_NOM = 1e-3
"""Step 0: F_nom below this [N] at every sample of the window is ``free`` (bow lifted) [E].

Absolute, not relative to the window's force, because a lifted bow has no force scale of its
own. 1 mN is 1 % of the smallest force of a Schelleng map (0.1 N, §15.1); the friction it
allows, at most μ_s × 1 mN = 0.8 mN, is 0.5 % of the Helmholtz bridge-force RMS
2 Z0 v_b / (β √12) = 0.16 N at β = 0.1, v_b = 0.05 m/s. The 2 ms control smoothing (§4.5)
takes a force released from 0.5 N below it in 12 ms.
"""
FREE_V_B = 1e-3
"""Step 0: |v_b| below this [m/s] at every sample of the window is ``free`` (bow stopped) [E].

Absolute, like FREE_F_NOM. 1 mm/s is 2 % of the default bow speed 0.05 m/s and far below the
few cm/s of the slowest playing; the §14 thresholds scale with v_b (the Helmholtz bridge-force
RMS is under 3.2 mN at β = 0.1) and vanish at v_b = 0.
"""
CONTINUOUS_SLIP_DUTY = 0.98
"""Slip duty above this is ``continuous_slip``."""
DECAYED_RMS_FRACTION = 0.05
"""RMS of F_br,X below this fraction of the Helmholtz RMS 2 Z0 v_b / (β √12) is ``decayed``."""
MERGE_GAP = 2
"""Slip runs separated by stick gaps shorter than this (samples) are merged."""
MIN_SLIP = 2
"""Merged slip runs shorter than this (samples) are dropped."""
LAG_MIN = 0.15
LAG_MAX = 4.5
"""Autocorrelation lag range, in nominal periods N0 = f_s / f0."""
RHO_MIN = 0.8
RHO_DROP = 0.05
"""A period peak is accepted if r >= max(RHO_MIN, r_max - RHO_DROP)."""
Q_TOL = 0.1
"""|q - 1| <= Q_TOL counts as the nominal period."""
K_TOL = 0.1
"""|k - 1| < K_TOL counts as one slip per period."""
D_LO_BETA = 0.5
D_HI_BETA = 1.6
D_HI_FC = 3.0
"""Helmholtz slip duty: D_LO_BETA β <= d <= D_HI_BETA β + D_HI_FC f0 / f_c."""
RAMAN_ORDERS = (2, 3, 4, 5)
RAMAN_TOL = 0.08
"""raman_higher if |m q - 1| <= RAMAN_TOL for some m in RAMAN_ORDERS."""
Q_LONG = 1.2
K_ALF = 1.5
"""q >= Q_LONG: ALF if k < K_ALF, else multiple_slip (period-doubled motion)."""
Z0_DEFAULT = 0.55
"""String impedance of the default D3 string [N s/m] (spec §3.1), for the decayed threshold."""


@dataclasses.dataclass(frozen=True)
class Label:
    """The regime of one analysis window.

    Attributes
    ----------
    regime : str
        Regime name, one of ``bowsim_core.model.states.REGIMES``.
    code : int
        ``REGIME_CODE[regime]`` (= ``bowsim_msgs/RegimeLabel`` constants).
    window_start, window_end : int
        Absolute sample indices of the window, end exclusive. For a gap report (``unknown``)
        they are the expected next sample and the ``first_sample`` actually received.
    q : float
        Period ratio τ*/N0 [1]; 0 if no period was found.
    k : float
        Slips per detected period [1]; 0 if no period was found.
    d : float
        Slip duty, fraction of non-stick samples [1].
    rho : float
        Normalised autocorrelation at the period (or the best peak if none was accepted) [1].
    m : int
        Raman order for ``raman_higher`` (1 for the single-short-slip form), 0 otherwise.
    confidence : float
        Decision margin in [0, 1], see the module docstring.
    """

    regime: str
    code: int
    window_start: int
    window_end: int
    q: float
    k: float
    d: float
    rho: float
    m: int
    confidence: float

    def to_dict(self) -> dict:
        """Return the label as a plain dict (JSON/CSV friendly)."""
        return dataclasses.asdict(self)


def _label(regime: str, start: int, end: int, q=0.0, k=0.0, d=0.0, rho=0.0, m=0, conf=1.0):
    return Label(regime, REGIME_CODE[regime], int(start), int(end), float(q), float(k),
                 float(d), float(rho), int(m), float(min(1.0, max(0.0, conf))))


# --- features -----------------------------------------------------------------------------
# Exact IEEE arithmetic (no fastmath): the features, hence the labels, are the same whether
# the code was just compiled or loaded from numba's cache. nogil: the ROS classifier shares a
# process with the fast-mode simulator's worker thread.
@numba.njit(cache=True, nogil=True)
def _window_stats(F, s, starts, n):
    """Compute per-window statistics of F[a:a+n], a in ``starts`` (§14 steps 1-2).

    Per window: the non-stick and free sample counts, the mean of F, the energy Σ (F - mean)² and
    the number of slip episodes.

    Slip episodes are maximal runs of non-stick samples; runs separated by stick gaps shorter
    than MERGE_GAP samples are merged, then runs shorter than MIN_SLIP samples are dropped.
    """
    m = starts.size
    nonstick = np.zeros(m, np.int64)
    free = np.zeros(m, np.int64)
    n_slip = np.zeros(m, np.int64)
    mean = np.zeros(m)
    energy = np.zeros(m)
    for w in range(m):
        a = starts[w]
        total = 0.0
        run_start = -1  # first sample of the current merged run, -1 before the first
        run_end = 0  # end (exclusive) of the last non-stick run
        in_run = False
        for j in range(n):
            total += F[a + j]
            st = s[a + j]
            if st == FREE:
                free[w] += 1
            if st != STICK:
                nonstick[w] += 1
                if run_start < 0:
                    run_start = j
                elif not in_run and j - run_end >= MERGE_GAP:  # a new episode
                    n_slip[w] += run_end - run_start >= MIN_SLIP
                    run_start = j
                in_run = True
            elif in_run:
                run_end = j
                in_run = False
        if run_start >= 0:
            n_slip[w] += (n if in_run else run_end) - run_start >= MIN_SLIP
        mean[w] = total / n
        e = 0.0
        for j in range(n):
            x = F[a + j] - mean[w]
            e += x * x
        energy[w] = e
    return nonstick, free, mean, energy, n_slip


@numba.njit(cache=True, nogil=True)
def _normalise(x, acf):
    """Return the autocorrelation normalised per row by the energies over the overlap (§14 step 3).

    r(τ) = acf(τ) / √(Σ_{n<N-τ} x² · Σ_{n≥τ} x²) per row; 0 where an energy is 0.
    """
    rows, n = x.shape
    lags = acf.shape[1]
    r = np.zeros((rows, lags))
    c = np.empty(n + 1)
    for w in range(rows):
        c[0] = 0.0
        for j in range(n):
            c[j + 1] = c[j] + x[w, j] * x[w, j]
        for tau in range(lags):
            den = math.sqrt(c[n - tau] * (c[n] - c[tau]))
            if den > 0.0:
                r[w, tau] = acf[w, tau] / den
    return r


def fast_len(n: int) -> int:
    """Return the smallest 2^a 3^b 5^c >= n: an FFT length pocketfft transforms fast.

    The length ``scipy.fft.next_fast_len(n, real=True)`` gives (tested); numpy's FFT, the same
    pocketfft as scipy's, spares the classifier scipy's import (issue 17: a map worker's
    start-up).
    """
    best = 1 << max(0, (n - 1).bit_length())
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            best = min(best, p35 << max(0, (-(-n // p35) - 1).bit_length()))
            p35 *= 3
        p5 *= 5
    return best


def _autocorrelation(x: np.ndarray, max_lag: int) -> np.ndarray:
    """Normalised autocorrelation r(τ), τ = 0..max_lag, of each row of x (§14 step 3).

    r(τ) = Σ x[n] x[n+τ] / √(Σ x²[n] · Σ x²[n+τ]), summed over the overlap; one FFT of all
    rows, zero-padded so that nothing wraps around up to max_lag.
    """
    x = np.atleast_2d(x)
    nfft = fast_len(x.shape[1] + max_lag + 1)
    spec = np.fft.rfft(x, nfft, axis=1)
    acf = np.fft.irfft(spec.real**2 + spec.imag**2, nfft, axis=1)[:, : max_lag + 1]
    return _normalise(x, np.ascontiguousarray(acf))


@numba.njit(cache=True, nogil=True)
def _period(r, lag_lo, lag_hi):
    """Period detection (§14 step 3): returns (τ*, ρ, ρ_thr, r_max); τ* = 0 if none accepted.

    Peaks are local maxima of r in [lag_lo, lag_hi]; the smallest lag whose peak reaches
    ρ_thr = max(RHO_MIN, r_max - RHO_DROP) wins (no octave errors), refined by a parabola
    through its neighbours.
    """
    r_max = -math.inf
    for i in range(max(lag_lo, 1), min(lag_hi, r.size - 2) + 1):
        if r[i] > r[i - 1] and r[i] >= r[i + 1] and r[i] > r_max:
            r_max = r[i]
    if r_max == -math.inf:
        return 0.0, 0.0, RHO_MIN, 0.0
    thr = max(RHO_MIN, r_max - RHO_DROP)
    for p in range(max(lag_lo, 1), min(lag_hi, r.size - 2) + 1):
        if r[p] > r[p - 1] and r[p] >= r[p + 1] and r[p] >= thr:
            a, b, c = r[p - 1], r[p], r[p + 1]
            curv = a - 2.0 * b + c
            delta = 0.5 * (a - c) / curv if curv < 0.0 else 0.0
            rho = min(1.0, b - 0.25 * (a - c) * delta)
            return p + delta, rho, thr, r_max
    return 0.0, r_max, thr, r_max


# --- the classifier -------------------------------------------------------------------------
def _check_scalar(name: str, value: float, lo: float, hi: float, allowed: str) -> float:
    value = float(value)
    if not (math.isfinite(value) and lo < value < hi):
        raise ParameterError(name, value, allowed)
    return value


def _check_signals(bridge_force_x, state) -> tuple[np.ndarray, np.ndarray]:
    F = np.asarray(bridge_force_x, dtype=np.float64)
    s = np.asarray(state)
    if F.ndim != 1 or s.shape != F.shape:
        raise ParameterError("state", f"shape {s.shape}", f"1-D, shape {F.shape} like "
                             "bridge_force_x")
    if not np.all(np.isfinite(F)):
        bad = int(np.flatnonzero(~np.isfinite(F))[0])
        raise ParameterError(f"bridge_force_x[{bad}]", float(F[bad]), "finite values")
    if s.size and (s.min() < 0 or s.max() > 3):
        raise ParameterError("state", int(s.max() if s.max() > 3 else s.min()),
                             "{0, 1, 2, 3} (stick, slip-, slip+, free)")
    return F, s


def _check_rates(fs, f0, beta, f_c, Z0):
    fs = _check_scalar("fs", fs, 0.0, math.inf, "(0, inf) Hz")
    f0 = _check_scalar("f0", f0, 0.0, fs / 2, f"(0, fs/2 = {fs / 2:g}) Hz")
    beta = _check_scalar("beta", beta, *BETA_RANGE, BETA_ALLOWED)
    f_c = _check_scalar("f_c", f_c, 0.0, math.inf, "(0, inf) Hz")
    Z0 = _check_scalar("Z0", Z0, 0.0, math.inf, "(0, inf) N s/m")
    return fs, f0, beta, f_c, Z0


def _control(name: str, value, n: int, lo: float, hi: float, unit: str):
    """Return a control as a float or a float64 array, after checking it.

    The control is a number or one value per sample (shape (n,)), each in (lo, hi).
    """
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim and arr.shape != (n,):
        raise ParameterError(name, arr.shape, f"({n},)", message=f"{name} has shape "
                             f"{arr.shape}; allowed: a number, or one value per sample, shape "
                             f"({n},) like bridge_force_x")
    bad = ~(np.isfinite(arr) & (arr > lo) & (arr < hi))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        allowed = (f"({lo:g}, {hi:g}) {unit}".rstrip() if math.isfinite(hi)
                   else f"finite values ({unit})")
        raise ParameterError(f"{name}[{i}]" if arr.ndim else name, float(arr.flat[i]), allowed)
    return arr if arr.ndim else float(arr)


def _controls(n: int, v_b, F_nom):
    """v_b [m/s] and F_nom [N] (None, not known, stays None) checked as :func:`_control`s."""
    v_b = _control("v_b", v_b, n, -math.inf, math.inf, "m/s")
    if F_nom is not None:
        F_nom = _control("F_nom", F_nom, n, -math.inf, math.inf, "N")
    return v_b, F_nom


def _per_window(x, starts, n: int, reduce) -> np.ndarray:
    """reduce(x[a:a+n]) for each window start a; a number holds in every window."""
    if np.ndim(x) == 0:
        return np.full(len(starts), float(x))
    return np.array([reduce(x[a:a + n]) for a in starts], dtype=np.float64)


def _window_controls(starts, n: int, beta, v_b, F_nom) -> tuple[np.ndarray, ...]:
    """Return the per-window controls: mean β, |mean v_b|, max |v_b| [m/s] and max F_nom [N].

    Numbers or per-sample arrays in: mean β and |mean v_b| for the §14 rules, max |v_b| [m/s] and
    max F_nom [N] for step 0 (+inf where F_nom is None or inf).
    """
    return (_per_window(beta, starts, n, np.mean), np.abs(_per_window(v_b, starts, n, np.mean)),
            _per_window(np.abs(v_b), starts, n, np.max),
            _per_window(math.inf if F_nom is None else F_nom, starts, n, np.max))


def classify_window(bridge_force_x, state, fs: float, f0: float, beta: float, v_b,
                    f_c: float, *, Z0: float = Z0_DEFAULT, window_start: int = 0,
                    F_nom=None) -> Label:
    """Classify one window of a bowed-string signal (spec §14 steps 0-4).

    Parameters
    ----------
    bridge_force_x : array_like, shape (N,)
        Bridge force F_br,X [N] at ``fs``.
    state : array_like of int, shape (N,)
        Contact state per sample (``bowsim_core.model.states``: stick, slip-, slip+, free). Free
        samples (F_eff = 0) count as non-stick; a window more than 98 % free is ``decayed``
        (free decay), before the rules of step 1.
    fs : float
        Sample rate of the signals [Hz].
    f0 : float
        Nominal fundamental [Hz]; N0 = fs / f0 samples per period.
    beta : float
        Relative bow position β, in (0, 0.5).
    v_b : float or array_like, shape (N,)
        Bow speed [m/s], or its value per sample: |mean v_b| sets the decayed threshold, and
        |v_b| < FREE_V_B at every sample is ``free`` (step 0).
    f_c : float
        Low-pass cut-off of the reflection functions [Hz] (widens the Helmholtz duty bound).
    Z0 : float, optional
        String impedance [N s/m] for the decayed threshold 0.05 × 2 Z0 |v_b| / (β √12).
    window_start : int, optional
        Absolute index of the first sample, copied into the label.
    F_nom : float or array_like, shape (N,), optional
        Nominal bow force [N], or its value per sample: F_nom < FREE_F_NOM at every sample
        is ``free`` (step 0). None (the default): not known, only v_b is checked.

    Returns
    -------
    Label
    """
    F, s = _check_signals(bridge_force_x, state)
    fs, f0, beta, f_c, Z0 = _check_rates(fs, f0, beta, f_c, Z0)
    v_b, F_nom = _controls(F.size, v_b, F_nom)
    need = min_window(fs, f0)
    if F.size < need:
        raise ParameterError("window length", F.size, f">= {need} samples "
                             f"(4.5 + 1 nominal periods at fs = {fs:g} Hz)")
    return _classify_windows(F, s, [0], F.size, fs / f0,
                             _window_controls([0], F.size, beta, v_b, F_nom), f0 / f_c, Z0,
                             int(window_start))[0]


def warm_up() -> None:
    """Load the classifier's numba code (from the cache, or compile it) now.

    Loading it now keeps it out of the middle of a stream: a synthetic Helmholtz sawtooth, 0.1 s
    at 44.1 kHz, goes through every step.
    """
    fs, f0 = 44100.0, 146.8
    n = int(0.1 * fs)
    phase = np.arange(n) * f0 / fs % 1.0
    slip = phase < 0.1
    F = np.where(slip, phase / 0.1, 1.0) - phase
    state = np.where(slip, 1, STICK).astype(np.uint8)
    classify_window(F, state, fs, f0, 0.1, 0.05, 0.3 * fs / 2)


def min_window(fs: float, f0: float) -> int:
    """Return the shortest window [samples] the classifier accepts.

    That is the largest lag 4.5 N0 plus one nominal period N0 = fs/f0 of overlap (and the two
    neighbours of the peak).
    """
    N0 = fs / f0
    return int(math.floor(LAG_MAX * N0)) + 2 + int(N0)


def _classify_windows(F, s, starts, n, N0, controls, f0_over_fc, Z0, origin) -> list[Label]:
    """Labels of the windows F[a:a+n], s[a:a+n] for a in ``starts`` (§14 steps 0-4).

    ``controls`` is :func:`_window_controls` of the windows: each one's β, |v_b| [m/s],
    max |v_b| [m/s] and max F_nom [N]; the window at ``a`` is labelled with the absolute start
    ``origin + a``. The features and decisions are GIL-free numba passes; the
    autocorrelations of all windows that reach step 3 are one batched FFT.
    """
    starts = np.asarray(starts, dtype=np.int64)
    betas, v_bs, v_b_max, F_nom_max = controls
    nonstick, free, mean, energy, n_slip = _window_stats(F, s, starts, n)
    out = np.zeros((starts.size, N_OUT))  # code, q, k, d, rho, m, confidence per window
    periodic = _trivial(n, nonstick, free, energy, betas, v_bs, v_b_max, F_nom_max, Z0, out)
    rows = np.flatnonzero(periodic)
    if rows.size:  # steps 2-3: slip episodes (counted above) and period
        lag_lo, lag_hi = int(math.ceil(LAG_MIN * N0)), int(math.floor(LAG_MAX * N0))
        x = F[starts[rows, None] + np.arange(n)] - mean[rows, None]
        _decide(_autocorrelation(x, lag_hi + 1), rows, lag_lo, lag_hi, n, nonstick, n_slip,
                betas, N0, f0_over_fc, out)
    return [_label(REGIMES[int(code)], origin + a, origin + a + n, q, k, d, rho, m, conf)
            for a, (code, q, k, d, rho, m, conf) in zip(starts.tolist(), out.tolist(),
                                                         strict=True)]


N_OUT = 7
"""Columns of `_trivial`/`_decide`'s output: code, q, k, d, rho, m, confidence."""
_HELMHOLTZ, _MULTIPLE_SLIP, _APERIODIC, _ALF, _RAMAN, _DECAYED, _STUCK, _CONTINUOUS = (
    REGIME_CODE[name] for name in ("helmholtz", "multiple_slip", "aperiodic", "alf",
                                   "raman_higher", "decayed", "stuck", "continuous_slip"))
_FREE_REGIME = REGIME_CODE["free"]  # the regime; ``FREE`` is the contact state
_RAMAN_ORDERS = np.array(RAMAN_ORDERS, dtype=np.float64)


@numba.njit(cache=True, nogil=True)
def _trivial(n, nonstick, free, energy, betas, v_bs, v_b_max, F_nom_max, Z0, out):
    """Apply §14 steps 0-1 per window; return which windows go on to steps 2-4.

    Writes ``free`` (F_nom or |v_b| below its threshold throughout), then ``decayed`` (contact free,
    or RMS below the threshold), ``stuck`` or ``continuous_slip`` into ``out``.
    """
    go_on = np.zeros(nonstick.size, np.bool_)
    for w in range(nonstick.size):
        d = nonstick[w] / n
        f_free = free[w] / n
        out[w, 3] = d
        lifted = 1.0 - F_nom_max[w] / FREE_F_NOM  # > 0: F_nom < FREE_F_NOM at every sample
        stopped = 1.0 - v_b_max[w] / FREE_V_B
        if lifted > 0.0 or stopped > 0.0:  # step 0: the string rings freely
            _put(out, w, _FREE_REGIME, max(lifted, stopped))
        elif f_free > CONTINUOUS_SLIP_DUTY:  # F_eff = 0: free decay, not slip
            _put(out, w, _DECAYED, (f_free - CONTINUOUS_SLIP_DUTY) / (1.0 - CONTINUOUS_SLIP_DUTY))
        elif nonstick[w] == 0:
            _put(out, w, _STUCK, 1.0)
        elif d > CONTINUOUS_SLIP_DUTY:
            _put(out, w, _CONTINUOUS, (d - CONTINUOUS_SLIP_DUTY) / (1.0 - CONTINUOUS_SLIP_DUTY))
        else:
            rms = math.sqrt(energy[w] / n)
            rms_thr = DECAYED_RMS_FRACTION * 2.0 * Z0 * v_bs[w] / (betas[w] * math.sqrt(12.0))
            if rms < rms_thr:
                _put(out, w, _DECAYED, 1.0 - rms / rms_thr)
            else:
                go_on[w] = True
    return go_on


@numba.njit(cache=True, inline="always")  # inlined: no compiled copy per literal ``code``
def _put(out, w, code, conf, q=0.0, k=0.0, rho=0.0, m=0):
    out[w, 0], out[w, 1], out[w, 2], out[w, 4], out[w, 5], out[w, 6] = code, q, k, rho, m, conf


@numba.njit(cache=True)
def _margin(x, lo, ideal, hi):
    """Return the distance of x inside [lo, hi] to the nearer bound, clipped to [0, 1].

    The distance is in units of the distance from the ideal value to that bound (1 at the ideal
    value).
    """
    m = (x - lo) / (ideal - lo) if x < ideal else (hi - x) / (hi - ideal)
    return min(1.0, max(0.0, m))


@numba.njit(cache=True, nogil=True)
def _decide(r, rows, lag_lo, lag_hi, n, nonstick, n_slip, betas, N0, f0_over_fc, out):
    """Apply §14 steps 3-4 to the windows ``rows``: the period, then the label and confidence.

    ``r[i]`` is the autocorrelation of window rows[i]; the period, then the label and its confidence
    go into ``out``.
    """
    for i in range(rows.size):
        w = rows[i]
        d, beta = nonstick[w] / n, betas[w]
        tau, rho, thr, r_max = _period(r[i], lag_lo, lag_hi)
        if tau == 0.0:
            _put(out, w, _APERIODIC, 1.0 - max(r_max, 0.0), rho=r_max)
            continue
        q = tau / N0
        k = n_slip[w] * tau / n
        periodic = min(1.0, max(0.0, (rho - thr) / (1.0 - thr))) if thr < 1.0 else 1.0
        if abs(q - 1.0) <= Q_TOL and abs(k - 1.0) < K_TOL:
            d_lo, d_hi = D_LO_BETA * beta, D_HI_BETA * beta + D_HI_FC * f0_over_fc
            base = min(_margin(q, 1 - Q_TOL, 1.0, 1 + Q_TOL),
                       _margin(k, 1 - K_TOL, 1.0, 1 + K_TOL))
            if d < d_lo:
                _put(out, w, _RAMAN, min(base, (d_lo - d) / d_lo) * periodic, q, k, rho, 1)
            elif d > d_hi:
                _put(out, w, _MULTIPLE_SLIP, min(base, (d - d_hi) / (d_hi - beta)) * periodic,
                     q, k, rho)
            else:
                _put(out, w, _HELMHOLTZ, min(base, _margin(d, d_lo, beta, d_hi)) * periodic,
                     q, k, rho)
            continue
        if abs(q - 1.0) <= Q_TOL and k >= 1.0 + K_TOL:
            conf = min(_margin(q, 1 - Q_TOL, 1.0, 1 + Q_TOL), (k - 1.0) / K_TOL)
            _put(out, w, _MULTIPLE_SLIP, min(1.0, conf) * periodic, q, k, rho)
            continue
        raman = 0
        for m in _RAMAN_ORDERS:
            if abs(m * q - 1.0) <= RAMAN_TOL:
                raman = int(m)
                break
        if raman:
            conf = 1.0 - abs(raman * q - 1.0) / RAMAN_TOL
            _put(out, w, _RAMAN, conf * periodic, q, k, rho, raman)
        elif q >= Q_LONG:
            conf_q = min(1.0, (q - Q_LONG) / Q_TOL)
            if k < K_ALF:
                _put(out, w, _ALF, min(conf_q, (K_ALF - k) / K_TOL) * periodic, q, k, rho)
            else:
                _put(out, w, _MULTIPLE_SLIP, min(conf_q, (k - K_ALF) / K_TOL) * periodic, q, k,
                     rho)
        else:  # no rule fired: distance to the nearest rule region, over its tolerance
            if abs(q - 1.0) <= Q_TOL:  # nominal period but fewer than 0.9 slips per period
                dist = (1.0 - K_TOL - k) / K_TOL
            else:  # Q_TOL < |q - 1| and q < Q_LONG, outside every Raman band
                dist = min(abs(q - 1.0) - Q_TOL, Q_LONG - q)
                for m in _RAMAN_ORDERS:
                    dist = min(dist, abs(m * q - 1.0) - RAMAN_TOL)
                dist /= Q_TOL
            _put(out, w, _APERIODIC, dist, q, k, rho)


def classify_run(bridge_force_x, state, fs: float, f0: float, beta: float, v_b,
                 f_c: float, *, Z0: float = Z0_DEFAULT, check_halves: bool = False,
                 first_sample: int = 0, F_nom=None) -> Label:
    """Classify a whole run from its last 0.4 (spec §14 "Window").

    Parameters
    ----------
    bridge_force_x, state, fs, f0, beta, v_b, f_c, Z0, F_nom
        As in :func:`classify_window`; the arrays hold the whole run.
    check_halves : bool, optional
        Stationarity check: classify the two halves of the window too, and label the run
        ``aperiodic`` if they disagree (their confidence is then the smaller of the two
        halves'). Each half must itself be long enough for :func:`classify_window`.
    first_sample : int, optional
        Absolute index of the run's first sample (window indices are offset by it).

    Returns
    -------
    Label
        With ``window_start``/``window_end`` the analysed window.
    """
    F, s = _check_signals(bridge_force_x, state)
    v_b, F_nom = _controls(F.size, v_b, F_nom)
    n_win = int(round(RUN_WINDOW_FRACTION * F.size))
    lo = F.size - n_win

    def window(a: int, b: int) -> Label:
        part = [x[a:b] if np.ndim(x) else x for x in (v_b, F_nom)]
        return classify_window(F[a:b], s[a:b], fs, f0, beta, part[0], f_c, Z0=Z0,
                               window_start=first_sample + a, F_nom=part[1])

    whole = window(lo, F.size)
    if not check_halves:
        return whole
    mid = lo + n_win // 2
    halves = [window(lo, mid), window(mid, F.size)]
    if halves[0].regime == halves[1].regime:
        return whole
    return dataclasses.replace(whole, regime="aperiodic", code=REGIME_CODE["aperiodic"], m=0,
                               confidence=min(h.confidence for h in halves))


class StreamingClassifier:
    """Sliding-window regime classification of a block stream (spec §14, last note).

    Windows of ``window_s`` seconds are classified every ``hop_s`` seconds, once a full window
    of contiguous samples has arrived. The windows of one contiguous stretch end at
    ``first + W + i·H`` (W, H in samples, ``first`` the stretch's first sample).

    Parameters
    ----------
    fs : float
        Sample rate of the pushed signals [Hz].
    f0 : float
        Nominal fundamental [Hz].
    f_c : float
        Low-pass cut-off of the reflection functions [Hz].
    window_s, hop_s : float, optional
        Window length and hop [s]; the window must hold at least 5.5 nominal periods.
    Z0 : float, optional
        String impedance [N s/m] for the decayed threshold.

    Attributes
    ----------
    gaps : list of tuple(int, int)
        Every discontinuity seen, as (expected first_sample, received first_sample).
    """

    def __init__(self, fs: float, f0: float, f_c: float, window_s: float = 0.1,
                 hop_s: float = 0.01, *, Z0: float = Z0_DEFAULT) -> None:
        self.fs, self.f0, _, self.f_c, self.Z0 = _check_rates(fs, f0, 0.1, f_c, Z0)
        self.window = int(round(_check_scalar("window_s", window_s, 0.0, math.inf,
                                              "(0, inf) s") * self.fs))
        self.hop = int(round(_check_scalar("hop_s", hop_s, 0.0, math.inf, "(0, inf) s")
                             * self.fs))
        need = min_window(self.fs, self.f0)
        if self.window < need:
            raise ParameterError("window_s", window_s, f">= {need / self.fs:.4g} s "
                                 "(4.5 + 1 nominal periods)")
        if self.hop < 1:
            raise ParameterError("hop_s", hop_s, f">= {1 / self.fs:.3g} s (one sample)")
        self.gaps: list[tuple[int, int]] = []
        self.reset()

    def reset(self) -> None:
        """Forget all buffered samples (the next push starts a new contiguous stretch)."""
        self._expected: int | None = None
        self._buf_start = 0  # absolute index of the buffer's first sample
        self._next_end = 0  # absolute end (exclusive) of the next window
        self._F = np.empty(0)
        self._s = np.empty(0, dtype=np.uint8)
        self._beta = np.empty(0)
        self._vb = np.empty(0)
        self._F_nom = np.empty(0)  # +inf where not known

    def push(self, first_sample: int, bridge_force_x, state, beta, v_b,
             F_nom=None) -> list[Label]:
        """Add one block and classify every window it completes.

        Parameters
        ----------
        first_sample : int
            Absolute index of the block's first sample.
        bridge_force_x : array_like, shape (n,)
            Bridge force F_br,X [N].
        state : array_like of int, shape (n,)
            Contact state per sample.
        beta, v_b : float or array_like, shape (n,)
            Relative bow position and bow speed [m/s] per sample (or constant); the §14
            rules use a window's means, step 0 its largest |v_b|.
        F_nom : float or array_like, shape (n,), optional
            Nominal bow force [N] per sample (or constant); step 0 uses a window's largest.
            None: not known for this block (its samples never make a window ``free`` by
            force).

        Returns
        -------
        list of Label
            In time order. A gap (``first_sample`` differs from the expected next sample)
            drops the buffer and yields one ``unknown`` label whose ``window_start`` is the
            expected sample and ``window_end`` the received one (smaller for a restart).
        """
        F, s = _check_signals(bridge_force_x, state)
        n = F.size
        beta = _control("beta", beta, n, 0.0, 0.5, "")
        v_b, F_nom = _controls(n, v_b, F_nom)
        first_sample = int(first_sample)
        labels: list[Label] = []
        if self._expected is not None and first_sample != self._expected:
            self.gaps.append((self._expected, first_sample))
            labels.append(_label("unknown", self._expected, first_sample, conf=0.0))
            self.reset()
        if self._expected is None:
            self._buf_start = first_sample
            self._next_end = first_sample + self.window
        self._expected = first_sample + n
        self._F = np.concatenate((self._F, F))
        self._s = np.concatenate((self._s, s.astype(np.uint8)))
        self._beta = np.concatenate((self._beta, np.broadcast_to(beta, (n,))))
        self._vb = np.concatenate((self._vb, np.broadcast_to(v_b, (n,))))
        self._F_nom = np.concatenate((self._F_nom, np.broadcast_to(
            math.inf if F_nom is None else F_nom, (n,))))
        buf_end = self._buf_start + self._F.size
        starts = []  # buffer offsets of the windows this block completes
        while self._next_end <= buf_end:
            starts.append(self._next_end - self.window - self._buf_start)
            self._next_end += self.hop
        if starts:
            controls = _window_controls(starts, self.window, self._beta, self._vb, self._F_nom)
            labels += _classify_windows(self._F, self._s, starts, self.window,
                                        self.fs / self.f0, controls, self.f0 / self.f_c,
                                        self.Z0, self._buf_start)
        drop = self._next_end - self.window - self._buf_start  # keep only what is still needed
        if drop > 0:
            self._F, self._s = self._F[drop:], self._s[drop:]
            self._beta, self._vb = self._beta[drop:], self._vb[drop:]
            self._F_nom = self._F_nom[drop:]
            self._buf_start += drop
        return labels
