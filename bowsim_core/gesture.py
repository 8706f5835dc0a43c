"""Bow gestures: YAML scripts and recorded player data, as control arrays at the control rate.

A gesture is three control signals sampled at the control rate r (default 1 kHz): the nominal
bow force F_nom [N], the bow speed v_b [m/s] (a bow change flips its sign) and the bow
position β = bow-bridge distance / string length [1]. The simulator interpolates them to its
own rate (spec §4.5, §10 step 1).

Sources, all loaded as *data* (``yaml.safe_load`` semantics; nothing is ever evaluated):

* a **gesture script** (YAML) with a ``start`` state and a list of ``segments``::

      start: {force: 0.544, velocity: 0.05, beta: 0.037}
      loop: false                       # optional: repeat the whole script forever
      initial: sawtooth                 # optional: the string's start, sawtooth or rest
      segments:
        - hold: {duration: 0.5}                              # keep the current values
        - constant: {duration: 0.5, force: 0.8}              # jump, then hold
        - ramp: {duration: 1.0, force: 1.2, beta: [0.05, 0.08], shape: linear}
        - crescendo: {duration: 2.0, force: 2.0}             # force up, exponential by default
        - diminuendo: {duration: 2.0, force: 0.3}            # force down
        - beta_sweep: {duration: 3.0, beta: [0.02, 0.2]}     # exponential by default
        - staircase: {steps: 20, step_duration: 0.5, force: [0.1, 2.5], spacing: log}
        - bow_change: {duration: 0.02}                       # v_b -> -v_b through zero
        - attack: {duration: 0.3, acceleration: 2.0, velocity: 0.1, force: 0.5}
        - repeat: {count: 3, segments: [...]}

  A ramped quantity is either an end value (the ramp starts from the current value) or a
  ``[start, end]`` pair (the ramp jumps to ``start`` first). Shapes: ``linear`` and
  ``exponential`` (geometric; both ends non-zero with the same sign). A segment of duration D
  holds round(D·r) samples (at least one). An ``attack`` (a Guettler attack, issue 18) starts
  the bow from 0 at t = 0 of the segment: v_b = a·t up to the final ``velocity``, then held,
  at a constant force and β (set like ``constant``). ``initial`` is handed to the simulator
  (the bringup's simulator parameter ``initial``); absent, the simulator keeps its own.
* **recorded player data**: a CSV file with a header row (``#`` lines are comments), named in
  a YAML file with a column mapping and units::

      player_data:
        file: player_synthetic.csv          # relative to the YAML file
        columns: {time: t, force: F, bow_position: x, bow_bridge_distance: d}
        units: {time: s, force: N, bow_position: mm, bow_bridge_distance: mm}
        string_length: 0.69                 # L [m], for beta = distance / L
        smoothing_s: 0.003                  # zero-phase one-pole time constant

  Give ``bow_speed`` or ``bow_position`` (differentiated: v_b = d(position)/dt), and ``beta``
  or ``bow_bridge_distance``. The columns are resampled to the control rate (linear
  interpolation), then smoothed forward and backward with a one-pole filter (spec §4.5).

Errors name the file, the 1-based line, the field, the value and the allowed range
(:class:`bowsim_core.errors.DataFileError`).

Bad input (:class:`BadInputPolicy`): a non-finite value, a negative force, β ≤ 0 or ≥ 0.5, or a
step between consecutive control samples beyond the configured slew limit is either
*rejected* or *clamped*, and counted per rule. In a script, values outside the allowed ranges
are always errors (a script is authored data); the policy covers its slew. Recorded data is
checked row by row (reject: an error naming the line; clamp: rows with non-finite values are
dropped, other values clipped). Live blocks go through :class:`ControlSanitizer`, which also
reports the start and end of each burst of bad input once.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy.signal
import yaml

from bowsim_core.errors import DataFileError, ParameterError, interval, plural, show
from bowsim_core.model.initial import INITIAL_CONDITIONS

CONTROL_RATE_DEFAULT = 1000.0
"""Default control rate r [Hz] (ros-integration.md §2.3: 10 control samples per 10 ms)."""
BETA_OPEN_RANGE = (0.0, 0.5)
"""β must lie strictly inside this interval [1] (architecture.md, ParameterError example)."""
BETA_CLAMP = (0.005, 0.495)
"""Clamp targets for a β outside BETA_OPEN_RANGE (clamp policy) [1]."""
FALLBACK_CONTROLS = (0.0, 0.0, 0.1)
"""(F [N], v_b [m/s], β) used by the clamp policy for a non-finite sample with no good sample
before it: the bow at rest on the string."""
SLEW_DEFAULTS = {"force": 1000.0, "velocity": 1000.0, "beta": 100.0}
"""Default slew limits per control quantity: N/s, m/s² and 1/s. They catch glitches (a 2 N
spike within 1 ms, β jumping by 0.3), not authored steps: a force step of 1 N, a bow change at
0.5 m/s or a re-placement of the bow by Δβ = 0.1 between two 1 kHz samples passes."""
SMOOTHING_DEFAULT_S = 0.003
"""Default one-pole smoothing time constant for recorded player data [s] (spec §4.5: 1–5 ms)."""

POLICY_MODES = ("clamp", "reject")
"""What `BadInputPolicy` (the nodes' ``bad_input``) does with bad control input."""
QUANTITIES = ("force", "velocity", "beta")
RULES = ("non_finite", "negative_force", "beta_range", "slew")
UNITS = {
    "time": {"s": 1.0, "ms": 1e-3},
    "force": {"N": 1.0, "mN": 1e-3, "gf": 9.80665e-3},
    "bow_speed": {"m/s": 1.0, "cm/s": 1e-2, "mm/s": 1e-3},
    "bow_position": {"m": 1.0, "cm": 1e-2, "mm": 1e-3},
    "beta": {"1": 1.0},
    "bow_bridge_distance": {"m": 1.0, "cm": 1e-2, "mm": 1e-3},
}
"""Accepted units of each CSV column role, with their factor to SI."""


@dataclasses.dataclass(frozen=True)
class BadInputPolicy:
    """What to do with bad control input, and the slew limits.

    :param mode: ``"clamp"`` (repair and count) or ``"reject"`` (refuse and count); the ROS
        nodes' ``bad_input`` parameter, the name its errors give.
    :param max_force_slew: largest |dF/dt| between control samples [N/s].
    :param max_velocity_slew: largest |dv_b/dt| [m/s²].
    :param max_beta_slew: largest |dβ/dt| [1/s].
    :raises ParameterError: naming ``bad_input`` or the slew limit.
    """

    mode: str = "clamp"
    max_force_slew: float = SLEW_DEFAULTS["force"]
    max_velocity_slew: float = SLEW_DEFAULTS["velocity"]
    max_beta_slew: float = SLEW_DEFAULTS["beta"]

    def __post_init__(self) -> None:
        if self.mode not in POLICY_MODES:
            allowed = ", ".join(POLICY_MODES)
            raise ParameterError("bad_input", self.mode, allowed,
                                 message=f"bad_input = {show(self.mode)} is not one of {allowed}")
        for name in ("max_force_slew", "max_velocity_slew", "max_beta_slew"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and value > 0):
                raise ParameterError(name, value, interval(0.0, None))

    def slew(self, quantity: str) -> float:
        """Slew limit of ``quantity`` (one of QUANTITIES), per second."""
        return {"force": self.max_force_slew, "velocity": self.max_velocity_slew,
                "beta": self.max_beta_slew}[quantity]


@dataclasses.dataclass(frozen=True)
class Violation:
    """One broken rule: ``field[index] = value`` (index within the checked block)."""

    rule: str
    field: str
    index: int
    value: float
    allowed: str

    def describe(self) -> str:
        """One line naming the value, the rule broken and the allowed range."""
        return (f"{self.field}[{self.index}] = {self.value!r} breaks rule '{self.rule}' "
                f"(allowed: {self.allowed})")


@dataclasses.dataclass(frozen=True)
class ControlTrack:
    """Control arrays of one gesture at ``control_rate``.

    Attributes
    ----------
    control_rate : float
        Control samples per second r [Hz].
    force, velocity, beta : numpy.ndarray
        F_nom [N], v_b [m/s] and β [1] per control sample, equal lengths >= 1.
    loop : bool
        Play the track again from its start when it ends (otherwise hold the last sample).
    source : str
        Where it came from, e.g. ``"script:crescendo.yaml"`` (the BowControl frame_id).
    violations : dict
        Bad-input counts per rule found while loading (clamp policy), e.g. ``{"slew": 3}``.
    initial : str or None
        The initial condition the script asks for (``"sawtooth"`` or ``"rest"``), or None.
    """

    control_rate: float
    force: np.ndarray
    velocity: np.ndarray
    beta: np.ndarray
    loop: bool = False
    source: str = "<text>"
    violations: dict = dataclasses.field(default_factory=dict)
    initial: str | None = None

    def __len__(self) -> int:
        return int(self.force.size)

    @property
    def duration(self) -> float:
        """Length of the track [s]."""
        return len(self) / self.control_rate

    def block(self, start: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Control samples ``start .. start+n-1`` (looped, or the last sample held)."""
        idx = np.arange(int(start), int(start) + int(n))
        idx = idx % len(self) if self.loop else np.minimum(idx, len(self) - 1)
        return self.force[idx], self.velocity[idx], self.beta[idx]


def constant_track(force: float, velocity: float, beta: float,
                   control_rate: float = CONTROL_RATE_DEFAULT,
                   source: str = "constant") -> ControlTrack:
    """A one-sample track held forever (validated like a script's ``start``)."""
    values = {"force": force, "velocity": velocity, "beta": beta}
    for name, value in values.items():
        _check_value(name, value, lambda msg: DataFileError(source, None, msg))
    return ControlTrack(float(control_rate), np.array([float(force)]),
                        np.array([float(velocity)]), np.array([float(beta)]), source=source)


# --- checks shared by every source ---------------------------------------------------------

def _allowed(quantity: str) -> str:
    return {"force": "[0, inf) N", "velocity": "finite m/s",
            "beta": f"({BETA_OPEN_RANGE[0]:g}, {BETA_OPEN_RANGE[1]:g})"}[quantity]


def _valid(quantity: str, value: float) -> bool:
    if not math.isfinite(value):
        return False
    if quantity == "force":
        return value >= 0.0
    if quantity == "beta":
        return BETA_OPEN_RANGE[0] < value < BETA_OPEN_RANGE[1]
    return True


def _check_value(field: str, value, error: Callable[[str], Exception]) -> float:
    quantity = field.rsplit(".", 1)[-1]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise error(f"{field} = {value!r} is not a number")
    if not _valid(quantity, float(value)):
        raise error(f"{field} = {value!r} is outside the allowed range {_allowed(quantity)}")
    return float(value)


def _slew_violations(x: np.ndarray, previous: float | None,
                     limit_per_sample: float) -> tuple[np.ndarray, list[int]]:
    """Rate-limit ``x`` to ``limit_per_sample``; returns the limited copy and the bad indices."""
    ref = x[0] if previous is None else previous
    steps = np.diff(np.concatenate(([ref], x)))
    if not (np.abs(steps) > limit_per_sample * (1 + 1e-12)).any():
        return x, []
    out = x.copy()
    bad = []
    last = ref
    for i in range(out.size):  # sequential: each limited sample moves the reference
        step = out[i] - last
        if abs(step) > limit_per_sample * (1 + 1e-12):
            bad.append(i)
            out[i] = last + math.copysign(limit_per_sample, step)
        last = out[i]
    return out, bad


def _slew_allowed(quantity: str, limit_per_s: float) -> str:
    unit = {"force": "N/s", "velocity": "m/s^2", "beta": "1/s"}[quantity]
    return f"|d{quantity}/dt| <= {limit_per_s:g} {unit}"


class ControlSanitizer:
    """Checks a stream of control blocks against a :class:`BadInputPolicy`.

    Keeps the last accepted sample (slew reference, and the repair value for non-finite
    samples), counts violations per rule, and reports each burst of bad blocks once.

    Attributes
    ----------
    counts : dict
        Samples that broke each rule (all of RULES).
    rejected_blocks, clamped_blocks : int
        Blocks refused (reject) or repaired (clamp).
    """

    def __init__(self, policy: BadInputPolicy | None = None) -> None:
        self.policy = policy or BadInputPolicy()
        self.counts = dict.fromkeys(RULES, 0)
        self.rejected_blocks = 0
        self.clamped_blocks = 0
        self._burst_blocks = 0
        self.reset()

    def reset(self) -> None:
        """Forget the last accepted sample (after a reset of the consumer)."""
        self._last: tuple[float, float, float] | None = None

    def apply(self, force, velocity, beta, control_rate: float) -> SanitizeResult:
        """Check one block of control samples (equal-length arrays) at ``control_rate``."""
        values = {q: np.array(v, dtype=np.float64, copy=True).ravel()
                  for q, v in zip(QUANTITIES, (force, velocity, beta), strict=True)}
        n = values["force"].size
        if n == 0 or any(v.size != n for v in values.values()):
            raise ValueError("force, velocity and beta must have the same length >= 1, got "
                             + ", ".join(str(v.size) for v in values.values()))
        violations: list[Violation] = []
        if self._clean(values, control_rate):  # the common case, in a few array operations
            return self._result(values, violations, True)
        # 1. non-finite samples: repaired with the previous good sample of the same quantity
        for qi, q in enumerate(QUANTITIES):
            x = values[q]
            bad = np.flatnonzero(~np.isfinite(x))
            for i in bad:
                violations.append(Violation("non_finite", q, int(i), float(x[i]), "finite"))
            if bad.size:
                prev = self._last[qi] if self._last else FALLBACK_CONTROLS[qi]
                for i in range(n):
                    if not math.isfinite(x[i]):
                        x[i] = prev
                    prev = x[i]
        # 2. ranges
        f = values["force"]
        for i in np.flatnonzero(f < 0):
            violations.append(Violation("negative_force", "force", int(i), float(f[i]),
                                        _allowed("force")))
        np.maximum(f, 0.0, out=f)
        b = values["beta"]
        for i in np.flatnonzero((b <= BETA_OPEN_RANGE[0]) | (b >= BETA_OPEN_RANGE[1])):
            violations.append(Violation("beta_range", "beta", int(i), float(b[i]),
                                        _allowed("beta")))
        np.clip(b, *BETA_CLAMP, out=b)
        # 3. slew against the previous accepted sample
        for qi, q in enumerate(QUANTITIES):
            limit = self.policy.slew(q)
            prev = self._last[qi] if self._last else None
            values[q], bad = _slew_violations(values[q], prev, limit / control_rate)
            for i in bad:
                violations.append(Violation("slew", q, i, float(values[q][i]),
                                            _slew_allowed(q, limit)))
        for v in violations:
            self.counts[v.rule] += 1
        return self._result(values, violations, not violations or self.policy.mode == "clamp")

    def _clean(self, values: dict, control_rate: float) -> bool:
        """Whether a block breaks no rule at all."""
        x = np.vstack([values[q] for q in QUANTITIES])
        if not np.isfinite(x).all() or (x[0] < 0).any() or (x[2] <= BETA_OPEN_RANGE[0]).any() \
                or (x[2] >= BETA_OPEN_RANGE[1]).any():
            return False
        ref = x[:, :1] if self._last is None else np.array(self._last)[:, None]
        limit = np.array([self.policy.slew(q) for q in QUANTITIES]) / control_rate
        return bool((np.abs(np.diff(x, axis=1, prepend=ref))
                     <= (limit * (1 + 1e-12))[:, None]).all())

    def _result(self, values: dict, violations: list, accepted: bool) -> SanitizeResult:
        message = None
        if violations:
            if self._burst_blocks == 0:
                action = "clamped" if accepted else "rejected"
                message = (f"bad control input ({action}, policy {self.policy.mode}): "
                           f"{violations[0].describe()}"
                           + (f" and {len(violations) - 1} more" if len(violations) > 1 else ""))
            self._burst_blocks += 1
            if accepted:
                self.clamped_blocks += 1
            else:
                self.rejected_blocks += 1
        elif self._burst_blocks:
            message = ("bad control input burst ended after "
                       + plural(self._burst_blocks, "block"))
            self._burst_blocks = 0
        if accepted:
            self._last = tuple(float(values[q][-1]) for q in QUANTITIES)
        return SanitizeResult(values["force"], values["velocity"], values["beta"], accepted,
                              violations, message)


@dataclasses.dataclass(frozen=True)
class SanitizeResult:
    """Outcome of :meth:`ControlSanitizer.apply`.

    ``force``/``velocity``/``beta`` are the (clamped) arrays; ``accepted`` is False when the
    block must be dropped (reject policy); ``log_message`` is set on the first bad block of a
    burst and on the first good block after one, and is None otherwise.
    """

    force: np.ndarray
    velocity: np.ndarray
    beta: np.ndarray
    accepted: bool
    violations: list
    log_message: str | None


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
        return _check_value(field, node.value, lambda msg: self.error(node.line, msg))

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
        """Samples of one ramped quantity: ``end`` or ``[start, end]``."""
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
        """The optional word ``m[key]`` (one of ``allowed``), or ``default`` when absent."""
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
    """Bow speed of a Guettler attack: sign(v_final)·min(a·t, |v_final|) [m/s] at times t >= 0
    [s] after the bow starts, acceleration a > 0 [m/s²] (issue 18)."""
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
    values, counts = _apply_slew(values, control_rate, policy,
                                 lambda i, msg: script.error(script.line_of(i), msg))
    return ControlTrack(float(control_rate), values["force"], values["velocity"],
                        values["beta"], loop, f"script:{name}", counts, initial)


def _apply_slew(values: dict, control_rate: float, policy: BadInputPolicy,
                error: Callable[[int, str], Exception]) -> tuple[dict, dict]:
    """Slew rule on a whole file's arrays: reject raises at the first violation."""
    counts: dict[str, int] = {}
    for q in QUANTITIES:
        limit = policy.slew(q)
        limited, bad = _slew_violations(values[q], None, limit / control_rate)
        if bad:
            i = bad[0]
            if policy.mode == "reject":
                step = (values[q][i] - values[q][i - 1]) * control_rate
                raise error(i, f"{q} changes at {step:g} per s at t = {i / control_rate:g} s, "
                               f"beyond the slew limit {_slew_allowed(q, limit)}")
            counts["slew"] = counts.get("slew", 0) + len(bad)
            values = {**values, q: limited}
    return values, counts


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
        """role -> column name, for the roles in use."""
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
    """The files a gesture reads: ``path``, plus the CSV of a ``player_data`` reference
    (resolved as :func:`load_gesture` does). For provenance hashes; a file that does not
    parse is listed alone (loading it reports the error)."""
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
             (beta <= BETA_OPEN_RANGE[0]) | (beta >= BETA_OPEN_RANGE[1]),
             np.clip(beta, *BETA_CLAMP))):
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            if policy.mode == "reject":
                quantity = "force" if role == "force" else "beta"
                raise DataFileError(source, int(lines[i]), f"{_column(mapping, role)} gives "
                                    f"{quantity} = {float(x[i])!r}, outside the allowed range "
                                    f"{_allowed(quantity)}")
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
    values, slew = _apply_slew(values, control_rate, policy,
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


# --- consumer side: timestamped control samples to per-sample values -----------------------

MAX_BUFFERED = 1_000_000
"""Largest number of control samples a ControlBuffer holds (1000 s at 1 kHz)."""


class ControlBuffer:
    """Control samples on the sim-time axis, read back at any sample times.

    Between control samples the values are interpolated linearly; before the first and after
    the last sample they are held (spec §10 step 1: the controls at every step). A new block
    replaces every buffered sample at or after its own first sample, so a live source that
    stamps "now" overrides a gesture that was published ahead.

    :param default: (F [N], v_b [m/s], β) until the first block arrives.
    """

    def __init__(self, default: tuple[float, float, float]) -> None:
        self.default = tuple(float(x) for x in default)
        self.clear()

    def clear(self) -> None:
        """Forget every sample (back to the default controls)."""
        self._t = np.empty(0)
        self._x = np.empty((3, 0))

    def __len__(self) -> int:
        return int(self._t.size)

    @property
    def last_time(self) -> float:
        """Time of the newest buffered sample [s] (-inf when empty)."""
        return float(self._t[-1]) if self._t.size else -math.inf

    def insert(self, t0: float, control_rate: float, force, velocity, beta) -> None:
        """Add a block: sample i at ``t0 + i / control_rate`` [s].

        At most ``MAX_BUFFERED`` samples are kept (the oldest go first), so a source that
        floods a consumer which is not reading cannot exhaust memory.
        """
        n = np.asarray(force).size
        t = float(t0) + np.arange(n) / float(control_rate)
        keep = self._t < t[0]
        self._t = np.concatenate((self._t[keep], t))[-MAX_BUFFERED:]
        self._x = np.concatenate((self._x[:, keep], np.vstack((force, velocity, beta))),
                                 axis=1)[:, -MAX_BUFFERED:]

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(F, v_b, β) at times ``t`` [s]."""
        if not self._t.size:
            return tuple(np.full(np.asarray(t).size, d) for d in self.default)
        return tuple(np.interp(t, self._t, x) for x in self._x)

    def prune(self, t_now: float) -> None:
        """Drop samples no longer needed once every time < ``t_now`` has been read."""
        i = int(np.searchsorted(self._t, t_now, side="right")) - 1
        if i > 0:
            self._t, self._x = self._t[i:], self._x[:, i:]
