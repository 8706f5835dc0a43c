"""Compare a simulated run with a high-speed-video trace, or with another simulated run.

Design notes: docs/modules.md (`bowsim_core/analysis/compare.py`).
"""

from __future__ import annotations

import contextlib
import math
import os
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import signal as sps

from bowsim_core.analysis.trace import VideoTrace, resample
from bowsim_core.errors import DataFileError, ParameterError
from bowsim_core.io.mcap_io import MessageLog, RunReader
from bowsim_core.io.topics import CONTACT_TOPIC, REGIME_TOPIC, STRING_TOPIC

#: Frequency search range of the period estimate [Hz].
PERIOD_FMIN, PERIOD_FMAX = 30.0, 2000.0
#: A velocity jump counts as a corner passage above this fraction of the largest jump.
CORNER_THRESHOLD = 0.5
#: Reported position mismatch tolerance [m].
POSITION_TOLERANCE = 1e-3
#: Two bow positions are the same within this relative difference [1].
BETA_TOLERANCE = 0.02
#: The reading "shapes agree" needs at least this correlation and at most this NRMSE.
AGREE_CORRELATION, AGREE_NRMSE = 0.95, 0.2


@dataclass(frozen=True)
class Motion:
    """Uniformly sampled motion of one point, with the bow position on the same grid.

    ``x``/``y`` at ``t0 + i/fs`` [s], and the bow position ``beta`` [1] on the same grid (None if
    unknown).
    """

    label: str
    t0: float
    fs: float
    x: np.ndarray | None
    y: np.ndarray | None
    quantity: str
    position: float
    source: str
    beta: np.ndarray | None = None

    @property
    def duration(self) -> float:
        """Covered time [s]."""
        n = len(self.x if self.x is not None else self.y)
        return n / self.fs

    def component(self, c: str) -> np.ndarray:
        """``x`` or ``y`` with a clear error when missing."""
        v = getattr(self, c)
        if v is None:
            raise DataFileError(self.source, None, f"{self.label} has no {c!r} component")
        return v


Run = str | os.PathLike | RunReader | MessageLog
"""A run: the path of its ``.mcap``, an open reader, or the messages of a live one."""


def _reading(run: Run) -> contextlib.AbstractContextManager:
    """``run`` as a reader in a ``with`` block (a path is opened and closed)."""
    return RunReader(run) if isinstance(run, (str, os.PathLike)) else contextlib.nullcontext(run)


def motion_from_run(run: Run, quantity: str = "displacement",
                    label: str = "simulation") -> Motion:
    """Return the probe-point motion of a run (``/sim/string``) with its bow position.

    The bow position is that of ``/sim/contact``; gaps are NaN.
    """
    if quantity not in ("displacement", "velocity"):
        raise ParameterError("quantity", quantity, "{displacement, velocity}")
    with _reading(run) as r:
        s = r.signals(STRING_TOPIC)
        beta = None
        if CONTACT_TOPIC in r.topics and r.message_count(CONTACT_TOPIC):
            c = r.signals(CONTACT_TOPIC)
            beta = np.interp(s.time, c.time, c.signals["beta"], left=np.nan, right=np.nan)
    kind = "displacement" if quantity == "displacement" else "velocity"
    pos = s.block_values.get("probe_position")
    return Motion(label=label, t0=s.first_sample / s.sample_rate, fs=s.sample_rate,
                  x=s.signals[f"probe_{kind}_x"], y=s.signals[f"probe_{kind}_y"],
                  quantity=quantity, position=float(pos[0]) if pos is not None else math.nan,
                  source=str(r.path), beta=beta)


def motion_from_trace(tr: VideoTrace, label: str = "video") -> Motion:
    """Return a video trace's motion on its own uniform frame grid (times from the first frame)."""
    n = tr.time.size
    grid = tr.time[0] + np.arange(n) / tr.frame_rate
    comp = {c: (np.interp(grid, tr.time, getattr(tr, c)) if getattr(tr, c) is not None
                else None) for c in ("x", "y")}
    return Motion(label=label, t0=float(tr.time[0]), fs=tr.frame_rate, x=comp["x"],
                  y=comp["y"], quantity=tr.quantity, position=tr.position, source=tr.source,
                  beta=None if tr.beta is None else np.full(n, tr.beta))


def trim(m: Motion, t_from: float, t_to: float) -> Motion:
    """Return the part of ``m`` in ``[t_from, t_to)`` [s]."""
    i0 = max(0, int(math.ceil((t_from - m.t0) * m.fs - 1e-9)))
    i1 = max(i0, int(math.floor((t_to - m.t0) * m.fs + 1e-9)))
    if i1 - i0 < 16:
        raise ParameterError("window", (t_from, t_to), f"at least 16 samples of {m.label}")
    cut = {c: (None if getattr(m, c) is None else getattr(m, c)[i0:i1])
           for c in ("x", "y", "beta")}
    return replace(m, t0=m.t0 + i0 / m.fs, **cut)


def same_beta(a: float, b: float) -> bool:
    """Whether two bow positions agree within :data:`BETA_TOLERANCE`."""
    return abs(a - b) <= BETA_TOLERANCE * max(abs(a), abs(b))


def helmholtz_start(run: Run, duration: float, margin: float,
                    beta: float | None = None) -> float | None:
    """Return the start time [s] that centres ``duration`` in the longest Helmholtz run.

    ``duration`` (plus ``margin`` [s] either side) is centred in the longest run of consecutive
    Helmholtz labels (where a video of steady bowing belongs); None if no run is long enough.

    With ``beta`` only windows whose ``/sim/contact`` bow position stays at ``beta``
    (:func:`same_beta`) count. A span reaches from its first to its last window end time.
    """
    with _reading(run) as r:
        if REGIME_TOPIC not in r.topics or not r.message_count(REGIME_TOPIC):
            return None
        tab = r.table(REGIME_TOPIC)
        contact = (r.signals(CONTACT_TOPIC) if beta is not None and CONTACT_TOPIC in r.topics
                   and r.message_count(CONTACT_TOPIC) else None)
    ok = tab["regime_name"] == "helmholtz"
    if contact is not None:
        b = contact.signals["beta"]
        for i in np.flatnonzero(ok):
            w = b[max(0, int(tab["window_start_sample"][i]) - contact.first_sample):
                  max(0, int(tab["window_end_sample"][i]) - contact.first_sample)]
            w = w[np.isfinite(w)]
            ok[i] = w.size > 0 and same_beta(float(w.min()), beta) and same_beta(
                float(w.max()), beta)
    t = tab["window_end_sample"] / tab["sample_rate"]
    best = None
    i = 0
    while i < ok.size:
        if not ok[i]:
            i += 1
            continue
        j = i
        while j + 1 < ok.size and ok[j + 1]:
            j += 1
        if t[j] - t[i] >= duration + 2 * margin and (best is None or
                                                     t[j] - t[i] > best[1] - best[0]):
            best = (float(t[i]), float(t[j]))
        i = j + 1
    return None if best is None else 0.5 * (best[0] + best[1] - duration)


def estimate_period(v: np.ndarray, fs: float, fmin: float = PERIOD_FMIN,
                    fmax: float = PERIOD_FMAX) -> float:
    """Return the fundamental period [s] from the highest normalised-autocorrelation peak.

    The peak is sought in ``[1/fmax, 1/fmin]`` and refined by parabolic interpolation; NaN if none.
    """
    v = np.asarray(v, dtype=np.float64)
    v = v[np.isfinite(v)] - np.nanmean(v)
    lo, hi = max(1, int(fs / fmax)), min(v.size // 2, int(math.ceil(fs / fmin)))
    if hi <= lo + 2 or not v.any():
        return math.nan
    ac = sps.correlate(v, v, mode="full", method="fft")[v.size - 1:]
    ac = ac / (ac[0] * (v.size - np.arange(v.size)) / v.size)
    seg = ac[lo:hi + 1]
    peaks, _ = sps.find_peaks(seg)
    if peaks.size == 0:
        return math.nan
    best = seg[peaks].max()
    k = lo + int(peaks[np.argmax(seg[peaks] >= 0.9 * best)])  # first near-best: not a multiple
    lag = k + _parabolic(ac, k)
    # refine on the farthest multiple of the period inside half the window (error / m)
    m = int((v.size // 2) / lag)
    if m > 1:
        c = int(round(m * lag))
        w = max(2, int(0.1 * lag))
        km = c - w + int(np.argmax(ac[c - w:c + w + 1]))
        lag = (km + _parabolic(ac, km)) / m
    return lag / fs


def _parabolic(y: np.ndarray, k: int) -> float:
    if k <= 0 or k >= y.size - 1:
        return 0.0
    a, b, c = y[k - 1], y[k], y[k + 1]
    den = a - 2 * b + c
    return 0.0 if den == 0 else float(0.5 * (a - c) / den)


def corner_passages(v: np.ndarray, fs: float, period: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Return the times [s from sample 0] of the velocity drops and rises.

    These are the Helmholtz corner passages.
    """
    d = np.diff(np.nan_to_num(np.asarray(v, dtype=np.float64)))
    if not d.any() or not math.isfinite(period):
        return np.zeros(0), np.zeros(0)
    dist = max(1, int(0.5 * period * fs))

    def find(sig):
        p, _ = sps.find_peaks(sig, height=CORNER_THRESHOLD * sig.max(), distance=dist)
        return np.array([(k + 0.5 + _parabolic(sig, int(k))) / fs for k in p])

    return find(-d), find(d)


def _corner_fraction(drops: np.ndarray, rises: np.ndarray, period: float) -> float:
    fr = []
    for t in drops:
        later = rises[rises > t]
        if later.size and later[0] - t < period:
            fr.append((later[0] - t) / period)
    return float(np.median(fr)) if fr else math.nan


@dataclass
class Comparison:
    """Aligned motions and the metrics (see the module docstring)."""

    metrics: dict
    component: str
    quantity: str
    fs: float
    t: np.ndarray                   # grid times on the reference (sim) time axis [s]
    reference: dict = field(default_factory=dict)   # component -> aligned array
    other: dict = field(default_factory=dict)
    labels: tuple[str, str] = ("simulation", "video")


def _as_quantity(m: Motion, quantity: str) -> Motion:
    if m.quantity == quantity:
        return m
    out = {}
    for c in ("x", "y"):
        v = getattr(m, c)
        if v is None:
            out[c] = None
        elif quantity == "velocity":
            out[c] = np.gradient(v) * m.fs
        else:
            u = np.cumsum(v) / m.fs
            out[c] = u - np.nanmean(u)
    return replace(m, x=out["x"], y=out["y"], quantity=quantity)


def compare(reference: Motion, other: Motion, *, component: str = "x",
            start: float | None = None, max_lag: float = 0.01, period_lock: bool = True,
            ) -> Comparison:
    """Align ``other`` to ``reference`` and compute the metrics.

    :param component: ``"x"`` or ``"y"``, the component used for the alignment.
    :param start: reference time [s] at which the other's first sample is placed before the
        lag search; default: centred in the reference.
    :param max_lag: half-width of the lag window [s].
    :param period_lock: search only +-P/2 around ``start`` (P from the reference), i.e. pick
        the phase within one period rather than a whole-period shift (default); False
        searches +-``max_lag``.
    """
    if component not in ("x", "y"):
        raise ParameterError("component", component, "{x, y}")
    if not (max_lag >= 0 and math.isfinite(max_lag)):
        raise ParameterError("max_lag", max_lag, "[0, inf)")
    other = _as_quantity(other, reference.quantity)
    ref_v, oth_v = reference.component(component), other.component(component)
    fs = min(reference.fs, other.fs)
    ref_t = reference.t0 + np.arange(ref_v.size) / reference.fs
    period = estimate_period(ref_v[np.isfinite(ref_v)], reference.fs)
    if period_lock:
        if not math.isfinite(period):
            raise DataFileError(reference.source, None,
                                "period_lock: no period found in the reference")
        max_lag = 0.5 * period
    dur = other.duration
    if start is None:
        start = reference.t0 + 0.5 * (reference.duration - dur)
    lo, hi = start - max_lag, start + dur + max_lag
    if lo < ref_t[0] - 1e-12 or hi > ref_t[-1] + 1.0 / reference.fs + 1e-12:
        raise ParameterError(
            "start", start, f"[{ref_t[0] + max_lag:.6g}, {ref_t[-1] - dur - max_lag:.6g}] s: "
            f"the {other.label} ({dur:.4g} s) plus the lag window (+-{max_lag:.4g} s) must "
            f"lie inside the {reference.label} ({ref_t[0]:.4g}-{ref_t[-1]:.4g} s)")
    n = int(math.floor(dur * fs))
    k_max = int(math.floor(max_lag * fs))
    t_o = np.arange(n) / fs
    o = resample(other.t0 + np.arange(oth_v.size) / other.fs, oth_v, other.fs,
                 other.t0 + t_o, fs)
    grid = start - k_max / fs + np.arange(n + 2 * k_max) / fs
    r = resample(ref_t, ref_v, reference.fs, grid, fs)
    if np.isnan(o).any() or np.isnan(r).any():
        raise DataFileError(reference.source, None, "the compared window contains gaps "
                            "(missing samples); choose another start")
    lag, rho = _best_lag(r, o, fs, k_max)
    # the other(t_o) ~ reference(start + t_o - lag); sample the reference there exactly
    t_ref = start + t_o - lag
    ref_al = {c: resample(ref_t, reference.component(c), reference.fs, t_ref, fs)
              for c in ("x", "y") if getattr(reference, c) is not None
              and getattr(other, c) is not None}
    oth_al = {c: resample(other.t0 + np.arange(other.component(c).size) / other.fs,
                          other.component(c), other.fs, other.t0 + t_o, fs) for c in ref_al}
    metrics = _metrics(ref_al, oth_al, component, fs, lag, rho, period, max_lag,
                       reference.quantity)
    metrics.update(_beta_range("reference", reference, t_ref[0], t_ref[-1]),
                   **_beta_range("other", other, other.t0, other.t0 + t_o[-1]),
                   window_reference_s=[float(t_ref[0]), float(t_ref[-1])])
    metrics.update(start_s=float(start), position_reference_m=reference.position,
                   position_other_m=other.position,
                   position_mismatch_m=float(other.position - reference.position),
                   quantity=reference.quantity, component=component,
                   period_lock=bool(period_lock), frames=int(n), fs_hz=float(fs))
    if abs(metrics["position_mismatch_m"]) > POSITION_TOLERANCE:
        metrics["warning"] = (f"the {other.label} point is {other.position:.4f} m from the "
                              f"bridge, the {reference.label} probe {reference.position:.4f} m")
    metrics["reading"] = reading(metrics, (reference.label, other.label))
    return Comparison(metrics, component, reference.quantity, fs, t_ref, ref_al, oth_al,
                      (reference.label, other.label))


def _beta_range(side: str, m: Motion, t_from: float, t_to: float) -> dict:
    """``beta_<side>_min``/``_max`` [1] of ``m`` over ``[t_from, t_to]`` [s] (NaN if unknown)."""
    w = np.zeros(0) if m.beta is None else m.beta[
        max(0, int(math.floor((t_from - m.t0) * m.fs))):int(math.ceil((t_to - m.t0) * m.fs)) + 1]
    w = w[np.isfinite(w)]
    lo, hi = (float(w.min()), float(w.max())) if w.size else (math.nan, math.nan)
    return {f"beta_{side}_min": lo, f"beta_{side}_max": hi}


def _beta_text(lo: float, hi: float) -> str:
    if not math.isfinite(lo):
        return "beta unknown"
    return f"beta = {lo:.3f}" if same_beta(lo, hi) else f"beta = {lo:.3f}-{hi:.3f} (moving)"


def reading(metrics: dict, labels: tuple[str, str]) -> str:
    """Return one line: the bow position of each compared window and what the figures say.

    For example ``simulation at beta = 0.100 (t 1.10-1.15 s) vs video beta = 0.100: shapes agree
    (corr 0.998, NRMSE 0.06, amplitude ratio 0.99)``. Bow positions that differ beyond
    :data:`BETA_TOLERANCE` make amplitudes incomparable whatever the correlation.
    """
    ref, oth = labels
    r_lo, r_hi = metrics["beta_reference_min"], metrics["beta_reference_max"]
    o_lo, o_hi = metrics["beta_other_min"], metrics["beta_other_max"]
    t0, t1 = metrics["window_reference_s"]
    rho, nrmse, ratio = metrics["correlation"], metrics["nrmse"], metrics["amplitude_ratio"]
    known = all(math.isfinite(b) for b in (r_lo, r_hi, o_lo, o_hi))
    if known and not (same_beta(r_lo, o_lo) and same_beta(r_hi, o_hi)):
        verdict = "different bow positions, so amplitudes are not comparable"
    elif rho >= AGREE_CORRELATION and nrmse <= AGREE_NRMSE:
        verdict = "shapes agree"
    elif rho >= AGREE_CORRELATION:
        verdict = "shapes agree, amplitudes differ"
    else:
        verdict = "shapes differ"
    return (f"{ref} at {_beta_text(r_lo, r_hi)} (t {t0:.2f}-{t1:.2f} s) vs {oth} "
            f"{_beta_text(o_lo, o_hi)}: {verdict} (corr {rho:.3f}, NRMSE {nrmse:.2f}, "
            f"amplitude ratio {ratio:.2f})")


def _best_lag(r: np.ndarray, o: np.ndarray, fs: float, k_max: int) -> tuple[float, float]:
    """Lag [s] (other late) maximising Pearson r between ``o`` and windows of ``r``."""
    n = o.size
    oc = o - o.mean()
    num = sps.correlate(r, oc, mode="valid", method="fft")      # sum_i r[k+i] oc[i]
    c1 = np.concatenate([[0.0], np.cumsum(r)])
    c2 = np.concatenate([[0.0], np.cumsum(r * r)])
    s1 = c1[n:] - c1[:-n]
    s2 = c2[n:] - c2[:-n]
    var = np.maximum(s2 - s1 * s1 / n, 1e-300)
    rho = num / np.sqrt(var * float(oc @ oc) + 1e-300)
    k = int(np.argmax(rho))
    frac = _parabolic(rho, k)
    # window k starts at start - k_max/fs + k/fs = start - lag  ->  lag = (k_max - k)/fs
    return (k_max - (k + frac)) / fs, float(rho[k])


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(v))))


def _metrics(ref: dict, oth: dict, comp: str, fs: float, lag: float, rho: float,
             period_ref_window: float, max_lag: float, quantity: str) -> dict:
    a, b = ref[comp], oth[comp]
    p_ref, p_oth = estimate_period(a, fs), estimate_period(b, fs)
    err = (b - b.mean()) - (a - a.mean())  # a tracking origin is arbitrary: compare about means
    m = {"lag_s": float(lag), "max_lag_s": float(max_lag), "correlation": rho,
         "period_reference_s": p_ref, "period_other_s": p_oth,
         "period_reference_run_s": period_ref_window,
         "period_ratio": p_oth / p_ref if p_ref else math.nan,
         "rms_error": _rms(err), "nrmse": _rms(err) / max(_rms(b - b.mean()), 1e-300),
         "amplitude_ratio": _rms(b - b.mean()) / max(_rms(a - a.mean()), 1e-300),
         "gain": float((b - b.mean()) @ (a - a.mean()) / max((a - a.mean()) @ (a - a.mean()),
                                                              1e-300))}
    for side, d in (("reference", ref), ("other", oth)):
        if "x" in d and "y" in d:
            m[f"yx_ratio_{side}"] = _rms(d["y"] - d["y"].mean()) / max(
                _rms(d["x"] - d["x"].mean()), 1e-300)
    p = p_ref if math.isfinite(p_ref) else p_oth
    vel = {}
    for side, v in (("reference", a), ("other", b)):
        vel[side] = corner_passages(v if quantity == "velocity" else np.gradient(v) * fs, fs, p)
        m[f"corner_fraction_{side}"] = _corner_fraction(*vel[side], p)
    dr, do = vel["reference"][0], vel["other"][0]
    if dr.size and do.size and math.isfinite(p):
        diffs = [((t - dr[np.argmin(np.abs(dr - t))]) + 0.5 * p) % p - 0.5 * p for t in do]
        m["corner_offset_s"] = float(np.median(diffs))
    else:
        m["corner_offset_s"] = math.nan
    return m


def format_metrics(metrics: dict, labels: tuple[str, str]) -> str:
    """Return the metrics as an aligned two-column text block, then the one-line reading."""
    ref, oth = labels
    rows = [
        ("lag (other late)", f"{metrics['lag_s'] * 1e3:+.4f} ms "
                             f"(window +-{metrics['max_lag_s'] * 1e3:.3f} ms"
                             f"{', period-locked' if metrics['period_lock'] else ''})"),
        ("placed at", f"{metrics['start_s']:.4f} s of {ref} time (before the lag)"
                      + (f": {metrics['placement']}" if metrics.get("placement") else "")),
        ("correlation", f"{metrics['correlation']:.4f}"),
        (f"period {ref}", f"{metrics['period_reference_s'] * 1e3:.4f} ms"),
        (f"period {oth}", f"{metrics['period_other_s'] * 1e3:.4f} ms"),
        ("RMS error", f"{metrics['rms_error']:.4g} "
                      f"{'m' if metrics['quantity'] == 'displacement' else 'm/s'} "
                      f"(NRMSE {metrics['nrmse']:.3f})"),
        (f"amplitude ratio {oth}/{ref}", f"{metrics['amplitude_ratio']:.4f} "
                                         f"(LS gain {metrics['gain']:.4f})"),
    ]
    for side, name in (("reference", ref), ("other", oth)):
        if f"yx_ratio_{side}" in metrics:
            rows.append((f"Y/X amplitude {name}", f"{metrics[f'yx_ratio_{side}']:.4f}"))
    rows += [(f"corner fraction {ref}", f"{metrics['corner_fraction_reference']:.4f}"),
             (f"corner fraction {oth}", f"{metrics['corner_fraction_other']:.4f}"),
             ("corner timing offset", f"{metrics['corner_offset_s'] * 1e6:+.1f} us"),
             ("point from the bridge", f"{metrics['position_reference_m']:.4f} m ({ref}), "
                                       f"{metrics['position_other_m']:.4f} m ({oth})")]
    w = max(len(k) for k, _ in rows)
    out = [f"{k:<{w}}  {v}" for k, v in rows]
    if "warning" in metrics:
        out.append(f"WARNING: {metrics['warning']}")
    out.append(metrics["reading"])
    return "\n".join(out)


def _place_trace(run: Run, duration: float, margin: float,
                 beta: float | None) -> tuple[str, float | None]:
    """Return where a trace goes without ``--start``: the placement note and the start [s].

    The start is None when the trace is centred in the run.
    """
    if beta is not None:
        start = helmholtz_start(run, duration, margin, beta)
        if start is not None:
            return f"the longest Helmholtz span at the trace's beta = {beta:g}", start
    start = helmholtz_start(run, duration, margin)
    if start is None:
        return "centred in the run (no Helmholtz span long enough)", None
    return ("the longest Helmholtz span" + ("" if beta is None else
                                            f" (none at the trace's beta = {beta:g})"), start)


def compare_trace(run: Run, tr: VideoTrace, *, quantity: str | None = None,
                  component: str = "x", start: float | None = None, max_lag: float = 0.01,
                  period_lock: bool = True) -> Comparison:
    """Compare a video trace with a run (see :func:`compare`).

    Without ``start`` the trace goes into the run's Helmholtz span at its beta
    (:func:`_place_trace`), which ``metrics["placement"]`` notes.
    """
    q = quantity or tr.quantity
    other = motion_from_trace(tr.as_velocity() if q == "velocity" else tr.as_displacement(),
                              label="video (SYNTHETIC)" if tr.synthetic else "video")
    with _reading(run) as r:  # a path is opened once
        ref = motion_from_run(r, q)
        placement = "--start"
        if start is None:
            placement, start = _place_trace(r, other.duration, max_lag, tr.beta)
    res = compare(ref, other, component=component, start=start, max_lag=max_lag,
                  period_lock=period_lock)
    res.metrics["placement"] = placement
    return res
