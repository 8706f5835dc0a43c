"""High-speed-video traces of one point of a real string: import, resample, synthesise.

Design notes: docs/modules.md (`bowsim_core/analysis/trace.py`).
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import yaml
from scipy import signal as sps

from bowsim_core.errors import DataFileError, ParameterError, show
from bowsim_core.io import outputs
from bowsim_core.io.data import data_file, parse_number
from bowsim_core.model.params import BETA_RANGE

LENGTH_UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6}
VELOCITY_UNITS = {"m/s": 1.0, "mm/s": 1e-3}
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
KEYS = ("frame_rate", "position", "position_unit", "unit", "time_unit", "beta", "synthetic",
        "description")
#: Relative tolerance between ``frame_rate`` and the median frame interval of the time column.
FRAME_RATE_TOLERANCE = 0.01
MIN_FRAMES = 16
_META_LINE = re.compile(r"^#\s*([a-z][a-z0-9_]*)\s*:(.*)$")
EXAMPLE_TRACE = data_file("example_trace_synthetic.csv")


@dataclass(frozen=True)
class VideoTrace:
    """One tracked point of a string, in SI units.

    :param time: frame times [s], strictly increasing.
    :param x: X (bowing direction) displacement [m] or velocity [m/s], or None.
    :param y: Y displacement or velocity, or None.
    :param quantity: ``"displacement"`` or ``"velocity"``.
    :param position: distance of the point from the bridge [m].
    :param frame_rate: frames per second [Hz].
    :param beta: bow position of the filmed bowing, x_B/L [1], or None if not given.
    """

    time: np.ndarray
    x: np.ndarray | None
    y: np.ndarray | None
    quantity: str
    position: float
    frame_rate: float
    beta: float | None = None
    synthetic: bool = False
    description: str = ""
    source: str = "<memory>"
    meta: dict = field(default_factory=dict)

    @property
    def components(self) -> list[str]:
        """The components present, ``"x"`` and/or ``"y"``."""
        return [c for c in ("x", "y") if getattr(self, c) is not None]

    def component(self, name: str) -> np.ndarray:
        """``x`` or ``y``; a clear error if the trace lacks it."""
        v = getattr(self, name, None) if name in ("x", "y") else None
        if v is None:
            raise DataFileError(self.source, None, f"trace has no {name!r} column "
                                f"(it has {', '.join(self.components)})")
        return v

    def as_velocity(self) -> VideoTrace:
        """Return the trace as velocity (displacement differentiated, central differences)."""
        if self.quantity == "velocity":
            return self
        d = {c: np.gradient(getattr(self, c), self.time) for c in self.components}
        return replace(self, quantity="velocity", **d)

    def as_displacement(self) -> VideoTrace:
        """Return the trace as displacement (velocity integrated, trapezoidal, mean removed)."""
        if self.quantity == "displacement":
            return self
        d = {}
        for c in self.components:
            v = getattr(self, c)
            u = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(self.time))])
            d[c] = u - u.mean()
        return replace(self, quantity="displacement", **d)


def _parse_bool(value, where: str, key: str) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("true", "yes", "1"):
        return True
    if text in ("false", "no", "0"):
        return False
    raise DataFileError(where, None, f"{key} = {value!r} is not one of true, false")


def _metadata(path: Path, header: dict, line_of: dict) -> dict:
    """Merge the CSV header comments with the sidecar YAML (if any) and validate them."""
    meta = dict(header)
    sidecar = path.with_suffix(".yaml")
    if sidecar.is_file():
        try:
            side = yaml.safe_load(sidecar.read_text()) or {}
        except yaml.YAMLError as exc:
            raise DataFileError(sidecar, None, f"not valid YAML ({exc})") from exc
        if not isinstance(side, dict):
            raise DataFileError(sidecar, None, "must be a mapping of metadata keys")
        for k, v in side.items():
            if k in meta and str(meta[k]).strip() != str(v).strip():
                raise DataFileError(sidecar, None, f"{k} = {v!r} disagrees with the CSV header "
                                    f"({meta[k]!r}, line {line_of[k]})")
            meta[k] = v
    unknown = sorted(set(meta) - set(KEYS))
    if unknown:
        raise DataFileError(path, line_of.get(unknown[0]), f"unknown metadata key "
                            f"{unknown[0]!r}; allowed: {', '.join(KEYS)}")
    for k in ("frame_rate", "position", "unit"):
        if k not in meta:
            raise DataFileError(path, None, f"metadata key {k!r} is missing (give it as "
                                f"'# {k}: ...' in the CSV header or in {sidecar.name})")
    return meta


def _number(meta: dict, key: str, path: Path, line_of: dict, hi: float = math.inf) -> float:
    """``meta[key]`` as a number in ``(0, hi)``."""
    try:
        v = float(meta[key])
    except (TypeError, ValueError):
        raise DataFileError(path, line_of.get(key), f"{key} = {meta[key]!r} is not a number"
                            ) from None
    if not (0 < v < hi):
        raise DataFileError(path, line_of.get(key),
                            f"{key} = {meta[key]!r} is outside the allowed range (0, {hi:g})")
    return v


def load_trace(path: str | os.PathLike) -> VideoTrace:
    """Read a trace CSV (and its sidecar YAML); see the module docstring for the format.

    :raises DataFileError: naming the file, line, field, value and what is allowed.
    """
    path = Path(path)
    if not path.is_file():
        raise DataFileError(path, None, "no such trace file")
    text = path.read_text(encoding="utf-8", errors="replace")
    header: dict = {}
    line_of: dict = {}
    body_lines: list[tuple[int, str]] = []
    for no, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            if body_lines:
                continue  # comments after the table are ignored
            m = _META_LINE.match(s)
            if m:  # "# key: value" with a lower-case key is metadata; other comments are notes
                header[m.group(1)] = m.group(2).strip()
                line_of[m.group(1)] = no
            continue
        body_lines.append((no, line))
    meta = _metadata(path, header, line_of)
    frame_rate = _number(meta, "frame_rate", path, line_of)
    position = _number(meta, "position", path, line_of)
    pos_unit = str(meta.get("position_unit", "m")).strip()
    if pos_unit not in ("m", "mm"):
        raise DataFileError(path, line_of.get("position_unit"),
                            f"position_unit = {pos_unit!r} is not one of m, mm")
    position *= LENGTH_UNITS[pos_unit]
    beta = _number(meta, "beta", path, line_of, hi=BETA_RANGE[1]) if "beta" in meta else None
    unit = str(meta["unit"]).strip()
    if unit in LENGTH_UNITS:
        quantity, scale = "displacement", LENGTH_UNITS[unit]
    elif unit in VELOCITY_UNITS:
        quantity, scale = "velocity", VELOCITY_UNITS[unit]
    else:
        raise DataFileError(path, line_of.get("unit"), f"unit = {unit!r} is not one of "
                            f"{', '.join([*LENGTH_UNITS, *VELOCITY_UNITS])}")
    time_unit = str(meta.get("time_unit", "s")).strip()
    if time_unit not in TIME_UNITS:
        raise DataFileError(path, line_of.get("time_unit"),
                            f"time_unit = {time_unit!r} is not one of {', '.join(TIME_UNITS)}")
    if not body_lines:
        raise DataFileError(path, None, "no column header row and no data")
    head_no, head = body_lines[0]
    cols = [c.strip().lower() for c in next(csv.reader(io.StringIO(head)))]
    if "time" not in cols:
        raise DataFileError(path, head_no, f"column header {head!r} has no 'time' column")
    if not {"x", "y"} & set(cols):
        raise DataFileError(path, head_no, f"column header {head!r} has neither 'x' nor 'y'")
    extra = sorted(set(cols) - {"time", "x", "y"})
    if extra or len(set(cols)) != len(cols):
        raise DataFileError(path, head_no, f"column header {head!r}: allowed columns are time, "
                            "x, y, each once")
    rows = []
    for no, line in body_lines[1:]:
        cells = next(csv.reader(io.StringIO(line)))
        if len(cells) != len(cols):
            raise DataFileError(path, no, f"{len(cells)} cells, expected {len(cols)} "
                                f"({', '.join(cols)})")
        rows.append([parse_number(path, no, name, cell)
                     for name, cell in zip(cols, cells, strict=True)])
    if len(rows) < MIN_FRAMES:
        raise DataFileError(path, None, f"{len(rows)} frames; at least {MIN_FRAMES} are needed")
    data = np.array(rows, dtype=np.float64)
    t = data[:, cols.index("time")] * TIME_UNITS[time_unit]
    dt = np.diff(t)
    if (dt <= 0).any():
        i = int(np.argmax(dt <= 0)) + 1
        raise DataFileError(path, body_lines[1 + i][0],
                            f"time = {show(data[i, cols.index('time')])} is not later than "
                            "the previous frame (time must increase)")
    measured = 1.0 / float(np.median(dt))
    if abs(measured / frame_rate - 1) > FRAME_RATE_TOLERANCE:
        raise DataFileError(path, line_of.get("frame_rate"), f"frame_rate = {frame_rate:g} Hz "
                            f"disagrees with the time column ({measured:.6g} Hz from the median "
                            f"frame interval; tolerance {FRAME_RATE_TOLERANCE:.0%})")
    comp = {c: (data[:, cols.index(c)] * scale if c in cols else None) for c in ("x", "y")}
    return VideoTrace(time=t, x=comp["x"], y=comp["y"], quantity=quantity, position=position,
                      frame_rate=frame_rate, beta=beta,
                      synthetic=_parse_bool(meta.get("synthetic", False), str(path), "synthetic"),
                      description=str(meta.get("description", "")), source=str(path),
                      meta=dict(meta))


def write_trace(path: str | os.PathLike, trace: VideoTrace, unit: str | None = None) -> None:
    """Write ``trace`` as a CSV with its metadata in ``#`` header lines (SI by default)."""
    unit = unit or ("m" if trace.quantity == "displacement" else "m/s")
    scale = (LENGTH_UNITS if trace.quantity == "displacement" else VELOCITY_UNITS).get(unit)
    if scale is None:
        raise ParameterError("unit", unit, "a unit of " + trace.quantity)
    lines = [f"# description: {trace.description}".replace("\n", " ")] if trace.description else []
    lines += [f"# synthetic: {'true' if trace.synthetic else 'false'}",
              f"# frame_rate: {trace.frame_rate:.10g}", f"# position: {trace.position:.10g}",
              "# position_unit: m", f"# unit: {unit}", "# time_unit: s"]
    if trace.beta is not None:
        lines.append(f"# beta: {trace.beta:.10g}")
    lines += [",".join(["time", *trace.components])]
    cols = [trace.time] + [getattr(trace, c) / scale for c in trace.components]
    lines += [",".join(f"{v:.9g}" for v in row) for row in zip(*cols, strict=True)]
    outputs.write_text(path, "\n".join(lines) + "\n")


def resample(t_src: np.ndarray, v_src: np.ndarray, fs_src: float, t_new: np.ndarray,
             fs_new: float) -> np.ndarray:
    """Sample a uniformly sampled signal at times ``t_new`` [s].

    When ``fs_new < fs_src`` the source is first low-passed (zero-phase 8th-order
    Butterworth at 0.45 ``fs_new``) so the new samples do not alias; then it is
    interpolated linearly. Times outside the source give NaN.
    """
    v = np.asarray(v_src, dtype=np.float64)
    if fs_new < fs_src and v.size > 64:
        sos = sps.butter(8, 0.45 * fs_new, fs=fs_src, output="sos")
        v = sps.sosfiltfilt(sos, v)
    return np.interp(t_new, t_src, v, left=np.nan, right=np.nan)


def helmholtz_velocity(t: np.ndarray, f0: float, x_over_l: float, v_b: float,
                       beta: float) -> np.ndarray:
    """Ideal Helmholtz velocity at ``x = x_over_l L`` from the bridge [m/s].

    Two-valued: ``v_b x/(beta L)`` for a fraction ``1 - x/L`` of the period and
    ``-v_b (1 - x/L)/beta`` for the remaining ``x/L`` (zero mean; at ``x = beta L`` this is the
    stick/slip velocity pair v_b, ``-v_b (1-beta)/beta``). Phase 0 is the start of the
    first stick-like episode.
    """
    phase = (np.asarray(t) * f0) % 1.0
    return np.where(phase < 1.0 - x_over_l, v_b * x_over_l / beta,
                    -v_b * (1.0 - x_over_l) / beta)


def synthetic_trace(*, duration: float = 0.05, frame_rate: float = 20_000.0,
                    f0: float = 146.8, length: float = 0.69, position: float = 0.138,
                    v_b: float = 0.05, beta: float = 0.1, y_ratio: float = 0.15,
                    y_delay: float = 2e-4, rounding: float = 3e-5, lag: float = 0.0,
                    gain: float = 1.0, noise: float = 0.0, quantity: str = "displacement",
                    seed: int = 0, description: str = "") -> VideoTrace:
    """Generate a video-like trace of ideal Helmholtz motion (clearly marked synthetic).

    :param duration: trace length [s]; :param frame_rate: [Hz].
    :param f0: fundamental [Hz]; :param length: vibrating length L [m].
    :param position: tracked point's distance from the bridge [m].
    :param v_b: bow speed [m/s]; :param beta: bow position [1].
    :param y_ratio: Y amplitude / X amplitude; :param y_delay: Y lags X by this [s].
    :param rounding: corner rounding, Gaussian smoothing s.d. [s].
    :param lag: the trace shows the motion ``lag`` seconds late: ``trace(t) = m(t - lag)``.
    :param gain: amplitude factor applied to the motion.
    :param noise: tracking noise s.d., as a fraction of the X RMS.
    :param quantity: ``"displacement"`` or ``"velocity"``.
    :param seed: noise seed (deterministic output).
    """
    if quantity not in ("displacement", "velocity"):
        raise ParameterError("quantity", quantity, "{displacement, velocity}")
    for name, v, lo, hi in (("duration", duration, 0, math.inf),
                            ("frame_rate", frame_rate, 0, math.inf), ("f0", f0, 0, math.inf),
                            ("position", position, 0, length), ("beta", beta, *BETA_RANGE),
                            ("rounding", rounding, -1e-300, math.inf)):
        if not (lo < v < hi):
            raise ParameterError(name, v, f"({lo}, {hi})")
    fine = 16 * max(frame_rate, 40 * f0)  # analytic motion on a fine grid, then frames
    n_fine = int(math.ceil((duration + 2 * abs(lag) + 0.01) * fine))
    t_fine = -abs(lag) - 0.005 + np.arange(n_fine) / fine
    xp = position / length
    v = helmholtz_velocity(t_fine, f0, xp, v_b, beta) * gain
    if rounding > 0:
        k = np.arange(-int(5 * rounding * fine), int(5 * rounding * fine) + 1) / fine
        w = np.exp(-0.5 * (k / rounding) ** 2)
        v = np.convolve(v, w / w.sum(), mode="same")
    u = np.cumsum(v) / fine
    u -= u.mean()
    sig = {"displacement": u, "velocity": v}[quantity]
    t = np.arange(int(round(duration * frame_rate))) / frame_rate
    x = np.interp(t - lag, t_fine, sig)
    y = y_ratio * np.interp(t - lag - y_delay, t_fine, sig)
    rng = np.random.default_rng(seed)
    if noise > 0:
        s = noise * float(np.sqrt(np.mean(x ** 2)))
        x = x + rng.normal(0, s, x.size)
        y = y + rng.normal(0, s, y.size)
    return VideoTrace(time=t, x=x, y=y, quantity=quantity, position=position,
                      frame_rate=frame_rate, beta=beta, synthetic=True,
                      description=description or (
                          f"SYNTHETIC: ideal Helmholtz motion, f0={f0} Hz, L={length} m, "
                          f"point {position} m from the bridge, v_b={v_b} m/s, beta={beta}, "
                          f"Y/X={y_ratio}, Y delay {y_delay} s, rounding {rounding} s, "
                          f"lag {lag} s, gain {gain}, noise {noise}, seed {seed}"))


def write_example_trace(path: str | os.PathLike = EXAMPLE_TRACE) -> VideoTrace:
    """Regenerate the shipped example trace (deterministic)."""
    tr = synthetic_trace(duration=0.05, frame_rate=20_000.0, noise=0.02, y_ratio=0.15,
                         quantity="displacement", seed=1)
    write_trace(path, tr, unit="mm")
    return tr
