"""Run-time control handling (spec §4.5, §10 step 1).

The control track, the bad-input policy and its sanitizer, and the sim-time control buffer. A
gesture is three control signals at the control rate r (default 1 kHz): F_nom [N], v_b [m/s]
and β [1] (`ControlTrack`). Bad input (`BadInputPolicy`: a non-finite value, a
negative force, β outside (0, 0.5), a step beyond the slew limit) is rejected or clamped and
counted per rule; live blocks go through `ControlSanitizer`, which reports each burst once.
`ControlBuffer` holds timestamped samples and reads them back at any sample times. The file
formats that produce tracks are `bowsim_core.gesture.script`'s (docs/gestures.md).
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from bowsim_core.errors import DataFileError, ParameterError, interval, plural, show
from bowsim_core.model.params import BETA_ALLOWED, BETA_RANGE, Controls, beta_ok, force_ok

CONTROL_RATE_DEFAULT = 1000.0
"""Default control rate r [Hz] (ros-integration.md §2.3: 10 control samples per 10 ms)."""
BETA_CLAMP = (0.005, 0.495)
"""Clamp targets for a β outside `bowsim_core.model.params.BETA_RANGE` (clamp policy) [1]."""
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
        """Check the mode and the slew limits (each > 0)."""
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
        F_nom [N], v_b [m/s] and β [1] per control sample, equal lengths >= 1: the fields of
        ``bowsim_msgs/BowControl`` in its order, the `Controls` triple (`controls`).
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
        """Return the number of control samples."""
        return int(self.force.size)

    @property
    def duration(self) -> float:
        """Length of the track [s]."""
        return len(self) / self.control_rate

    def block(self, start: int, n: int) -> Controls:
        """Return control samples ``start .. start+n-1`` (looped, or the last sample held)."""
        idx = np.arange(int(start), int(start) + int(n))
        idx = idx % len(self) if self.loop else np.minimum(idx, len(self) - 1)
        return Controls(self.force[idx], self.velocity[idx], self.beta[idx])

    @property
    def controls(self) -> Controls:
        """Return the whole track as `Controls` (F, v_b, β per control sample)."""
        return Controls(self.force, self.velocity, self.beta)


def constant_track(force: float, velocity: float, beta: float,
                   control_rate: float = CONTROL_RATE_DEFAULT,
                   source: str = "constant") -> ControlTrack:
    """Return a one-sample track held forever (validated like a script's ``start``)."""
    values = {"force": force, "velocity": velocity, "beta": beta}
    for name, value in values.items():
        check_value(name, value, lambda msg: DataFileError(source, None, msg))
    return ControlTrack(float(control_rate), np.array([float(force)]),
                        np.array([float(velocity)]), np.array([float(beta)]), source=source)


# --- checks shared by every source ---------------------------------------------------------

def allowed(quantity: str) -> str:
    """Return the allowed range of ``quantity`` as messages show it."""
    return {"force": "[0, inf) N", "velocity": "finite m/s",
            "beta": BETA_ALLOWED}[quantity]


def _valid(quantity: str, value: float) -> bool:
    if not math.isfinite(value):
        return False
    if quantity == "force":
        return force_ok(value)
    if quantity == "beta":
        return beta_ok(value)
    return True


def check_value(field: str, value, error: Callable[[str], Exception]) -> float:
    """Return ``value`` as a float, or raise ``error(message)`` if it is not an allowed number."""
    quantity = field.rsplit(".", 1)[-1]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise error(f"{field} = {value!r} is not a number")
    if not _valid(quantity, float(value)):
        raise error(f"{field} = {value!r} is outside the allowed range {allowed(quantity)}")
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
                                        allowed("force")))
        np.maximum(f, 0.0, out=f)
        b = values["beta"]
        for i in np.flatnonzero((b <= BETA_RANGE[0]) | (b >= BETA_RANGE[1])):
            violations.append(Violation("beta_range", "beta", int(i), float(b[i]),
                                        allowed("beta")))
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
        if not np.isfinite(x).all() or (x[0] < 0).any() or (x[2] <= BETA_RANGE[0]).any() \
                or (x[2] >= BETA_RANGE[1]).any():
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

    @property
    def controls(self) -> Controls:
        """Return the (clamped) arrays as `Controls`."""
        return Controls(self.force, self.velocity, self.beta)


def apply_slew(values: dict, control_rate: float, policy: BadInputPolicy,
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
        """Return the number of buffered samples."""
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

    def sample(self, t: np.ndarray) -> Controls:
        """Return the controls at times ``t`` [s]."""
        if not self._t.size:
            return Controls(*(np.full(np.asarray(t).size, d) for d in self.default))
        return Controls(*(np.interp(t, self._t, x) for x in self._x))

    def prune(self, t_now: float) -> None:
        """Drop samples no longer needed once every time < ``t_now`` has been read."""
        i = int(np.searchsorted(self._t, t_now, side="right")) - 1
        if i > 0:
            self._t, self._x = self._t[i:], self._x[:, i:]
