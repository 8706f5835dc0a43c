"""Bridge admittance: measured FRFs, the modal fit of spec §6.3, and Fig. 1-style plots.

* :func:`load_frf` reads a measured admittance matrix (Y_xx, Y_yy, Y_xy in s/kg) from CSV or
  NPZ (formats in ``docs/admittance.md``); :func:`write_frf` writes the same formats.
* :func:`identify_poles` is a simple starter for f_k and Q_k (conductance peak picking with
  half-power Q) for users without a pole table.
* :func:`fit_modal_table` is the fit of §6.3: frequencies and Q fixed, NNLS for
  A_k = cos²θ_k/m_k and B_k = sin²θ_k/m_k, the quadrant from an unconstrained fit of Y_xy,
  fixture modes dropped. :func:`write_body_table` writes the result in the format that
  :func:`bowsim_core.io.data.load_body_table` reads.
* :func:`plot_admittance` draws |Y| in dB re 1 s/kg against log frequency, three panels.

Convention e^{+iωt}, Y = velocity/force (§2, §6.1).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import nnls
from scipy.signal import find_peaks

from bowsim_core.errors import DataFileError, ParameterError
from bowsim_core.io.data import ModalTable, parse_number
from bowsim_core.io.outputs import atomic_output
from bowsim_core.model.body import admittance

COMPONENTS = ("xx", "yy", "xy")
"""The three independent admittances of the 2x2 bridge matrix (Y_yx = Y_xy, reciprocity)."""

CSV_COLUMNS = ("f_hz", "Re_Yxx", "Im_Yxx", "Re_Yyy", "Im_Yyy", "Re_Yxy", "Im_Yxy")
"""Header of an FRF CSV file (any order; units Hz and s/kg)."""

NPZ_KEYS = ("f_hz", "Y_xx", "Y_yy", "Y_xy")
"""Arrays of an FRF NPZ file: f_hz real, the Y's complex (or real), all 1-D of one length."""

FIXTURE_CUTOFF_HZ = 10.0
"""Modes below this frequency are fixture (suspension) modes and are dropped (§6.3 step 5)."""

DETECTION_SIGMAS = 3.0
"""An amplitude A_k or B_k counts as detected when it exceeds this many standard errors."""


@dataclass(frozen=True)
class FRF:
    """A measured 2x2 bridge admittance on increasing frequencies.

    :param f_hz: frequencies [Hz], strictly increasing, > 0.
    :param Y_xx: bowing-direction admittance [s/kg], complex, e^{+iωt}.
    :param Y_yy: admittance perpendicular to the bowing direction [s/kg].
    :param Y_xy: cross admittance Y_xy = Y_yx [s/kg].
    :param source: where it came from (file path or a description).
    :param synthetic: True if made from a SYNTHETIC table (a comment containing ``SYNTHETIC``);
        a fit to it is marked SYNTHETIC too.
    """

    f_hz: np.ndarray
    Y_xx: np.ndarray
    Y_yy: np.ndarray
    Y_xy: np.ndarray
    source: str = "<memory>"
    synthetic: bool = False

    def component(self, name: str) -> np.ndarray:
        """Return the admittance ``"xx"``, ``"yy"`` or ``"xy"`` [s/kg]."""
        return {"xx": self.Y_xx, "yy": self.Y_yy, "xy": self.Y_xy}[name]

    def band(self, f_lo: float, f_hi: float) -> FRF:
        """Return the points with ``f_lo <= f_hz <= f_hi``."""
        sel = (self.f_hz >= f_lo) & (self.f_hz <= f_hi)
        return FRF(self.f_hz[sel], self.Y_xx[sel], self.Y_yy[sel], self.Y_xy[sel],
                   f"{self.source} [{f_lo:g}, {f_hi:g}] Hz", self.synthetic)


# --- FRF files ---------------------------------------------------------------------------------

def load_frf(path: str | Path) -> FRF:
    """Read a measured FRF from ``.csv`` or ``.npz`` (formats in ``docs/admittance.md``).

    :param path: the file; the format follows the extension.
    :raises DataFileError: naming the file, the line (CSV) or key (NPZ) and the problem.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".npz"):
        raise DataFileError(path, None, f"unknown FRF format {suffix!r} (expected .csv or .npz)")
    if not path.is_file():
        raise DataFileError(path, None, "no such file")
    f, yxx, yyy, yxy, synthetic = _read_csv(path) if suffix == ".csv" else _read_npz(path)
    return FRF(f, yxx, yyy, yxy, str(path), synthetic)


def _read_csv(path: Path):
    header: list[str] | None = None
    rows: list[list[float]] = []
    lines: list[int] = []
    synthetic = False
    try:
        content = path.read_text(encoding="utf-8-sig")  # tolerates a spreadsheet's BOM
    except UnicodeDecodeError as exc:
        raise DataFileError(path, None, f"not UTF-8 text ({exc.reason})") from None
    for lineno, raw in enumerate(content.splitlines(), start=1):
        text = raw.strip()
        if not text or text.startswith("#"):
            synthetic = synthetic or "SYNTHETIC" in text
            continue
        cells = [c.strip() for c in next(csv.reader([text]))]
        if header is None:
            header = _check_header(path, lineno, cells)
            continue
        if len(cells) != len(header):
            raise DataFileError(path, lineno, f"{len(cells)} columns, the header has "
                                              f"{len(header)}")
        rows.append([parse_number(path, lineno, name, cell)
                     for name, cell in zip(header, cells, strict=True)])
        lines.append(lineno)
    if header is None:
        raise DataFileError(path, None, f"empty file (expected the header {','.join(CSV_COLUMNS)})")
    if len(rows) < 2:
        raise DataFileError(path, None, f"{len(rows)} data rows; at least 2 are needed")
    data = np.array(rows)
    col = {name: data[:, i] for i, name in enumerate(header)}
    f = col["f_hz"]
    bad = np.nonzero(np.diff(f) <= 0)[0]
    if bad.size:
        i = bad[0] + 1
        raise DataFileError(path, lines[i], f"f_hz = {float(f[i])!r} is not greater than the "
                                            f"previous {float(f[i - 1])!r} (frequencies must "
                                            "strictly increase)")
    if f[0] <= 0:
        raise DataFileError(path, lines[0], f"f_hz = {float(f[0])!r} must be > 0")
    Y = tuple(col[f"Re_Y{c}"] + 1j * col[f"Im_Y{c}"] for c in COMPONENTS)
    return (f, *Y, synthetic)


def _check_header(path: Path, lineno: int, cells: list[str]) -> list[str]:
    try:
        float(cells[0])
    except ValueError:
        pass
    else:
        raise DataFileError(path, lineno, f"no header line: expected {','.join(CSV_COLUMNS)} "
                                          "before the data")
    unknown = [c for c in cells if c not in CSV_COLUMNS]
    if unknown:
        raise DataFileError(path, lineno, f"unknown column {unknown[0]!r} in the header "
                                          f"(expected {','.join(CSV_COLUMNS)})")
    dup = sorted({c for c in cells if cells.count(c) > 1})
    if dup:
        raise DataFileError(path, lineno, f"column {dup[0]!r} appears twice in the header")
    missing = [c for c in CSV_COLUMNS if c not in cells]
    if missing:
        raise DataFileError(path, lineno, f"missing column {missing[0]!r} in the header "
                                          f"(expected {','.join(CSV_COLUMNS)})")
    return cells


def _read_npz(path: Path):
    try:
        npz = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise DataFileError(path, None, f"not a readable .npz file ({exc})") from None
    with npz:
        comments = npz["comments"] if "comments" in npz.files else np.array([], str)
        if comments.ndim != 1 or comments.dtype.kind != "U":
            raise DataFileError(path, None, f"key 'comments': expected a 1-D array of strings, "
                                            f"got dtype {comments.dtype}, shape {comments.shape}")
        synthetic = any("SYNTHETIC" in c for c in comments)
        missing = [k for k in NPZ_KEYS if k not in npz.files]
        if missing:
            raise DataFileError(path, None, f"missing key {missing[0]!r} (required keys: "
                                            f"{', '.join(NPZ_KEYS)})")
        arrays = []
        for key in NPZ_KEYS:
            try:
                a = npz[key]
            except ValueError as exc:  # object arrays need pickle, which we refuse
                raise DataFileError(path, None, f"key {key!r}: {exc}") from None
            if a.ndim != 1:
                raise DataFileError(path, None, f"key {key!r}: shape {a.shape}, expected 1-D")
            if len(arrays) and a.shape != arrays[0].shape:
                raise DataFileError(path, None, f"key {key!r}: shape {a.shape} differs from "
                                                f"f_hz {arrays[0].shape}")
            if a.dtype.kind not in ("f", "i", "u", "c") or (key == "f_hz" and a.dtype.kind == "c"):
                raise DataFileError(path, None, f"key {key!r}: dtype {a.dtype} is not "
                                                f"{'real' if key == 'f_hz' else 'numeric'}")
            bad = np.nonzero(~np.isfinite(a))[0]
            if bad.size:
                raise DataFileError(path, None, f"key {key!r}: element {bad[0]} = "
                                                f"{a[bad[0]].item()!r} is not finite")
            arrays.append(a.astype(float if key == "f_hz" else complex))
    f = arrays[0]
    if f.size < 2:
        raise DataFileError(path, None, f"key 'f_hz': {f.size} points; at least 2 are needed")
    bad = np.nonzero(np.diff(f) <= 0)[0]
    if bad.size:
        i = bad[0] + 1
        raise DataFileError(path, None, f"key 'f_hz': element {i} = {float(f[i])!r} is not "
                                        f"greater than element {i - 1} = {float(f[i - 1])!r} "
                                        "(frequencies must strictly increase)")
    if f[0] <= 0:
        raise DataFileError(path, None, f"key 'f_hz': element 0 = {float(f[0])!r} must be > 0")
    return (*arrays, synthetic)


def write_frf(path: str | Path, frf: FRF, comments: Sequence[str] = ()) -> None:
    """Write an FRF as ``.csv`` (``# `` comment lines) or ``.npz`` (key ``comments``).

    :param path: output file; the format follows the extension.
    :param frf: the admittances [s/kg] on their frequencies [Hz].
    :param comments: provenance lines for the CSV header.
    """
    path = Path(path)
    comments = list(comments)
    if frf.synthetic and not any("SYNTHETIC" in c for c in comments):
        comments.insert(0, "SYNTHETIC data")
    if path.suffix.lower() == ".npz":
        with atomic_output(path) as tmp:
            np.savez(tmp, f_hz=frf.f_hz, Y_xx=frf.Y_xx, Y_yy=frf.Y_yy, Y_xy=frf.Y_xy,
                     comments=np.array(comments, dtype=str))
        return
    if path.suffix.lower() != ".csv":
        raise ParameterError("output", str(path), "a file name ending in .csv or .npz")
    cols = [frf.f_hz]
    for c in COMPONENTS:
        cols += [frf.component(c).real, frf.component(c).imag]
    with atomic_output(path) as tmp, open(tmp, "w") as fh:
        fh.write("# bowsim FRF (bridge admittance), units: f_hz in Hz, Y in s/kg, e^{+iwt}\n")
        for line in comments:
            fh.write(f"# {line}\n")
        fh.write(",".join(CSV_COLUMNS) + "\n")
        for row in np.column_stack(cols):
            fh.write(",".join(f"{v:.10g}" for v in row) + "\n")


# --- modal basis and synthetic FRFs -------------------------------------------------------------

def modal_basis(f_hz: np.ndarray, f_k: np.ndarray, Q_k: np.ndarray) -> np.ndarray:
    """Unit-mass mode admittances G'_k(ω) = iω / (ω_k² − ω² + iωω_k/Q_k) (§6.3 step 1).

    Parameters
    ----------
    f_hz : (P,) float array
        Evaluation frequencies [Hz].
    f_k, Q_k : (K,) float arrays
        Mode frequencies [Hz] and quality factors.

    Returns
    -------
    (P, K) complex array [s/kg per 1/kg]: column k times A_k is mode k's share of Y_xx.
    """
    w = 2.0 * np.pi * np.asarray(f_hz, float)[:, None]
    w_k = 2.0 * np.pi * np.asarray(f_k, float)[None, :]
    return 1j * w / (w_k**2 - w**2 + 1j * w * w_k / np.asarray(Q_k, float)[None, :])


def table_frf(table: ModalTable, f_hz: np.ndarray, noise: float = 0.0, seed: int = 0,
              source: str = "<table>") -> FRF:
    """Return the Eq. (1') admittances of a modal table, optionally with relative complex noise.

    :param table: modal table (f_hz, Q, m_kg, theta_deg).
    :param f_hz: frequencies [Hz].
    :param noise: rms magnitude of the relative complex error ε in Y·(1 + ε): Re ε and Im ε
        are independent normal with standard deviation ``noise/√2``; one draw per point and
        component.
    :param seed: seed of ``numpy.random.default_rng``.
    """
    if not (noise >= 0.0 and math.isfinite(noise)):
        raise ParameterError("noise", noise, "[0, inf)")
    f_hz = np.asarray(f_hz, float)
    Y = admittance(f_hz, table, "modal_2d")
    rng = np.random.default_rng(seed)
    out = []
    for y in Y:
        eps = rng.standard_normal(y.size) + 1j * rng.standard_normal(y.size)
        out.append(y * (1.0 + eps * (noise / math.sqrt(2))))
    return FRF(f_hz, *out, source=source, synthetic=table.synthetic)


# --- pole identification -------------------------------------------------------------------------

def identify_poles(frf: FRF, band: tuple[float, float] | None = None,
                   min_prominence: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Starter estimate of the mode frequencies and Q from peaks of the conductance trace.

    Peaks of Re(Y_xx + Y_yy) = Σ_k Re G'_k / m_k (independent of the mode angles, so modes
    nearly along Y are found too) give f_k. For one mode Re G'_k halves at the half-power
    points, so Q_k = f_k/(2 δf) with δf the half width at half maximum. δf is taken on the side
    where the conductance falls to half before rising again toward a neighbour (the smaller
    one if both do), so a close neighbour does not widen it; a peak with no such side is
    skipped. Only modes that make their own conductance peak are found: where modes overlap
    (half-power bandwidth larger than the spacing, above about 2 kHz for the default table)
    several merge into one peak. Check and edit the result before fitting.

    :param frf: measured FRF.
    :param band: (f_lo, f_hi) [Hz] to search; default the whole FRF.
    :param min_prominence: a peak must stand out by this fraction of |Y_xx + Y_yy| at it
        (rejects noise).
    :returns: (f_k [Hz], Q_k), increasing in frequency.
    """
    lo, hi = _band(frf, band)
    sub = frf.band(lo, hi)
    if not 0.0 < min_prominence < 1.0:
        raise ParameterError("min_prominence", min_prominence, "(0, 1)")
    trace = sub.Y_xx + sub.Y_yy
    g = trace.real
    # prominence relative to |trace|: noise on Re is a fraction of |Y|, not of Re Y
    peaks, _ = find_peaks(g, prominence=min_prominence * np.abs(trace))
    peaks = peaks[g[peaks] > 0]
    f_k, Q_k = [], []
    bounds = np.concatenate([[0], peaks, [g.size - 1]])
    for n, i in enumerate(peaks):
        widths = [w for w in (_half_width(sub.f_hz, g, i, bounds[n]),
                              _half_width(sub.f_hz, g, i, bounds[n + 2])) if w is not None]
        if widths:  # one-sided half width: the side not cut short by a neighbouring mode
            f_k.append(sub.f_hz[i])
            Q_k.append(sub.f_hz[i] / (2.0 * min(widths)))
    return np.array(f_k), np.array(Q_k)


def _half_width(f: np.ndarray, g: np.ndarray, i: int, end: int) -> float | None:
    """Return |f_half − f[i]| where g first falls to g[i]/2, or None if it does not.

    g is searched between peak i and the lowest point of g on the way to index ``end`` (the
    next peak or the band end).
    """
    seg = np.arange(i, end + 1) if end > i else np.arange(i, end - 1, -1)
    seg = seg[:int(np.argmin(g[seg])) + 1]
    below = np.nonzero(g[seg] <= 0.5 * g[i])[0]
    if below.size == 0:
        return None
    j, prev = seg[below[0]], seg[below[0] - 1]
    return abs(np.interp(0.5 * g[i], [g[j], g[prev]], [f[j], f[prev]]) - f[i])


# --- the modal fit of §6.3 ---------------------------------------------------------------------

@dataclass(frozen=True)
class ModalFit:
    """Result of :func:`fit_modal_table`. Arrays run over all input modes (fixture ones too).

    :param table: the fitted body table, fixture and absent modes dropped (ModalTable).
    :param names, f_hz, Q: the input modes.
    :param A, B: NNLS amplitudes cos²θ/m and sin²θ/m [1/kg]; ``sigma_A``, ``sigma_B`` their
        standard errors (unconstrained weighted least squares, noise scale from the residual).
    :param C: unconstrained Y_xy amplitudes [1/kg]; sgn(C) is the quadrant.
    :param theta_range_deg: (K, 2) array [deg], the interval of |θ| implied by A ± 3σ_A and
        B ± 3σ_B (``DETECTION_SIGMAS``); it reaches 0 (or 90) when B (or A) is not detected.
    :param kept: True for the modes in ``table``.
    :param dropped: (name, f_hz, reason) of every mode not in ``table``.
    :param band: (f_lo, f_hi) [Hz] used by the fit; ``n_points`` frequencies in it.
    :param misfit: weighted rms relative residual per component ``"xx"``, ``"yy"``, ``"xy"``
        (Y_xy reconstructed as Σ sgn(C)√(AB) G'_k, §6.3 step 4).
    :param source: the FRF's source (file path).
    """

    table: ModalTable
    names: tuple[str, ...]
    f_hz: np.ndarray
    Q: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    sigma_A: np.ndarray
    sigma_B: np.ndarray
    theta_range_deg: np.ndarray
    kept: np.ndarray
    dropped: tuple[tuple[str, float, str], ...]
    band: tuple[float, float]
    n_points: int
    misfit: dict[str, float]
    source: str

    def provenance(self) -> list[str]:
        """Comment lines describing the fit, for the body-table CSV."""
        lines = [
            f"fitted by bowsim admittance (spec 6.3) from {self.source}",
            *(["SYNTHETIC: the measurement was made from a synthetic table"]
              if self.table.synthetic else []),
            f"band {self.band[0]:g}-{self.band[1]:g} Hz, {self.n_points} points, weights 1/|Y|;"
            f" NNLS for A=cos^2(theta)/m, B=sin^2(theta)/m; sign of theta from a fit of Y_xy",
            "weighted rms relative misfit: " + ", ".join(f"Y_{c} {self.misfit[c]:.4f}"
                                                         for c in COMPONENTS),
        ]
        for name, f, reason in self.dropped:
            lines.append(f"dropped {name} ({f:g} Hz): {reason}")
        n = DETECTION_SIGMAS
        bounded = []
        for k in np.nonzero(self.kept)[0]:
            lo, hi = self.theta_range_deg[k]
            if self.B[k] <= n * self.sigma_B[k]:
                bounded.append(f"{self.names[k]} |theta| <= {hi:.1f} deg")
            elif self.A[k] <= n * self.sigma_A[k]:
                bounded.append(f"{self.names[k]} |theta| >= {lo:.1f} deg")
        if bounded:
            lines.append(f"angle only bounded (Y_yy or Y_xx share below {n:g} sigma): "
                         + "; ".join(bounded))
        return lines


def fit_modal_table(frf: FRF, f_k: Sequence[float], Q_k: Sequence[float],
                    names: Sequence[str] | None = None,
                    band: tuple[float, float] | None = None,
                    fixture_cutoff_hz: float = FIXTURE_CUTOFF_HZ) -> ModalFit:
    """Fit modal masses and angles at fixed frequencies and Q (spec §6.3).

    Parameters
    ----------
    frf : FRF
        Measured Y_xx, Y_yy, Y_xy [s/kg].
    f_k, Q_k : sequences of float
        Mode frequencies [Hz] and quality factors, fixture modes included (they are fitted,
        so that their tails do not leak into the body modes, then dropped).
    names : sequence of str, optional
        Mode names; default ``M1 … MK``.
    band : (float, float), optional
        Trusted band [Hz]; default the whole FRF.
    fixture_cutoff_hz : float
        Modes with f_k below this are dropped from the result (§6.3 step 5).

    Returns
    -------
    ModalFit
        With ``table.m_kg = 1/(A+B)`` [kg] and ``table.theta_deg = sgn(C)·atan(√(B/A))``.

    Notes
    -----
    Y_xx and Y_yy are each fitted by NNLS on real and imaginary parts stacked, each point
    weighted by 1/|Y_meas| (so that troughs count). Y_xy, which changes sign, is fitted by
    unconstrained least squares weighted by 1/√(|Y_xx||Y_yy|) [E], its natural scale
    (|Y_xy| ≤ √(|Y_xx||Y_yy|) for a single mode).
    """
    f_k = np.asarray(f_k, float)
    Q_k = np.asarray(Q_k, float)
    K = f_k.size
    if f_k.ndim != 1 or K == 0 or Q_k.shape != f_k.shape:
        raise ParameterError("modes", f"{f_k.shape} frequencies, {Q_k.shape} Q",
                             "two 1-D arrays of one nonzero length")
    for field, arr in (("f_k", f_k), ("Q_k", Q_k)):
        bad = np.nonzero(~(np.isfinite(arr) & (arr > 0)))[0]
        if bad.size:
            raise ParameterError(f"{field}[{bad[0]}]", float(arr[bad[0]]), "(0, inf)")
    names = tuple(f"M{i + 1}" for i in range(K)) if names is None else tuple(names)
    if len(names) != K:
        raise ParameterError("names", len(names), f"{K} names, one per mode")
    if not (fixture_cutoff_hz >= 0 and math.isfinite(fixture_cutoff_hz)):
        raise ParameterError("fixture_cutoff_hz", fixture_cutoff_hz, "[0, inf)")
    lo, hi = _band(frf, band)
    sub = frf.band(lo, hi)
    P = sub.f_hz.size
    if 2 * P < 3 * K:
        raise ParameterError("band", (lo, hi), f"a band with at least {math.ceil(1.5 * K)} "
                             f"points for {K} modes (it has {P})")
    for c in ("xx", "yy"):
        zero = np.nonzero(sub.component(c) == 0)[0]
        if zero.size:
            raise ParameterError(f"Y_{c}({sub.f_hz[zero[0]]:g} Hz)", 0.0,
                                 "nonzero values (the fit weights by 1/|Y|)")
    G = modal_basis(sub.f_hz, f_k, Q_k)
    w_xx = 1.0 / np.abs(sub.Y_xx)
    w_yy = 1.0 / np.abs(sub.Y_yy)
    w_xy = 1.0 / np.sqrt(np.abs(sub.Y_xx) * np.abs(sub.Y_yy))
    A, sigma_A = _weighted_fit(G, sub.Y_xx, w_xx, nonnegative=True)       # §6.3 step 2
    B, sigma_B = _weighted_fit(G, sub.Y_yy, w_yy, nonnegative=True)
    C, _ = _weighted_fit(G, sub.Y_xy, w_xy, nonnegative=False)            # §6.3 step 4
    sign = np.where(C < 0, -1.0, 1.0)
    theta = sign * np.degrees(np.arctan2(np.sqrt(B), np.sqrt(A)))        # §6.3 step 3
    with np.errstate(divide="ignore"):
        m = 1.0 / (A + B)
    n = DETECTION_SIGMAS
    theta_range = np.degrees(np.column_stack([
        np.arctan2(np.sqrt(np.maximum(B - n * sigma_B, 0)), np.sqrt(A + n * sigma_A)),
        np.arctan2(np.sqrt(B + n * sigma_B), np.sqrt(np.maximum(A - n * sigma_A, 0))),
    ]))
    dropped = []
    kept = np.ones(K, bool)
    for k in range(K):
        if f_k[k] < fixture_cutoff_hz:
            kept[k] = False
            dropped.append((names[k], float(f_k[k]),
                            f"fixture mode (below {fixture_cutoff_hz:g} Hz)"))
        elif A[k] + B[k] == 0:
            kept[k] = False
            dropped.append((names[k], float(f_k[k]), "A = B = 0: not seen in Y_xx or Y_yy"))
    recon = {"xx": G @ A, "yy": G @ B, "xy": G @ (sign * np.sqrt(A * B))}
    weights = {"xx": w_xx, "yy": w_yy, "xy": w_xy}
    misfit = {c: float(np.sqrt(np.mean(np.abs((recon[c] - sub.component(c)) * weights[c])**2)))
              for c in COMPONENTS}
    table = ModalTable(index=np.arange(1, kept.sum() + 1),
                       names=tuple(n_ for n_, k in zip(names, kept, strict=True) if k),
                       f_hz=f_k[kept], Q=Q_k[kept], m_kg=m[kept], theta_deg=theta[kept],
                       path=f"<fit to {frf.source}>", sha256="", synthetic=frf.synthetic)
    return ModalFit(table=table, names=names, f_hz=f_k, Q=Q_k, A=A, B=B, C=C,
                    sigma_A=sigma_A, sigma_B=sigma_B, theta_range_deg=theta_range, kept=kept,
                    dropped=tuple(dropped), band=(lo, hi), n_points=P, misfit=misfit,
                    source=frf.source)


def _weighted_fit(G: np.ndarray, y: np.ndarray, w: np.ndarray,
                  nonnegative: bool) -> tuple[np.ndarray, np.ndarray]:
    """Real x minimising ||w·(G x − y)|| over Re and Im stacked; x ≥ 0 if ``nonnegative``.

    Returns x and its standard errors from the unconstrained normal equations, with the noise
    scale estimated from the residual.
    """
    Gw = G * w[:, None]
    M = np.vstack([Gw.real, Gw.imag])
    b = np.concatenate([(y * w).real, (y * w).imag])
    scale = np.linalg.norm(M, axis=0)   # unit columns: amplitudes span decades
    Ms = M / scale
    # Reduce to K x K through the Gram matrix R^T R = Ms^T Ms (Cholesky; the unit-column basis
    # is well conditioned, cond ~ 10 for the default table): ||Ms x - b||^2 = ||R x - c||^2 +
    # ||b||^2 - ||c||^2 with c = R^-T Ms^T b.
    try:
        R = np.linalg.cholesky(Ms.T @ Ms).T
    except np.linalg.LinAlgError:
        raise ParameterError("modes", "a singular basis", "distinct modes (f_k, Q_k): two "
                             "columns G'_k coincide on the fitted band") from None
    c = np.linalg.solve(R.T, Ms.T @ b)
    if nonnegative:
        xs, _ = nnls(R, c, maxiter=50 * R.shape[1])
    else:
        xs = np.linalg.solve(R, c)
    rss = float(np.sum((R @ xs - c) ** 2) + max(b @ b - c @ c, 0.0))
    dof = max(M.shape[0] - M.shape[1], 1)
    R_inv = np.linalg.inv(R)
    cov = (R_inv @ R_inv.T) * (rss / dof)
    return xs / scale, np.sqrt(np.diag(cov)) / scale


def _band(frf: FRF, band: tuple[float, float] | None) -> tuple[float, float]:
    if band is None:
        return float(frf.f_hz[0]), float(frf.f_hz[-1])
    lo, hi = (float(b) for b in band)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise ParameterError("band", (lo, hi), "0 <= f_lo < f_hi, finite [Hz]")
    return lo, hi


# --- tables on disk ---------------------------------------------------------------------------

def write_body_table(path: str | Path, table: ModalTable, comments: Sequence[str] = ()) -> None:
    """Write a body table in the format of :func:`bowsim_core.io.data.load_body_table`.

    :param path: output CSV.
    :param table: modal table; ``m_kg`` in kg, ``theta_deg`` in degrees from +X toward +Y.
    :param comments: provenance lines, written as ``# `` comments above the header.
    """
    with atomic_output(path) as tmp, open(tmp, "w") as fh:
        for line in comments:
            fh.write(f"# {line}\n")
        fh.write("k,name,f_hz,Q,m_kg,theta_deg\n")
        for k, (name, f, q, m, th) in enumerate(zip(table.names, table.f_hz, table.Q,
                                                    table.m_kg, table.theta_deg,
                                                    strict=True), start=1):
            fh.write(f"{k},{name},{f:.10g},{q:.10g},{m:.10g},{th:.8f}\n")


def load_mode_list(path: str | Path) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """Read mode frequencies and Q for the fit: a CSV with columns ``f_hz`` and ``Q``.

    A ``name`` column is used when present; other columns (``k``, ``m_kg``, ``theta_deg`` of a
    body table) are ignored, so a body table is a valid mode list.

    :returns: (names, f_hz [Hz], Q).
    :raises DataFileError: on a missing column, a non-number or a non-positive value.
    """
    path = Path(path)
    if not path.is_file():
        raise DataFileError(path, None, "no such file")
    header = None
    names, f, q = [], [], []
    try:
        content = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataFileError(path, None, f"not UTF-8 text ({exc.reason})") from None
    for lineno, raw in enumerate(content.splitlines(), start=1):
        text = raw.strip()
        if not text or text.startswith("#"):
            continue
        cells = [c.strip() for c in next(csv.reader([text]))]
        if header is None:
            for need in ("f_hz", "Q"):
                if need not in cells:
                    raise DataFileError(path, lineno, f"missing column {need!r} in the "
                                                      "header (need f_hz and Q)")
            header = cells
            continue
        if len(cells) != len(header):
            raise DataFileError(path, lineno, f"{len(cells)} columns, the header has "
                                              f"{len(header)}")
        row = dict(zip(header, cells, strict=True))
        vals = []
        for col in ("f_hz", "Q"):
            try:
                v = float(row[col])
            except ValueError:
                raise DataFileError(path, lineno, f"column {col}: {row[col]!r} is not a "
                                                  "number") from None
            if not (math.isfinite(v) and v > 0):
                raise DataFileError(path, lineno, f"column {col}: {v!r} must be finite "
                                                  "and > 0")
            vals.append(v)
        names.append(row.get("name") or f"M{len(names) + 1}")
        f.append(vals[0])
        q.append(vals[1])
    if not f:
        raise DataFileError(path, None, "no modes")
    return tuple(names), np.array(f), np.array(q)


def write_mode_list(path: str | Path, f_k: np.ndarray, Q_k: np.ndarray,
                    comments: Sequence[str] = ()) -> None:
    """Write a mode list (``k,name,f_hz,Q``) that :func:`load_mode_list` reads."""
    with atomic_output(path) as tmp, open(tmp, "w") as fh:
        for line in comments:
            fh.write(f"# {line}\n")
        fh.write("k,name,f_hz,Q\n")
        for k, (f, q) in enumerate(zip(f_k, Q_k, strict=True), start=1):
            fh.write(f"{k},M{k},{f:.8g},{q:.6g}\n")


# --- plot ---------------------------------------------------------------------------------------

PLOT_F_RANGE = (20.0, 10000.0)
"""Frequency axis [Hz] of a table-only plot."""


def plot_admittance(path: str | Path, table: ModalTable | None = None,
                    measured: FRF | None = None, title: str | None = None) -> None:
    """Plot |Y_xx|, |Y_yy|, |Y_xy| in dB re 1 s/kg against log frequency (seed Fig. 1).

    With a measurement, it is drawn solid and the table's Eq. (1') reconstruction dashed on the
    measured frequencies; otherwise the table alone is drawn solid over 20 Hz-10 kHz.

    :param path: output file; ``.png`` or ``.svg`` (matplotlib Agg).
    :param table: modal table to reconstruct (optional).
    :param measured: measured FRF (optional).
    :param title: figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if table is None and measured is None:
        raise ParameterError("plot", None, "a table, a measurement, or both")
    path = Path(path)
    if path.suffix.lower() not in (".png", ".svg"):
        raise ParameterError("output", str(path), "a file name ending in .png or .svg")
    if measured is not None:
        f = measured.f_hz
    else:
        f = np.geomspace(*PLOT_F_RANGE, 4000)
    recon = admittance(f, table, "modal_2d") if table is not None else None
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7.0, 8.0))
    labels = ("(a) X-X", "(b) Y-Y", "(c) X-Y")
    for i, (ax, c) in enumerate(zip(axes, COMPONENTS, strict=True)):
        if measured is not None:
            ax.semilogx(f, _db(measured.component(c)), "k-", lw=0.8, label="measured")
        if recon is not None:
            style = "r--" if measured is not None else "k-"
            ax.semilogx(f, _db(recon[i]), style, lw=0.8, label="modal reconstruction (1')")
        ax.set_ylabel(f"|Y_{c}| [dB re 1 s/kg]")
        ax.set_title(labels[i], loc="left", fontsize=10)
        ax.grid(True, which="both", lw=0.3)
    axes[0].legend(loc="lower left", fontsize=8)
    axes[-1].set_xlabel("frequency [Hz]")
    axes[-1].set_xlim(f[0], f[-1])
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)


def _db(y: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 20.0 * np.log10(np.abs(y))
