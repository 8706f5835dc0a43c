"""Reflection functions of the waveguide segments (spec §4.3): design, checks and diagnostics.

A segment of length l, wave speed c and quality factor Q, with end factor sigma (-1 rigid,
+1 a junction that computes its own reflection), has the round-trip transfer function
(§4.3.1, e^{+i omega t} convention)

    R(omega) = sigma exp(-i 2 k(omega) l) exp(-|omega| tau / (2 Q)) H_LP(f),  tau = 2 l / c.

Design notes: docs/modules.md (`bowsim_core/model/reflection.py`).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from dataclasses import dataclass

import numba
import numpy as np

from bowsim_core import jit_cache
from bowsim_core.model import config

jit_cache.configure()  # before the first cached kernel
log = logging.getLogger(__name__)

__all__ = [
    "FilterDiagnostics",
    "ReflectionFilter",
    "fft_length",
    "lowpass",
    "wavenumber",
    "design_segment",
    "design_line",
    "design_one_way",
    "string_filters",
    "hair_filters",
]


@dataclass(frozen=True)
class FilterDiagnostics:
    """Design diagnostics of one reflection function (spec §4.3.2, §12).

    Attributes
    ----------
    name : str
        Segment name, e.g. ``"string_bridge"``.
    length : int
        Number of stored taps (kernel length).
    offset : int
        Delay of the first stored tap (samples, >= 1).
    E_nc : float
        Non-causal energy fraction of the untruncated design (§4.3.2 step 1); 0 for a pure
        delay.
    dc_gain : float
        Sum of the taps (the response at 0 Hz).
    max_abs_R : float
        max |R| over the N-point design grid after scaling (passive if <= 1).
    G : float
        Passivity factor max|DFT(r)| on the N-point grid before step 4 of §4.3.2; the taps were
        divided by G if G > 1.
    short_segment : bool
        True if the §4.3.4 rule replaced this segment by a pure delay.
    reason : str
        Why the rule fired, why the design was rejected, or which partner correction was
        applied; empty for an ordinary design.
    rejected : bool
        True if the design fails §4.3.2 (E_nc > 1e-3 or ln G too large) and must not be used.
    tau_samples : float
        Nominal delay tau f_s of the design (round trip, or one way for one-way filters).
    length_m : float
        Propagation length used in the design (m): the segment length, or the one-way
        distance; for a partner-corrected segment the corrected length l_p'.
    Q : float
        Quality factor used in the design (Q_p' for a partner-corrected segment).
    """

    name: str
    length: int
    offset: int
    E_nc: float
    dc_gain: float
    max_abs_R: float
    G: float
    short_segment: bool
    reason: str
    rejected: bool = False
    tau_samples: float = 0.0
    length_m: float = 0.0
    Q: float = 0.0

    def as_dict(self) -> dict:
        """Plain dict (for logs, RunConfig and run diagnostics)."""
        return dataclasses.asdict(self)


@dataclass(frozen=True, eq=False)
class ReflectionFilter:
    """A causal FIR reflection function: tap ``kernel[i]`` at delay ``offset + i`` samples."""

    offset: int
    kernel: np.ndarray
    diagnostics: FilterDiagnostics

    def __post_init__(self) -> None:
        """Check the offset (>= 1) and store the kernel as a read-only float64 array."""
        if int(self.offset) < 1:
            raise ValueError(f"offset = {self.offset} must be >= 1 (no delay-free loop)")
        k = np.ascontiguousarray(self.kernel, dtype=np.float64)
        k.setflags(write=False)
        object.__setattr__(self, "offset", int(self.offset))
        object.__setattr__(self, "kernel", k)

    @property
    def end(self) -> int:
        """One past the largest delay (samples): the history length the filter needs."""
        return self.offset + self.kernel.size

    def taps(self) -> np.ndarray:
        """Return the dense impulse response r[0..end-1] (r[0..offset-1] = 0)."""
        r = np.zeros(self.end)
        r[self.offset:] = self.kernel
        return r

    def response(self, f_hz, fs: float) -> np.ndarray:
        """DTFT sum_n r[n] exp(-i 2 pi f n / f_s) at arbitrary frequencies (Hz)."""
        f = np.atleast_1d(np.asarray(f_hz, dtype=np.float64))
        n = self.offset + np.arange(self.kernel.size)
        out = np.empty(f.size, dtype=np.complex128)
        for a in range(0, f.size, 256):  # bounded memory for long frequency vectors
            ph = np.exp(-2j * np.pi * np.outer(f[a:a + 256] / fs, n))
            out[a:a + 256] = ph @ self.kernel
        return out.reshape(np.shape(f_hz))


def fft_length(tau_samples: float, Q: float | None = None) -> int:
    """Return the design FFT length: the smallest power of 2 that meets the bounds below.

    The length is >= max(32768, 16 x round trip) (§3.3), and, if Q is given, >= 4 (tau +
    a/sqrt(1e-5)) with a = tau/(2Q), so that the Lorentzian tail of the constant-Q damping
    decays below the truncation threshold well inside N/2 ([E], see ``config.FFT_TAIL_FACTOR``).
    """
    need = max(config.FFT_MIN_LENGTH, config.FFT_ROUND_TRIPS * float(tau_samples))
    if Q is not None:
        a = float(tau_samples) / (2.0 * Q)
        need = max(need, config.FFT_TAIL_FACTOR
                   * (float(tau_samples) + a / math.sqrt(config.TRUNCATION_REL)))
    return 1 << int(math.ceil(math.log2(need)))


def lowpass(f_hz, f_c: float | None):
    """Zero-phase raised-cosine low-pass H_LP(f) (§4.3.1 [E]); 1 everywhere if f_c is None.

    H = 1 for |f| <= 0.6 f_c, 0 for |f| >= 1.4 f_c, 1/2 [1 + cos(pi (|f| - 0.6 f_c)/(0.8 f_c))]
    in between, so H(f_c) = 1/2.
    """
    f = np.abs(np.asarray(f_hz, dtype=np.float64))
    if f_c is None:
        return np.ones_like(f)
    lo, hi = config.LOWPASS_TAPER_LO * f_c, config.LOWPASS_TAPER_HI * f_c
    x = np.clip((f - lo) / (hi - lo), 0.0, 1.0)
    return 0.5 * (1.0 + np.cos(np.pi * x))


def wavenumber(omega, c: float, stiffness: tuple[float, float, float] | None = None):
    """Wavenumber k(omega) (rad/m), odd in omega (§4.3.1).

    Parameters
    ----------
    omega : float or ndarray
        Angular frequency (rad/s).
    c : float
        Wave speed (m/s); for the stiff string c0 = sqrt(T/m_s).
    stiffness : (T, B, m_s) or None
        Tension (N), bending stiffness (N m^2) and mass per length (kg/m, = T/c0^2 by §3.1).
        The root k >= 0 of T k^2 + B k^4 = m_s omega^2, written without cancellation:
        k = sgn(omega) (|omega|/c0) sqrt(2 / (1 + sqrt(1 + 4 B m_s omega^2 / T^2))).
    """
    w = np.asarray(omega, dtype=np.float64)
    if stiffness is None:
        return w / c
    T, B, m_s = stiffness
    return (w / c) * np.sqrt(2.0 / (1.0 + np.sqrt(1.0 + 4.0 * B * m_s * w * w / (T * T))))


@numba.njit(cache=True)
def _dtft(x, theta):
    """Return sum_n x[n] exp(-i theta n) by Horner's rule.

    (A complex exponential per tap costs more than the rest of a design.)
    """
    z = complex(math.cos(theta), -math.sin(theta))
    acc = 0j
    for n in range(x.size - 1, -1, -1):
        acc = acc * z + x[n]
    return acc


@functools.lru_cache(maxsize=16)
def _grid(N: int, fs: float, c: float, stiffness, f_c, lp_power: float):
    """Return the beta-independent part of a design on the N-point grid, read-only.

    The part is (omega, k(omega), H_LP^lp_power); the moving bow's design tables reuse it for
    every entry.
    """
    f = np.arange(N // 2 + 1) * (fs / N)
    w = 2.0 * np.pi * f
    out = (w, wavenumber(w, c, stiffness), lowpass(f, f_c) ** lp_power)
    for a in out:
        a.setflags(write=False)
    return out


def _design(name, path_m, c, Q, sigma, fs, f_c, f_ref, stiffness, n_fft, q_line, length_m,
            reason="", lp_power=1.0, energy_window=None, advance_s=0.0):
    """Core of §4.3.1-4.3.2 for a propagation path of length ``path_m`` (2l or one way).

    ``energy_window`` (e.g. 1e-6) shortens the step-2 truncation further to the taps that
    keep all but that fraction of sum r^2 at each end (allowed by §4.3.2 for low-Q lines).
    ``advance_s`` removes a pure delay from the design (R exp(+i omega advance_s)): the end
    filters of the moving-beta path (§4.5), whose delay lines carry that part.
    """
    tau = path_m / c
    N = int(n_fft) if n_fft is not None else fft_length(tau * fs, Q)
    w, k, H_lp = _grid(N, float(fs), float(c), stiffness, f_c, float(lp_power))
    R = sigma * np.exp(-1j * (k * path_m - w * advance_s) - w * tau / (2.0 * Q)) * H_lp
    r = np.fft.irfft(R, N)
    energy = float(np.dot(r, r))
    E_nc = float(r[0] ** 2 + np.dot(r[N // 2:], r[N // 2:])) / energy  # step 1
    # step 2: truncate to 1..n_end (n < N/2) at 1e-5 of the peak over all N samples
    above = np.nonzero(np.abs(r[1:N // 2]) > config.TRUNCATION_REL * np.max(np.abs(r)))[0] + 1
    offset, n_end = int(above[0]), int(above[-1])
    if energy_window is not None:
        e = r[offset:n_end + 1] ** 2
        lo = int(np.searchsorted(np.cumsum(e), energy_window * energy))
        hi = e.size - 1 - int(np.searchsorted(np.cumsum(e[::-1]), energy_window * energy))
        offset, n_end = offset + lo, offset + hi
    kernel = r[offset:n_end + 1].copy()
    # step 3: DTFT magnitude at f_ref equals the design value
    if f_ref is not None:
        H_ref = abs(_dtft(kernel, 2.0 * math.pi * f_ref / fs))  # |e^{-i theta offset}| = 1
        target = (math.exp(-2.0 * math.pi * f_ref * tau / (2.0 * Q))
                  * float(lowpass(f_ref, f_c)) ** lp_power)
        kernel *= target / H_ref
    # step 4: passivity on the zero-padded N-point grid
    dense = np.zeros(N)
    dense[offset:n_end + 1] = kernel
    G = float(np.max(np.abs(np.fft.rfft(dense))))
    max_abs_R = G
    if G > 1.0:
        kernel /= G
        max_abs_R = float(np.max(np.abs(np.fft.rfft(dense / G))))
    problems = []
    if n_end == N // 2 - 1:
        problems.append(f"the tail reaches N/2 = {N // 2} (FFT length too short)")
    if E_nc > config.E_NC_MAX:
        problems.append(f"E_nc = {E_nc:.3g} > {config.E_NC_MAX:g}")
    if math.log(G) > config.PASSIVITY_LOG_G_FACTOR * math.pi / (q_line or Q):
        problems.append(f"passivity factor G = {G:.6g} (ln G > {config.PASSIVITY_LOG_G_FACTOR}"
                        f" pi/Q_line)")
    diag = FilterDiagnostics(
        name=name, length=int(kernel.size), offset=offset, E_nc=E_nc,
        dc_gain=float(kernel.sum()), max_abs_R=max_abs_R, G=G, short_segment=False,
        reason="; ".join(problems) if problems else reason, rejected=bool(problems),
        tau_samples=tau * fs, length_m=float(length_m), Q=float(Q))
    return ReflectionFilter(offset, kernel, diag)


def design_segment(length_m: float, c: float, Q: float, sigma: float, fs: float,
                   f_c: float | None, f_ref: float | None,
                   stiffness: tuple[float, float, float] | None = None, name: str = "",
                   n_fft: int | None = None, q_line: float | None = None,
                   energy_window: float | None = None) -> ReflectionFilter:
    """Design the round-trip reflection function of one segment (§4.3.1-4.3.2).

    Parameters
    ----------
    length_m : float
        Segment length l (m); the round trip is tau = 2 l / c.
    c : float
        Wave speed (m/s).
    Q : float
        Constant quality factor per round trip.
    sigma : {-1, +1}
        End factor: -1 rigid end, +1 junction end (modal bridge, stick-mode tip).
    fs : float
        Sample rate (Hz).
    f_c : float or None
        Low-pass cutoff (Hz) of the raised-cosine H_LP; None for no low-pass.
    f_ref : float or None
        Renormalisation frequency (Hz), the line fundamental c/(2 x line length); None skips
        step 3 (not recommended, see §4.3.2).
    stiffness : (T, B, m_s) or None
        Stiff-string dispersion (see :func:`wavenumber`); None for k = omega/c.
    name : str
        Name recorded in the diagnostics.
    n_fft : int or None
        FFT length; default :func:`fft_length` of this segment's round trip and Q.
    q_line : float or None
        Q of the whole line, for the passivity rejection threshold 0.02 pi/Q_line (default Q).

    Returns
    -------
    ReflectionFilter
        Even if the design fails a check; then ``diagnostics.rejected`` is True and
        ``diagnostics.reason`` says why (use :func:`design_line` to apply §4.3.4).
    """
    return _design(name, 2.0 * length_m, c, Q, sigma, fs, f_c, f_ref, stiffness, n_fft, q_line,
                   length_m, energy_window=energy_window)


def design_one_way(distance_m: float, c: float, Q: float, fs: float, f_c: float | None,
                   f_ref: float | None, stiffness: tuple[float, float, float] | None = None,
                   name: str = "", n_fft: int | None = None) -> ReflectionFilter:
    """One-way propagation filter over a distance (§4.3.5 tip filters, probe points).

    R(omega) = exp(-i k(omega) d) exp(-|omega| (d/c)/(2Q)) H_LP(f), no end factor. For the
    stick-mode tip use ``f_c=None`` on the outgoing leg and the low-pass on the return leg
    only, so the round trip is low-passed once. ``f_ref`` renormalises the magnitude at the
    line fundamental to exp(-2 pi f_ref (d/c)/(2Q)) H_LP(f_ref).

    A one-way filter without low-pass is only well behaved when the damping itself smooths the
    pulse (low Q, as on the hair); check ``diagnostics.rejected``.
    """
    return _design(name, distance_m, c, Q, 1.0, fs, f_c, f_ref, stiffness, n_fft, None,
                   distance_m)


def _pure_delay(name, length_m, tau, sigma, fs, why):
    D = max(1, int(round(tau * fs)))
    diag = FilterDiagnostics(
        name=name, length=1, offset=D, E_nc=0.0, dc_gain=float(sigma), max_abs_R=1.0, G=1.0,
        short_segment=True, reason=why, tau_samples=tau * fs, length_m=float(length_m), Q=math.inf)
    return ReflectionFilter(D, np.array([float(sigma)]), diag), D


def design_line(length_a: float, length_b: float, c: float, Q: float, fs: float,
                f_c: float | None, f_ref: float | None, sigma_a: float = -1.0,
                sigma_b: float = -1.0, stiffness: tuple[float, float, float] | None = None,
                names: tuple[str, str] = ("a", "b"), n_fft: int | None = None,
                energy_window: float | None = None) -> tuple[ReflectionFilter, ReflectionFilter]:
    """Design both segments either side of a junction, applying the §4.3.4 short-segment rule.

    The rule fires for a segment j if tau_j f_s < N_min, E_nc > 1e-3 or the passivity test
    rejects it. Segment j then becomes r_j[n] = sigma_j delta[n - D], D = max(1,
    round(tau_j f_s)), and its partner p is designed with

        l_p' = l_p + (tau_j - D/f_s) c/2,   Q_p' = Q (2 l_p'/c) / (tau_p + tau_j),

    which keeps the line's total delay and total constant-Q loss. The rule is logged at debug
    level and recorded in the filters' diagnostics (``short_segment``, ``reason``).

    Parameters are those of :func:`design_segment`; ``length_a``/``sigma_a`` and
    ``length_b``/``sigma_b`` describe the two segments (e.g. bridge side and finger side).

    Returns
    -------
    (ReflectionFilter, ReflectionFilter)
        Filters of segment a and segment b.

    Raises
    ------
    ValueError
        If both segments need the rule, or the partner design itself fails.
    """
    lengths, sigmas = (float(length_a), float(length_b)), (float(sigma_a), float(sigma_b))
    taus = (2.0 * lengths[0] / c, 2.0 * lengths[1] / c)
    N = int(n_fft) if n_fft is not None else fft_length(max(taus) * fs, Q)
    designs, whys = [], []
    for j in range(2):
        filt, why = _segment_or_why(lengths[j], c, Q, sigmas[j], fs, f_c, f_ref, stiffness,
                                    names[j], N, energy_window)
        designs.append(filt)
        whys.append(why)
    short = [bool(w) for w in whys]
    if all(short):
        raise ValueError(f"both segments of line {names} need the short-segment rule: {whys}")
    if not any(short):
        return designs[0], designs[1]
    j = short.index(True)
    p = 1 - j
    short_filt, l_p, Q_p, why_p = _shorten(names[j], lengths[j], sigmas[j], whys[j], c, Q, fs,
                                           names[p], lengths[p])
    partner = _checked(_design(names[p], 2.0 * l_p, c, Q_p, sigmas[p], fs, f_c, f_ref,
                               stiffness, N, Q, l_p, why_p, energy_window=energy_window))
    out = [None, None]
    out[j], out[p] = short_filt, partner
    return out[0], out[1]


def _segment_or_why(length, c, Q, sigma, fs, f_c, f_ref, stiffness, name, N,
                    energy_window=None):
    """Design a round-trip segment, or say why §4.3.4 must replace it: (filter or None, why)."""
    tau_s = 2.0 * length / c * fs
    if tau_s < config.N_MIN:
        return None, f"tau f_s = {tau_s:.3f} < N_min = {config.N_MIN}"
    filt = design_segment(length, c, Q, sigma, fs, f_c, f_ref, stiffness, name, N,
                          energy_window=energy_window)
    return filt, (filt.diagnostics.reason if filt.diagnostics.rejected else "")


def _shorten(name_j, length_j, sigma_j, why_j, c, Q, fs, name_p, length_p):
    """§4.3.4: pure delay for segment j and the partner's corrected length and Q.

    Returns (pure-delay filter, l_p', Q_p', reason recorded on the partner); logs it at debug
    level.
    """
    tau_j, tau_p = 2.0 * length_j / c, 2.0 * length_p / c
    short_filt, D = _pure_delay(name_j, length_j, tau_j, sigma_j, fs,
                                "short-segment rule (§4.3.4): " + why_j)
    l_p = length_p + (tau_j - D / fs) * c / 2.0
    Q_p = Q * (2.0 * l_p / c) / (tau_p + tau_j)
    why_p = (f"partner of {name_j} (§4.3.4): l' = {l_p:.6g} m (was {length_p:.6g}), "
             f"Q' = {Q_p:.6g} (was {Q:.6g})")
    # [E] §4.3.4 asks for a warning; the rule fires in every run at beta <= 0.070 (by design),
    # so it is a design note: debug level, and in the diagnostics of every run
    log.debug("reflection %s: %s; %s for %s", name_j, short_filt.diagnostics.reason, why_p,
              name_p)
    return short_filt, l_p, Q_p, why_p


def string_filters(params, beta: float) -> dict[str, ReflectionFilter]:
    """Reflection functions of the string lines at bow position beta (§4.3, §4.3.5).

    Parameters
    ----------
    params : bowsim_core.model.params.ModelParams
        Model parameters (string, numerics and features are used).
    beta : float
        Relative bow position x_b/L, in (0, 0.5).

    Returns
    -------
    dict of str -> ReflectionFilter
        ``"string_bridge"``: the bridge-side round trip shared by X and Y, sigma = -1 for a
        rigid bridge or +1 for a modal bridge (then the whole round trip P_B is lumped on the
        return leg, §4.3.5); ``"string_finger"`` (sigma = -1); and, if torsion is on,
        ``"torsion_bridge"`` and ``"torsion_finger"`` (rigid ends, c_t, Q_t).
    """
    from bowsim_core.model.params import validate_controls

    validate_controls(beta=beta)
    s, num, feat = params.string, params.numerics, params.features
    fs, f_c = num.fs, num.f_c
    l_B, l_F = beta * s.L, (1.0 - beta) * s.L
    stiff = (s.T, s.B, s.m_s) if feat.bending_stiffness else None
    sigma_B = -1.0 if feat.body == "rigid" else 1.0
    out = {}
    out["string_bridge"], out["string_finger"] = design_line(
        l_B, l_F, s.c0, s.Q, fs, f_c, s.c0 / (2.0 * s.L), sigma_B, -1.0, stiff,
        ("string_bridge", "string_finger"))
    if feat.torsion:
        out["torsion_bridge"], out["torsion_finger"] = design_line(
            l_B, l_F, s.c_t, s.Q_t, fs, f_c, s.c_t / (2.0 * s.L), -1.0, -1.0, None,
            ("torsion_bridge", "torsion_finger"))
    return out


def hair_filters(params, energy_window: float | None = None) -> dict[str, ReflectionFilter]:
    """Reflection functions of the bow-hair lines (§4.3, §4.3.5, §7.2, §8), for core II.

    The contact divides the ribbon into a frog segment (bow_beta L_h) and a tip segment.
    With rigid ends both are round-trip filters (sigma = -1). With stick modes on, the tip
    segment is a pair of one-way filters (contact -> tip without low-pass, tip -> contact with
    it, §4.3.5) and the frog stays rigid. If the frog segment needs the §4.3.4 rule, the two
    one-way legs are its partner (each over l_tip', with Q'). If the unfiltered out leg fails
    §4.3.2 (the longitudinal line at 44.1 kHz), sqrt(H_LP) is put on each leg instead [E], which
    keeps the round trip's single low-pass; the reason is in the diagnostics.

    Parameters
    ----------
    params : bowsim_core.model.params.ModelParams
        Model parameters (hair, numerics and features are used).
    energy_window : float or None
        If given, truncate each kernel further to the taps that keep all but this fraction of
        sum r^2 at each end (the shorter truncation §4.3.2 step 2 allows for the low-Q hair
        lines; the simulator uses ``config.HAIR_ENERGY_WINDOW``). None: the 1e-5 peak rule.

    Returns
    -------
    dict of str -> ReflectionFilter
        For the transverse line (if on): ``"hair_t_frog"`` and ``"hair_t_tip"``, or
        ``"hair_t_tip_out"`` and ``"hair_t_tip_back"`` with stick modes; likewise
        ``"hair_l_*"`` for the longitudinal line (if on). Empty if no hair line is on.
    """
    h, num, feat = params.hair, params.numerics, params.features
    fs, f_c = num.fs, num.f_c
    l_fr, l_tip = h.bow_beta * h.L_h, (1.0 - h.bow_beta) * h.L_h
    lines = []
    if feat.hair_transverse_on:
        lines.append(("hair_t", h.c_h, h.Q_t))
    if feat.hair_longitudinal:
        lines.append(("hair_l", h.c_L, h.Q_L))
    out = {}
    for prefix, c, Q in lines:
        f_ref = c / (2.0 * h.L_h)
        if feat.stick_modes:
            # frog rigid (round trip); tip as two one-way legs, which absorb the §4.3.4
            # correction if the frog segment is too short (longitudinal line at 44.1 kHz)
            name = f"{prefix}_frog"
            frog, why = _segment_or_why(l_fr, c, Q, -1.0, fs, f_c, f_ref, None, name, None,
                                        energy_window)
            l_leg, Q_leg, why_p = l_tip, Q, ""
            if why:
                frog, l_leg, Q_leg, why_p = _shorten(name, l_fr, -1.0, why, c, Q, fs,
                                                     f"{prefix}_tip", l_tip)
            out[name] = frog
            legs = [_design(f"{prefix}_tip_{leg}", l_leg, c, Q_leg, 1.0, fs, lp, f_ref, None,
                            None, Q, l_leg, why_p, energy_window=energy_window)
                    for leg, lp in (("out", None), ("back", f_c))]  # low-pass on return only
            if legs[0].diagnostics.rejected:
                # [E] fallback (e.g. longitudinal line at 44.1 kHz, where the unfiltered out
                # leg is non-causal): sqrt(H_LP) on each leg, the same round trip
                why_s = "; ".join(x for x in (why_p, "low-pass split as sqrt(H_LP) on both "
                                              "legs: unfiltered out leg had "
                                              + legs[0].diagnostics.reason) if x)
                legs = [_design(f"{prefix}_tip_{leg}", l_leg, c, Q_leg, 1.0, fs, f_c, f_ref,
                                None, None, Q, l_leg, why_s, lp_power=0.5,
                                energy_window=energy_window)
                        for leg in ("out", "back")]
                log.debug("reflection %s_tip: %s", prefix, why_s)  # a design note, as above
            out[f"{prefix}_tip_out"], out[f"{prefix}_tip_back"] = map(_checked, legs)
        else:
            out[f"{prefix}_frog"], out[f"{prefix}_tip"] = design_line(
                l_fr, l_tip, c, Q, fs, f_c, f_ref, -1.0, -1.0, None,
                (f"{prefix}_frog", f"{prefix}_tip"), energy_window=energy_window)
    return out


def _checked(filt: ReflectionFilter) -> ReflectionFilter:
    if filt.diagnostics.rejected:
        raise ValueError(f"reflection {filt.diagnostics.name} fails §4.3.2: "
                         f"{filt.diagnostics.reason}")
    return filt
