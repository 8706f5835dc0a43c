"""Gesture files: YAML scripts and recorded player data, as a `ControlTrack`.

`parse_gesture` / `load_gesture` read a script (a ``start`` state and ``segments``: hold,
constant, ramp, crescendo, diminuendo, beta_sweep, staircase, bow_change, attack, repeat) or a
``player_data`` reference to a CSV with a column mapping and units, resampled to the control
rate and smoothed (spec §4.5). Everything is loaded as data (``yaml.safe_load`` semantics).
Errors name the file, the 1-based line, the field, the value and the allowed range. The
formats: docs/gestures.md.
"""
from __future__ import annotations

import csv
import dataclasses
import io
import math
from pathlib import Path

import numpy as np
import scipy.signal
import yaml

from bowsim_core.errors import DataFileError, show
from bowsim_core.gesture.controls import (
    BETA_CLAMP,
    CONTROL_RATE_DEFAULT,
    QUANTITIES,
    SMOOTHING_DEFAULT_S,
    UNITS,
    BadInputPolicy,
    ControlTrack,
    allowed,
    apply_slew,
    check_value,
)
from bowsim_core.model.initial import INITIAL_CONDITIONS
from bowsim_core.model.params import BETA_RANGE

# --- YAML with line numbers ----------------------------------------------------------------

@dataclasses.dataclass
class _Y:
    """A YAML value with the 1-based line it starts on (mappings/sequences hold _Y items)."""

    value: object
    line: int


_COLLECTION_TAGS = ("tag:yaml.org,2002:map", "tag:yaml.org,2002:seq")


def _compose(text: str, source: str) -> _Y:
    """Parse YAML safely into _Y nodes (composer marks give line numbers; no tags evaluated)."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc)
        raise DataFileError(source, line, f"malformed YAML: {problem}") from None
    if root is None:
        raise DataFileError(source, None, "empty gesture file")
    constructor = yaml.constructor.SafeConstructor()

    def convert(node) -> _Y:
        line = node.start_mark.line + 1
        if not isinstance(node, yaml.ScalarNode) and node.tag not in _COLLECTION_TAGS:
            raise DataFileError(source, line, f"unsupported YAML tag {node.tag!r}")
        if isinstance(node, yaml.MappingNode):
            out: dict[str, _Y] = {}
            for key_node, value_node in node.value:
                key = constructor.construct_object(key_node, deep=True)
                if not isinstance(key, str):
                    raise DataFileError(source, key_node.start_mark.line + 1,
                                        f"key {key!r} is not a string")
                if key in out:
                    raise DataFileError(source, key_node.start_mark.line + 1,
                                        f"duplicate key {key!r}")
                out[key] = convert(value_node)
            return _Y(out, line)
        if isinstance(node, yaml.SequenceNode):
            return _Y([convert(item) for item in node.value], line)
        try:
            return _Y(constructor.construct_object(node, deep=True), line)
        except yaml.YAMLError as exc:
            raise DataFileError(source, line, f"bad value: {exc}") from None

    return convert(root)


class _Script:
    """Renders a parsed gesture script into control arrays."""

    def __init__(self, source: str, control_rate: float) -> None:
        self.source = source
        self.r = float(control_rate)
        self.chunks: dict[str, list[np.ndarray]] = {q: [] for q in QUANTITIES}
        self.lines: list[tuple[int, int]] = []  # (first sample index, script line) per chunk
        self.n = 0
        self.state: dict[str, float] = {}

    def error(self, line: int | None, msg: str) -> DataFileError:
        return DataFileError(self.source, line, msg)

    def mapping(self, node: _Y, field: str, required: tuple, optional: tuple) -> dict:
        if not isinstance(node.value, dict):
            raise self.error(node.line, f"{field} must be a mapping, got {_kind(node.value)}")
        unknown = set(node.value) - set(required) - set(optional)
        if unknown:
            key = sorted(unknown)[0]
            raise self.error(node.value[key].line,
                             f"unknown key {field}.{key}; allowed: "
                             + ", ".join(required + optional))
        for key in required:
            if key not in node.value:
                raise self.error(node.line, f"{field}.{key} is missing")
        return node.value

    def number(self, node: _Y, field: str, lo: float, hi: float, allowed: str,
               integer: bool = False) -> float:
        v = node.value
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.error(node.line, f"{field} = {v!r} is not a number")
        if integer and not isinstance(v, int):
            raise self.error(node.line, f"{field} = {v!r} is not an integer")
        if not (math.isfinite(v) and lo <= v <= hi):
            raise self.error(node.line, f"{field} = {v!r} is outside the allowed range {allowed}")
        return v

    def quantity(self, node: _Y, field: str) -> float:
        return check_value(field, node.value, lambda msg: self.error(node.line, msg))

    def samples(self, node: _Y, field: str) -> int:
        d = self.number(node, field, 0.0, math.inf, "(0, inf) s")
        n = int(round(d * self.r))
        if n < 1:
            raise self.error(node.line, f"{field} = {d!r} is outside the allowed range "
                             f">= {0.5 / self.r:g} s (one control sample at {self.r:g} Hz)")
        return n

    def emit(self, line: int, values: dict[str, np.ndarray]) -> None:
        n = values["force"].size
        self.lines.append((self.n, line))
        for q in QUANTITIES:
            self.chunks[q].append(values[q])
            self.state[q] = float(values[q][-1])
        self.n += n
        if self.n > MAX_SAMPLES:
            raise self.error(line, f"the script is longer than {MAX_SAMPLES} control samples")

    def held(self, n: int) -> dict[str, np.ndarray]:
        return {q: np.full(n, self.state[q]) for q in QUANTITIES}

    def ramp_values(self, node: _Y, field: str, quantity: str, n: int, shape: str,
                    ) -> np.ndarray:
        """Return the samples of one ramped quantity: ``end`` or ``[start, end]``."""
        if isinstance(node.value, list):
            if len(node.value) != 2:
                raise self.error(node.line, f"{field} must be an end value or [start, end], "
                                 f"got a list of {len(node.value)}")
            x0 = self.quantity(node.value[0], f"{field}[0]")
            x1 = self.quantity(node.value[1], f"{field}[1]")
            u = np.linspace(0.0, 1.0, n) if n > 1 else np.ones(1)
        else:
            x0 = self.state[quantity]
            x1 = self.quantity(node, field)
            u = np.arange(1, n + 1) / n
        if shape == "exponential":
            if x0 == 0.0 or x1 == 0.0 or (x0 > 0) != (x1 > 0):
                raise self.error(node.line, f"{field}: an exponential ramp needs non-zero "
                                 f"start and end of the same sign, got {x0!r} -> {x1!r}")
            return x0 * (x1 / x0) ** u
        return x0 + (x1 - x0) * u

    def segments(self, node: _Y, field: str, depth: int = 0) -> None:
        if not isinstance(node.value, list) or not node.value:
            raise self.error(node.line, f"{field} must be a non-empty list of segments")
        for i, seg in enumerate(node.value):
            self.segment(seg, f"{field}[{i}]", depth)

    def segment(self, seg: _Y, field: str, depth: int) -> None:
        if not isinstance(seg.value, dict) or len(seg.value) != 1:
            raise self.error(seg.line, f"{field} must be a mapping with one key, the segment "
                             "kind (" + ", ".join(SEGMENT_KINDS) + ")")
        (kind, body), = seg.value.items()
        if kind not in SEGMENT_KINDS:
            raise self.error(seg.line, f"{field}: unknown segment kind {kind!r}; allowed: "
                             + ", ".join(SEGMENT_KINDS))
        getattr(self, "seg_" + kind)(body, f"{field}.{kind}", depth)

    def seg_hold(self, body: _Y, field: str, depth: int) -> None:
        m = self.mapping(body, field, ("duration",), ())
        self.emit(body.line, self.held(self.samples(m["duration"], f"{field}.duration")))

    def seg_constant(self, body: _Y, field: str, depth: int) -> None:
        m = self.mapping(body, field, ("duration",), QUANTITIES)
        n = self.samples(m["duration"], f"{field}.duration")
        for q in QUANTITIES:
            if q in m:
                self.state[q] = self.quantity(m[q], f"{field}.{q}")
        self.emit(body.line, self.held(n))

    def choice(self, m: dict, key: str, field: str, allowed: tuple[str, ...],
               default: str | None) -> str | None:
        """Return the optional word ``m[key]`` (one of ``allowed``), or ``default`` when absent."""
        if key not in m:
            return default
        value = m[key].value
        if value not in allowed:
            raise self.error(m[key].line, f"{field}.{key} = {value!r} is not one of "
                             + ", ".join(allowed))
        return value

    def _ramp(self, body: _Y, field: str, allowed: tuple, default_shape: str,
              direction: tuple[str, int] | None = None) -> None:
        m = self.mapping(body, field, ("duration",), allowed + ("shape",))
        n = self.samples(m["duration"], f"{field}.duration")
        shape = self.choice(m, "shape", field, ("linear", "exponential"), default_shape)
        given = [q for q in allowed if q in m]
        if not given:
            raise self.error(body.line, f"{field} ramps nothing; give " + " or ".join(allowed))
        out = self.held(n)
        for q in given:
            out[q] = self.ramp_values(m[q], f"{field}.{q}", q, n, shape)
        if direction is not None:
            q, sign = direction
            start = out[q][0] if isinstance(m[q].value, list) else self.state[q]
            if sign * (out[q][-1] - start) <= 0:
                word = "increase" if sign > 0 else "decrease"
                raise self.error(m[q].line, f"{field}.{q} must {word} the force, "
                                 f"got {start!r} -> {out[q][-1]!r}")
        self.emit(body.line, out)

    def seg_ramp(self, body: _Y, field: str, depth: int) -> None:
        self._ramp(body, field, QUANTITIES, "linear")

    def seg_crescendo(self, body: _Y, field: str, depth: int) -> None:
        self._ramp(body, field, ("force",), "exponential", ("force", +1))

    def seg_diminuendo(self, body: _Y, field: str, depth: int) -> None:
        self._ramp(body, field, ("force",), "exponential", ("force", -1))

    def seg_beta_sweep(self, body: _Y, field: str, depth: int) -> None:
        self._ramp(body, field, ("beta",), "exponential")

    def seg_staircase(self, body: _Y, field: str, depth: int) -> None:
        m = self.mapping(body, field, ("steps", "step_duration"),
                         ("force", "velocity", "beta", "spacing"))
        steps = int(self.number(m["steps"], f"{field}.steps", 2, 10_000, "[2, 10000]",
                                integer=True))
        n = self.samples(m["step_duration"], f"{field}.step_duration")
        spacing = self.choice(m, "spacing", field, ("log", "linear"), "log")
        given = [q for q in QUANTITIES if q in m]
        if not given:
            raise self.error(body.line, f"{field} steps nothing; give force, velocity or beta")
        levels = {}
        for q in given:
            node = m[q]
            if not isinstance(node.value, list) or len(node.value) != 2:
                raise self.error(node.line, f"{field}.{q} must be [first, last]")
            lo = self.quantity(node.value[0], f"{field}.{q}[0]")
            hi = self.quantity(node.value[1], f"{field}.{q}[1]")
            if spacing == "log":
                if lo == 0.0 or hi == 0.0 or (lo > 0) != (hi > 0):
                    raise self.error(node.line, f"{field}.{q}: log spacing needs non-zero "
                                     f"levels of the same sign, got {lo!r}, {hi!r}")
                levels[q] = lo * (hi / lo) ** (np.arange(steps) / (steps - 1))
            else:
                levels[q] = np.linspace(lo, hi, steps)
        for k in range(steps):
            for q in given:
                self.state[q] = float(levels[q][k])
            self.emit(body.line, self.held(n))

    def seg_bow_change(self, body: _Y, field: str, depth: int) -> None:
        m = self.mapping(body, field, (), ("duration",))
        v0 = self.state["velocity"]
        d = 0.0 if "duration" not in m else self.number(m["duration"], f"{field}.duration",
                                                         0.0, math.inf, "[0, inf) s")
        n = int(round(d * self.r))
        if n == 0:  # instantaneous: the next sample has the flipped speed
            self.state["velocity"] = -v0
            return
        out = self.held(n)
        out["velocity"] = v0 - 2.0 * v0 * np.arange(1, n + 1) / n
        self.emit(body.line, out)

    def seg_attack(self, body: _Y, field: str, depth: int) -> None:
        m = self.mapping(body, field, ("duration", "acceleration", "velocity"),
                         ("force", "beta"))
        n = self.samples(m["duration"], f"{field}.duration")
        a = self.number(m["acceleration"], f"{field}.acceleration", 0.0, math.inf,
                        "(0, inf) m/s^2")
        if a == 0.0:
            raise self.error(m["acceleration"].line, f"{field}.acceleration = {a!r} is outside "
                             "the allowed range (0, inf) m/s^2")
        v = self.quantity(m["velocity"], f"{field}.velocity")
        if n < math.ceil(abs(v) / a * self.r):
            raise self.error(body.line, f"{field}.duration = {n / self.r:g} s is shorter than "
                             f"the ramp velocity/acceleration = {abs(v) / a:g} s")
        for q in ("force", "beta"):
            if q in m:
                self.state[q] = self.quantity(m[q], f"{field}.{q}")
        out = self.held(n)
        out["velocity"] = attack_speed(np.arange(n) / self.r, a, v)
        self.emit(body.line, out)

    def seg_repeat(self, body: _Y, field: str, depth: int) -> None:
        m = self.mapping(body, field, ("count", "segments"), ())
        if depth >= 8:
            raise self.error(body.line, f"{field}: repeat nested deeper than 8 levels")
        count = int(self.number(m["count"], f"{field}.count", 1, 100_000, "[1, 100000]",
                                integer=True))
        for _ in range(count):
            self.segments(m["segments"], f"{field}.segments", depth + 1)

    def line_of(self, index: int) -> int:
        firsts = [first for first, _ in self.lines]
        return self.lines[int(np.searchsorted(firsts, index, side="right")) - 1][1]


SEGMENT_KINDS = ("hold", "constant", "ramp", "crescendo", "diminuendo", "beta_sweep",
                 "staircase", "bow_change", "attack", "repeat")
MAX_SAMPLES = 100_000_000
"""Upper bound on a rendered script (about 28 h at 1 kHz), against runaway repeats."""


def attack_speed(t, a: float, v_final: float) -> np.ndarray:
    """Return the bow speed of a Guettler attack: sign(v_final)·min(a·t, |v_final|) [m/s].

    At times t >= 0 [s] after the bow starts, acceleration a > 0 [m/s²] (issue 18).
    """
    return np.sign(v_final) * np.minimum(a * np.asarray(t, dtype=np.float64), abs(v_final))


def _kind(value) -> str:
    return {dict: "a mapping", list: "a list"}.get(type(value), f"{type(value).__name__} "
                                                  f"{value!r}")


def parse_gesture(text: str, source: str = "<text>", base_dir: str | Path | None = None,
                  control_rate: float = CONTROL_RATE_DEFAULT,
                  policy: BadInputPolicy | None = None) -> ControlTrack:
    """Parse a gesture file's text (a script, or a ``player_data`` reference).

    :param text: YAML text.
    :param source: file name used in error messages and in the track's ``source``.
    :param base_dir: directory against which a relative ``player_data.file`` is resolved.
    :param control_rate: control rate r [Hz].
    :param policy: bad-input policy (slew limits; reject or clamp).
    :raises DataFileError: on malformed YAML or invalid content, naming the line.
    """
    policy = policy or BadInputPolicy()
    if not (math.isfinite(control_rate) and control_rate > 0):
        raise ValueError(f"control_rate = {control_rate!r} is outside the allowed range (0, inf)")
    root = _compose(text, source)
    script = _Script(source, control_rate)
    top = script.mapping(root, "gesture", (), ("start", "segments", "loop", "player_data",
                                               "initial"))
    initial = script.choice(top, "initial", "gesture", INITIAL_CONDITIONS, None)
    loop = False
    if "loop" in top:
        if not isinstance(top["loop"].value, bool):
            raise script.error(top["loop"].line, f"loop = {top['loop'].value!r} is not a "
                               "boolean (true or false)")
        loop = top["loop"].value
    name = Path(source).name
    if "player_data" in top:
        if "segments" in top or "start" in top:
            key = "segments" if "segments" in top else "start"
            raise script.error(top[key].line, f"{key} cannot be combined with player_data")
        track = _player_data(script, top["player_data"], base_dir, policy)
        return dataclasses.replace(track, loop=loop, initial=initial)
    for key in ("start", "segments"):
        if key not in top:
            raise script.error(root.line, f"gesture.{key} is missing (or give player_data)")
    start = script.mapping(top["start"], "start", QUANTITIES, ())
    for q in QUANTITIES:
        script.state[q] = script.quantity(start[q], f"start.{q}")
    script.segments(top["segments"], "segments")
    values = {q: np.concatenate(script.chunks[q]) for q in QUANTITIES}
    values, counts = apply_slew(values, control_rate, policy,
                                 lambda i, msg: script.error(script.line_of(i), msg))
    return ControlTrack(float(control_rate), values["force"], values["velocity"],
                        values["beta"], loop, f"script:{name}", counts, initial)


def load_gesture(path: str | Path, control_rate: float = CONTROL_RATE_DEFAULT,
                 policy: BadInputPolicy | None = None) -> ControlTrack:
    """Load a gesture file (script or player-data reference) from ``path``; see parse_gesture."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DataFileError(str(path), None, f"cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise DataFileError(str(path), None, "not UTF-8 text") from None
    return parse_gesture(text, str(path), path.parent, control_rate, policy)


# --- recorded player data ------------------------------------------------------------------

ROLES = ("time", "force", "bow_speed", "bow_position", "beta", "bow_bridge_distance")


@dataclasses.dataclass(frozen=True)
class CsvMapping:
    """Which CSV column holds what, and in which unit (see UNITS).

    Exactly one of ``bow_speed``/``bow_position`` and one of ``beta``/``bow_bridge_distance``
    must be given. ``string_length`` is the vibrating length L [m] used for β = distance / L.
    """

    time: str
    force: str
    bow_speed: str | None = None
    bow_position: str | None = None
    beta: str | None = None
    bow_bridge_distance: str | None = None
    units: dict = dataclasses.field(default_factory=dict)
    string_length: float = 0.69

    def __post_init__(self) -> None:
        """Check the column choices (exactly one of each pair), the units and the string length."""
        if (self.bow_speed is None) == (self.bow_position is None):
            raise ValueError("give exactly one of bow_speed, bow_position")
        if (self.beta is None) == (self.bow_bridge_distance is None):
            raise ValueError("give exactly one of beta, bow_bridge_distance")
        for role, unit in self.units.items():
            if role not in UNITS:
                raise ValueError(f"units.{role}: unknown column role; allowed: "
                                 + ", ".join(ROLES))
            if unit not in UNITS[role]:
                raise ValueError(f"units.{role} = {unit!r} is not one of "
                                 + ", ".join(UNITS[role]))
        if not (math.isfinite(self.string_length) and self.string_length > 0):
            raise ValueError(f"string_length = {self.string_length!r} is outside the allowed "
                             "range (0, inf) m")

    def columns(self) -> dict[str, str]:
        """Return role -> column name, for the roles in use."""
        return {role: getattr(self, role) for role in ROLES if getattr(self, role) is not None}

    def factor(self, role: str) -> float:
        """SI factor of the unit of ``role`` (SI default)."""
        return UNITS[role][self.units.get(role, next(iter(UNITS[role])))]


def _player_data(script: _Script, node: _Y, base_dir, policy: BadInputPolicy) -> ControlTrack:
    m = script.mapping(node, "player_data", ("file", "columns"),
                       ("units", "string_length", "smoothing_s"))
    file_node = m["file"]
    if not isinstance(file_node.value, str):
        raise script.error(file_node.line, "player_data.file must be a path string")
    cols = script.mapping(m["columns"], "player_data.columns", ("time", "force"), ROLES[2:])
    units = {}
    if "units" in m:
        for role, unit in script.mapping(m["units"], "player_data.units", (), ROLES).items():
            units[role] = unit.value
    kwargs = {}
    if "string_length" in m:
        kwargs["string_length"] = script.number(m["string_length"], "player_data.string_length",
                                                1e-6, math.inf, "(0, inf) m")
    smoothing = SMOOTHING_DEFAULT_S
    if "smoothing_s" in m:
        smoothing = script.number(m["smoothing_s"], "player_data.smoothing_s", 0.0, 10.0,
                                  "[0, 10] s")
    try:
        mapping = CsvMapping(**{r: n.value for r, n in cols.items()}, units=units, **kwargs)
    except (TypeError, ValueError) as exc:
        raise script.error(node.line, f"player_data: {exc}") from None
    return load_player_csv(_player_file(file_node.value, base_dir), mapping, script.r,
                           smoothing, policy)


def _player_file(name: str, base_dir) -> Path:
    path = Path(name)
    return Path(base_dir) / path if not path.is_absolute() and base_dir is not None else path


def gesture_files(path: str | Path) -> list[Path]:
    """Return the files a gesture reads: ``path``, plus the CSV of a ``player_data`` reference.

    The reference is resolved as :func:`load_gesture` does. For provenance hashes; a file that
    does not parse is listed alone (loading it reports the error).
    """
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return [path]
    ref = doc.get("player_data") if isinstance(doc, dict) else None
    if isinstance(ref, dict) and isinstance(ref.get("file"), str):
        return [path, _player_file(ref["file"], path.parent)]
    return [path]


def load_player_csv(path: str | Path, mapping: CsvMapping,
                    control_rate: float = CONTROL_RATE_DEFAULT,
                    smoothing_s: float = SMOOTHING_DEFAULT_S,
                    policy: BadInputPolicy | None = None) -> ControlTrack:
    """Load recorded player data and resample it to the control rate.

    :param path: CSV file: ``#`` comment lines, one header row, then one row per sample.
    :param mapping: column roles and units.
    :param control_rate: control rate r [Hz].
    :param smoothing_s: time constant of the zero-phase one-pole smoother [s]; 0 disables it.
    :param policy: bad-input policy (reject: error naming the line; clamp: repair and count).
    :raises DataFileError: malformed CSV, unknown column, non-increasing time, or (reject)
        bad values, naming the line.
    """
    policy = policy or BadInputPolicy()
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DataFileError(str(path), None, f"cannot read: {exc.strerror}") from None
    return parse_player_csv(text, mapping, str(path), control_rate, smoothing_s, policy)


def parse_player_csv(text: str, mapping: CsvMapping, source: str = "<text>",
                     control_rate: float = CONTROL_RATE_DEFAULT,
                     smoothing_s: float = SMOOTHING_DEFAULT_S,
                     policy: BadInputPolicy | None = None) -> ControlTrack:
    """As :func:`load_player_csv`, from the CSV text."""
    policy = policy or BadInputPolicy()
    counts: dict[str, int] = {}
    table, lines = _read_csv(text, mapping, source)
    t = table["time"] * mapping.factor("time")
    force = table["force"] * mapping.factor("force")
    if mapping.bow_speed is not None:
        motion = table["bow_speed"] * mapping.factor("bow_speed")
    else:
        motion = table["bow_position"] * mapping.factor("bow_position")
    if mapping.beta is not None:
        beta = table["beta"] * mapping.factor("beta")
    else:
        beta = table["bow_bridge_distance"] * mapping.factor("bow_bridge_distance") \
            / mapping.string_length
    named = {"time": t, "force": force, "motion": motion, "beta": beta}
    finite = np.ones(t.size, dtype=bool)
    for role, x in named.items():
        bad = ~np.isfinite(x)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            if role == "time" or policy.mode == "reject":
                raise DataFileError(source, lines[i], f"{_column(mapping, role)} = {float(x[i])!r} "
                                    "is not a finite number")
            counts["non_finite"] = counts.get("non_finite", 0) + int(bad.sum())
            finite &= ~bad
    t, force, motion, beta = t[finite], force[finite], motion[finite], beta[finite]
    lines = lines[finite]
    if t.size < 2:
        raise DataFileError(source, None, "needs at least two rows of finite values")
    steps = np.diff(t)
    if (steps <= 0).any():
        i = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise DataFileError(source, int(lines[i]), f"{mapping.time} = {show(t[i])} s does not "
                            f"increase (previous row {show(t[i - 1])} s)")
    for rule, role, x, bad, repaired in (
            ("negative_force", "force", force, force < 0, np.maximum(force, 0.0)),
            ("beta_range", "beta", beta,
             (beta <= BETA_RANGE[0]) | (beta >= BETA_RANGE[1]),
             np.clip(beta, *BETA_CLAMP))):
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            if policy.mode == "reject":
                quantity = "force" if role == "force" else "beta"
                raise DataFileError(source, int(lines[i]), f"{_column(mapping, role)} gives "
                                    f"{quantity} = {float(x[i])!r}, outside the allowed range "
                                    f"{allowed(quantity)}")
            counts[rule] = counts.get(rule, 0) + int(bad.sum())
            if role == "force":
                force = repaired
            else:
                beta = repaired
    # resample to the control grid, then smooth (zero phase) and differentiate the position
    grid = t[0] + np.arange(int(math.floor((t[-1] - t[0]) * control_rate + 1e-9)) + 1) \
        / control_rate
    resampled = {q: _smooth(np.interp(grid, t, x), smoothing_s, control_rate)
                 for q, x in (("force", force), ("motion", motion), ("beta", beta))}
    if mapping.bow_position is not None:
        if grid.size < 2:
            raise DataFileError(source, None, "bow_position needs at least two control samples")
        velocity = np.gradient(resampled["motion"], 1.0 / control_rate)
    else:
        velocity = resampled["motion"]
    values = {"force": resampled["force"], "velocity": velocity, "beta": resampled["beta"]}
    values, slew = apply_slew(values, control_rate, policy,
                               lambda i, msg: DataFileError(source, None, msg))
    for rule, count in slew.items():
        counts[rule] = counts.get(rule, 0) + count
    return ControlTrack(float(control_rate), values["force"], values["velocity"],
                        values["beta"], False, f"csv:{Path(source).name}", counts)


def _column(mapping: CsvMapping, role: str) -> str:
    if role == "motion":
        return f"column {mapping.bow_speed or mapping.bow_position!r}"
    if role == "beta":
        return f"column {mapping.beta or mapping.bow_bridge_distance!r}"
    return f"column {getattr(mapping, role)!r}"


def _read_csv(text: str, mapping: CsvMapping, source: str) -> tuple[dict, np.ndarray]:
    """Columns of the mapping as float arrays, and the 1-based file line of each row."""
    rows = []
    header = None
    for lineno, row in enumerate(csv.reader(io.StringIO(text)), start=1):
        if not row or (row[0].lstrip().startswith("#")) or all(not c.strip() for c in row):
            continue
        if header is None:
            header = [c.strip() for c in row]
            continue
        if len(row) != len(header):
            raise DataFileError(source, lineno, f"{len(row)} fields, the header has "
                                f"{len(header)}")
        rows.append((lineno, row))
    if header is None:
        raise DataFileError(source, None, "no header row")
    index = {}
    for role, name in mapping.columns().items():
        if name not in header:
            raise DataFileError(source, None, f"column {name!r} ({role}) is not in the header; "
                                "columns: " + ", ".join(header))
        index[role] = header.index(name)
    table = {role: np.empty(len(rows)) for role in index}
    for r, (lineno, row) in enumerate(rows):
        for role, c in index.items():
            cell = row[c].strip()
            try:
                table[role][r] = float(cell) if cell else math.nan
            except ValueError:
                raise DataFileError(source, lineno, f"column {header[c]!r}: {cell!r} is not a "
                                    "number") from None
    return table, np.array([lineno for lineno, _ in rows], dtype=np.int64)


def _smooth(x: np.ndarray, tau: float, rate: float) -> np.ndarray:
    """Zero-phase one-pole low-pass (forward then backward) with time constant ``tau`` [s]."""
    if tau <= 0 or x.size < 2:
        return x
    a = math.exp(-1.0 / (tau * rate))
    b, den = [1.0 - a], [1.0, -a]
    zi = scipy.signal.lfilter_zi(b, den)
    y = scipy.signal.lfilter(b, den, x, zi=zi * x[0])[0]
    return scipy.signal.lfilter(b, den, y[::-1], zi=zi * y[-1])[0][::-1]


