"""Model parameters with the spec's §3 defaults (SI units), validation and YAML I/O.

``ModelParams()`` is the default (base) model: X string with torsion and bending stiffness, the
synthetic 51-mode body in ``modal_1d``, forward slip on. Variants are made with
``dataclasses.replace``; every constructor validates its fields and raises
:class:`bowsim_core.errors.ParameterError` naming the field, the value and the allowed range.

Design notes: docs/modules.md (`bowsim_core/model/params.py`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, NamedTuple

import numba
import numpy as np
import yaml

from bowsim_core import jit_cache
from bowsim_core.errors import DataFileError, ParameterError, interval
from bowsim_core.model import config

jit_cache.configure()  # before the first cached kernel

__all__ = [
    "StringParams",
    "FrictionParams",
    "HairParams",
    "StickParams",
    "BodyParams",
    "NumericsParams",
    "Features",
    "ModelParams",
    "validate_controls",
    "BODY_MODES",
]

BODY_MODES = ("rigid", "modal_1d", "modal_2d")


# PyYAML (YAML 1.1) reads "3e-4" (no dot) as a string; accept that spelling of a number.
_EXP_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def _number(name: str, value: Any) -> float:
    if isinstance(value, str) and _EXP_NUMBER.fullmatch(value.strip()):
        value = float(value)
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(name, value, "a real number",
                             message=f"{name} = {value!r} must be a real number")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(name, value, "finite values")
    return v


def _check(name: str, value: Any, lo: float | None = None, hi: float | None = None,
           lo_open: bool = True, hi_open: bool = True) -> float:
    """Validate a finite number in an interval; returns it as float."""
    v = _number(name, value)
    lo_ok = lo is None or (v > lo if lo_open else v >= lo)
    hi_ok = hi is None or (v < hi if hi_open else v <= hi)
    if not (lo_ok and hi_ok):
        raise ParameterError(name, value, interval(lo, hi, lo_open, hi_open))
    return v


def _bool(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ParameterError(name, value, "true or false",
                             message=f"{name} = {value!r} must be true or false")
    return bool(value)


def _set(obj: Any, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


def _positive(obj: Any, section: str, *names: str) -> None:
    for n in names:
        _set(obj, n, _check(f"{section}.{n}", getattr(obj, n), 0.0))


def param(default: Any, unit: str, text: str, lo: float | None = None,
          hi: float | None = None):
    """Return a dataclass field that describes a parameter: default, unit, text and live range.

    The field has its ``default``, ``unit`` (SI, "1" if none), a one-line ``text`` and the range
    [lo, hi] a live change may take (`parameter_table`); the dataclass's ``__post_init__`` checks
    the physics (open ends, cross-field rules) on top.
    """
    return field(default=default, metadata={"unit": unit, "text": text, "range": (lo, hi)})


@dataclass(frozen=True)
class StringParams:
    """String (Dominant cello D3), spec §3.1.

    Attributes: f0 fundamental (Hz); L vibrating length (m); T tension (N); Z0 transverse
    impedance (N s/m); Q transverse quality factor; B bending stiffness (N m^2); Z_t torsional
    surface impedance (N s/m); c_t torsional wave speed (m/s); Q_t torsional quality factor.
    """

    f0: float = param(146.8, "Hz", "open-string fundamental f0", 10.0, 5000.0)
    L: float = param(0.69, "m", "vibrating string length L", 0.05, 3.0)
    T: float = param(111.0, "N", "string tension T", 0.1, 5000.0)
    Z0: float = param(0.55, "N s/m", "transverse string impedance Z0", 0.001, 100.0)
    Q: float = param(500.0, "1", "transverse quality factor Q", 1.0, 1000000.0)
    B: float = param(3e-4, "N m^2", "bending stiffness B", 0.0, 1.0)
    Z_t: float = param(1.8, "N s/m", "torsional surface impedance Z_t", 0.001, 1000.0)
    c_t: float = param(1060.0, "m/s", "torsional wave speed c_t", 1.0, 100000.0)
    Q_t: float = param(45.0, "1", "torsional quality factor Q_t", 1.0, 1000000.0)

    def __post_init__(self) -> None:
        """Validate the string fields, raising ParameterError."""
        _positive(self, "string", "f0", "L", "T", "Z0", "Q", "Z_t", "c_t", "Q_t")
        _set(self, "B", _check("string.B", self.B, 0.0, lo_open=False))

    @property
    def c0(self) -> float:
        """Transverse wave speed c0 = 2 L f0 (m/s)."""
        return 2.0 * self.L * self.f0

    @property
    def m_s(self) -> float:
        """Mass per length m_s = T/c0^2 (kg/m), §3.1 (not Z0/c0)."""
        return self.T / self.c0 ** 2

    @property
    def Z_eff(self) -> float:
        """Z_eff = Z0 Z_t/(Z0 + Z_t) (N s/m), Eq. (T1)."""
        return self.Z0 * self.Z_t / (self.Z0 + self.Z_t)

    @property
    def b(self) -> float:
        """Inharmonicity b = pi^2 B/(T L^2): f_n = n f0 sqrt(1 + b n^2)."""
        return math.pi ** 2 * self.B / (self.T * self.L ** 2)

    @property
    def f_torsion(self) -> float:
        """First torsional mode c_t/(2L) (Hz)."""
        return self.c_t / (2.0 * self.L)


@dataclass(frozen=True)
class FrictionParams:
    """Hyperbolic friction law (§3.2, §5.1).

    mu_s static, mu_d limiting, v0 velocity scale (m/s).
    """

    mu_s: float = param(0.8, "1", "static friction coefficient mu_s", 0.0, 10.0)
    mu_d: float = param(0.3, "1", "limiting dynamic friction coefficient mu_d (<= mu_s)", 0.0, 10.0)
    v0: float = param(0.1, "m/s", "velocity scale v0 of the hyperbolic friction law", 1e-06, 10.0)

    def __post_init__(self) -> None:
        """Validate the friction fields (mu_d <= mu_s), raising ParameterError."""
        _set(self, "mu_s", _check("friction.mu_s", self.mu_s, 0.0))
        _set(self, "mu_d", _check("friction.mu_d", self.mu_d, 0.0, self.mu_s, lo_open=False,
                                  hi_open=False))
        _positive(self, "friction", "v0")


@dataclass(frozen=True)
class HairParams:
    """Bow hair (§3.2).

    mu_h mass per length (kg/m), L_h ribbon length (m), T_h tension (N), Q_t transverse Q,
    bow_beta contact-to-frog distance / L_h, Z_bL0 longitudinal impedance (N s/m), c_L
    longitudinal speed (m/s), Q_L longitudinal Q.
    """

    mu_h: float = param(0.0077, "kg/m", "bow-hair mass per length mu_h", 1e-06, 1.0)
    L_h: float = param(0.65, "m", "bow-hair ribbon length L_h", 0.01, 2.0)
    T_h: float = param(60.0, "N", "bow-hair tension T_h", 0.1, 1000.0)
    Q_t: float = param(20.0, "1", "transverse hair quality factor", 1.0, 100000.0)
    bow_beta: float = param(0.31, "1", "contact-to-frog distance / L_h", 0.0, 1.0)
    Z_bL0: float = param(4.0, "N s/m", "longitudinal hair impedance Z_bL0", 0.001, 1000.0)
    c_L: float = param(2300.0, "m/s", "longitudinal hair wave speed c_L", 1.0, 100000.0)
    Q_L: float = param(10.0, "1", "longitudinal hair quality factor Q_L", 1.0, 100000.0)

    def __post_init__(self) -> None:
        """Validate the hair fields, raising ParameterError."""
        _positive(self, "hair", "mu_h", "L_h", "T_h", "Q_t", "Z_bL0", "c_L", "Q_L")
        _set(self, "bow_beta", _check("hair.bow_beta", self.bow_beta, 0.0, 1.0))

    @property
    def c_h(self) -> float:
        """Transverse hair wave speed sqrt(T_h/mu_h) (m/s)."""
        return math.sqrt(self.T_h / self.mu_h)

    @property
    def Z_bt0(self) -> float:
        """Transverse hair impedance sqrt(T_h mu_h) (N s/m)."""
        return math.sqrt(self.T_h * self.mu_h)


def _table_path(name: str, value: Any) -> str | None:
    if value is None:
        return None
    if not isinstance(value, (str, os.PathLike)):
        raise ParameterError(name, value, "a file path or null",
                             message=f"{name} = {value!r} must be a file path or null")
    return str(value)


@dataclass(frozen=True)
class StickParams:
    """Bow-stick modes (§9): their Q and the mode table.

    Q applied to every mode (10 in play, 30 free; None keeps the table's Q column) and the mode
    table path (None = the shipped SYNTHETIC table).
    """

    Q: float | None = param(
        10.0, "1", "Q of every bow-stick mode (0 = the table's Q column)", 0.0, 100000.0)
    table: str | None = param(
        None, "", "bow-stick mode table CSV (empty = shipped SYNTHETIC table)")

    def __post_init__(self) -> None:
        """Validate the stick fields, raising ParameterError."""
        if self.Q is not None:
            _positive(self, "stick", "Q")
        _set(self, "table", _table_path("stick.table", self.table))


@dataclass(frozen=True)
class BodyParams:
    """Body modes (§6.5): table path (None = the shipped SYNTHETIC 51-mode table)."""

    table: str | None = param(None, "", "body mode table CSV (empty = shipped SYNTHETIC table)")

    def __post_init__(self) -> None:
        """Validate the body table path, raising ParameterError."""
        _set(self, "table", _table_path("body.table", self.table))


@dataclass(frozen=True)
class NumericsParams:
    """Numerics (§3.3, §4.4): sample rates, low-pass cut-off and probe position.

    fs internal rate (Hz, >= 44.1 kHz); lowpass_cutoff_hz (None = 0.3 fs/2); output_rate (Hz,
    fs/output_rate an integer); probe_position (m from the bridge, where probe
    displacement/velocity are output; [E] default 0.2 L).
    """

    fs: float = param(config.FS_DEFAULT, "Hz", "internal sample rate f_s", 44100.0, 705600.0)
    lowpass_cutoff_hz: float | None = param(
        None, "Hz", "reflection-function low-pass cut-off f_c (0 = 0.3 f_s/2)", 0.0, 1000000.0)
    output_rate: float = param(
        config.OUTPUT_RATE_DEFAULT, "Hz", "sample rate of the published blocks", 1000.0, 705600.0)
    probe_position: float = param(0.138, "m", "probe point, distance from the bridge", 0.0, 3.0)

    def __post_init__(self) -> None:
        """Validate the numerics fields, raising ParameterError."""
        fs = _check("numerics.fs", self.fs, config.FS_MIN, lo_open=False)
        _set(self, "fs", fs)
        if self.lowpass_cutoff_hz is not None:
            # the taper must reach zero below Nyquist: 1.4 f_c <= fs/2
            _set(self, "lowpass_cutoff_hz", _check(
                "numerics.lowpass_cutoff_hz", self.lowpass_cutoff_hz, 0.0,
                fs / (2.0 * config.LOWPASS_TAPER_HI), hi_open=False))
        rate = _check("numerics.output_rate", self.output_rate, 0.0, fs, hi_open=False)
        if abs(fs / rate - round(fs / rate)) > 1e-9:
            raise ParameterError("numerics.output_rate", self.output_rate,
                                 f"fs/k for an integer k (fs = {fs:g})")
        _set(self, "output_rate", rate)
        _positive(self, "numerics", "probe_position")

    @property
    def f_c(self) -> float:
        """Low-pass cutoff (Hz): lowpass_cutoff_hz, or 0.3 x fs/2 by default."""
        if self.lowpass_cutoff_hz is not None:
            return self.lowpass_cutoff_hz
        return config.LOWPASS_FRACTION_OF_NYQUIST * self.fs / 2.0

    @property
    def decimation(self) -> int:
        """fs/output_rate."""
        return int(round(self.fs / self.output_rate))


@dataclass(frozen=True)
class Features:
    """Feature toggles (§1.1). ``hair_transverse`` None follows ``dual_polarization``."""

    body: str = param("modal_1d", "", "body model")
    dual_polarization: bool = param(False, "", "Y polarisation and transverse hair on")
    hair_transverse: bool | None = None
    hair_longitudinal: bool = param(False, "", "longitudinal bow-hair waveguide on")
    stick_modes: bool = param(False, "", "bow-stick modes at the tip on")
    torsion: bool = param(True, "", "torsional string waves on")
    bending_stiffness: bool = param(True, "", "string bending stiffness (dispersion) on")
    forward_slip: bool = param(True, "", "forward slip (string ahead of the bow) allowed")

    def __post_init__(self) -> None:
        """Validate the feature toggles and their combinations, raising ParameterError."""
        if self.body not in BODY_MODES:
            raise ParameterError("features.body", self.body, "one of " + ", ".join(BODY_MODES))
        for n in ("dual_polarization", "hair_longitudinal", "stick_modes", "torsion",
                  "bending_stiffness", "forward_slip"):
            _set(self, n, _bool(f"features.{n}", getattr(self, n)))
        if self.hair_transverse is not None:
            _set(self, "hair_transverse",
                 _bool("features.hair_transverse", self.hair_transverse))
            if self.hair_transverse != self.dual_polarization:
                raise ParameterError(
                    "features.hair_transverse", self.hair_transverse,
                    f"null or {self.dual_polarization} (follows dual_polarization)",
                    message=(f"features.hair_transverse = {self.hair_transverse} is not allowed "
                             f"with dual_polarization = {self.dual_polarization}: the hair's "
                             "transverse line is on exactly when dual polarisation is (§7.3); "
                             "allowed: null or the value of dual_polarization"))
        if self.body == "modal_2d" and not self.dual_polarization:
            raise ParameterError(
                "features.body", self.body, "rigid or modal_1d when dual_polarization is off",
                message=("features.body = 'modal_2d' requires dual_polarization = true (§1.1); "
                         "allowed with dual_polarization = false: 'rigid' or 'modal_1d'"))
        if self.stick_modes and not (self.hair_transverse_on or self.hair_longitudinal):
            raise ParameterError(
                "features.stick_modes", True, "false unless a hair line is on",
                message=("features.stick_modes = true needs a hair line: set "
                         "dual_polarization (transverse hair) or hair_longitudinal (§1.1)"))

    @property
    def hair_transverse_on(self) -> bool:
        """Whether the transverse hair line is simulated (= dual_polarization, §7.3)."""
        return self.dual_polarization if self.hair_transverse is None else self.hair_transverse


_SECTIONS: dict[str, type] = {
    "string": StringParams,
    "friction": FrictionParams,
    "hair": HairParams,
    "stick": StickParams,
    "body": BodyParams,
    "numerics": NumericsParams,
    "features": Features,
}


@dataclass(frozen=True)
class ModelParams:
    """All model parameters, grouped by section (see the module docstring for the YAML form)."""

    string: StringParams = field(default_factory=StringParams)
    friction: FrictionParams = field(default_factory=FrictionParams)
    hair: HairParams = field(default_factory=HairParams)
    stick: StickParams = field(default_factory=StickParams)
    body: BodyParams = field(default_factory=BodyParams)
    numerics: NumericsParams = field(default_factory=NumericsParams)
    features: Features = field(default_factory=Features)

    def __post_init__(self) -> None:
        """Check the section types and the probe position, raising ParameterError."""
        for name, cls in _SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise ParameterError(name, getattr(self, name), cls.__name__,
                                     message=f"{name} must be a {cls.__name__}")
        if not self.numerics.probe_position < self.string.L:
            raise ParameterError("numerics.probe_position", self.numerics.probe_position,
                                 f"(0, L) = (0, {self.string.L:g}) m")

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Nested plain dict of the primary (non-derived) fields, as in the YAML file."""
        return {name: dataclasses.asdict(getattr(self, name)) for name in _SECTIONS}

    def to_yaml(self) -> str:
        """YAML text that :meth:`from_yaml` reads back to an equal object."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=False)

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> ModelParams:
        """Build from a nested dict; unknown sections or keys raise ParameterError."""
        if data is None:
            return cls()
        if not isinstance(data, dict):
            raise ParameterError("<root>", data, "a mapping of sections",
                                 message=f"parameter document must be a mapping, got {data!r}")
        kwargs = {}
        for sec, values in data.items():
            if sec not in _SECTIONS:
                raise ParameterError(str(sec), values, ", ".join(_SECTIONS),
                                     message=(f"unknown section {sec!r}; allowed sections: "
                                              + ", ".join(_SECTIONS)))
            sec_cls = _SECTIONS[sec]
            if values is None:
                values = {}
            if not isinstance(values, dict):
                raise ParameterError(sec, values, "a mapping of keys",
                                     message=f"section {sec!r} must be a mapping, got {values!r}")
            known = [f.name for f in fields(sec_cls)]
            for key in values:
                if key not in known:
                    raise ParameterError(f"{sec}.{key}", values[key], ", ".join(known),
                                         message=(f"unknown key {sec}.{key!s}; allowed keys in "
                                                  f"{sec!r}: " + ", ".join(known)))
            kwargs[sec] = sec_cls(**values)
        return cls(**kwargs)

    @classmethod
    def from_yaml(cls, path_or_text: str | os.PathLike) -> ModelParams:
        """Load from a YAML file path or YAML text.

        :param path_or_text: a path (``os.PathLike``, or a one-line string naming an existing
            file) or the YAML document itself.
        :raises DataFileError: malformed YAML (with the line number).
        :raises ParameterError: unknown keys or invalid values.
        """
        text, where = _read_text(path_or_text)
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            line = mark.line + 1 if mark is not None else None
            what = "; ".join(filter(None, (getattr(exc, "context", None),
                                           getattr(exc, "problem", None)))) or str(exc)
            column = f" (column {mark.column + 1})" if mark is not None else ""
            raise DataFileError(where, line, f"malformed YAML: {what}{column}") from None
        if isinstance(data, str) and where == "<text>" and "\n" not in text.strip():
            raise DataFileError(text.strip(), None, "no such parameter file (and not a YAML "
                                                    "mapping either)")
        return cls.from_dict(data)


def _read_text(path_or_text: str | os.PathLike) -> tuple[str, str]:
    if isinstance(path_or_text, os.PathLike):
        p = Path(path_or_text)
        try:
            return p.read_text(encoding="utf-8"), str(p)
        except (OSError, UnicodeDecodeError) as exc:
            raise DataFileError(str(p), None, f"cannot read: {exc}") from None
    if not isinstance(path_or_text, str):
        raise TypeError(f"expected a path or YAML text, got {type(path_or_text).__name__}")
    if "\n" not in path_or_text and Path(path_or_text).is_file():
        return Path(path_or_text).read_text(encoding="utf-8"), path_or_text
    return path_or_text, "<text>"



def parameter_table() -> dict[str, tuple[str, str, float | None, float | None]]:
    """Return every described field of `ModelParams` as ``section.key`` -> (unit, text, lo, hi).

    The fields are in declaration order: what the ROS simulator node declares as its parameters.
    """
    out = {}
    for section in fields(ModelParams):
        for f in fields(section.default_factory):
            if "unit" in f.metadata:
                m = f.metadata
                out[f"{section.name}.{f.name}"] = (m["unit"], m["text"], *m["range"])
    return out

def _check_array(name: str, value: Any, lo: float | None, hi: float | None,
                 lo_open: bool, hi_open: bool, allowed: str) -> None:
    bounds = (-math.inf if lo is None else float(lo), math.inf if hi is None else float(hi),
              lo_open or lo is None, hi_open or hi is None)
    if type(value) is float:  # the common scalar, without an array round trip
        if not _inside(value, *bounds):
            raise ParameterError(name, value, allowed)
        return
    a = value
    if not (isinstance(a, np.ndarray) and a.dtype == np.float64):
        a = np.asarray(value)
        if a.dtype == bool or not (np.issubdtype(a.dtype, np.number)
                                   and not np.iscomplexobj(a)):
            raise ParameterError(name, value, "real numbers",
                                 message=f"{name} must be a real number or array of them")
    flat = np.ascontiguousarray(a, dtype=np.float64).ravel()
    idx = _first_outside(flat, *bounds)
    if idx >= 0:
        label = name if a.ndim == 0 else f"{name}[{idx}]"
        raise ParameterError(label, float(flat[idx]), allowed)


@numba.njit(cache=True, inline="always")
def _inside(v, lo, hi, lo_open, hi_open):
    """Whether v is finite and inside (lo, hi), each end open or closed."""
    return (math.isfinite(v) and (v > lo if lo_open else v >= lo)
            and (v < hi if hi_open else v <= hi))


# nogil, one pass: the fast-mode ROS node validates every block's controls on its worker thread
@numba.njit(cache=True, nogil=True)
def _first_outside(a, lo, hi, lo_open, hi_open):
    """Index of the first value of ``a`` that is not `_inside` (lo, hi), or -1."""
    for i in range(a.size):
        if not _inside(a[i], lo, hi, lo_open, hi_open):
            return i
    return -1


BETA_RANGE = (0.0, 0.5)
"""The bow position β = x_b/L lies in this open interval [1] (spec §2): the one statement of
the rule, for every β bowsim takes (controls, maps, diagrams, traces)."""
BETA_ALLOWED = "(0, 0.5)"
"""`BETA_RANGE` as an error message states it."""
FORCE_ALLOWED = "[0, inf)"
"""The bow force rule: F_nom finite and >= 0 [N]."""


def beta_ok(value: float) -> bool:
    """Whether ``value`` is a legal bow position (`BETA_RANGE`)."""
    return BETA_RANGE[0] < value < BETA_RANGE[1]


def check_beta(value: Any, name: str = "beta") -> float:
    """Return ``value`` as a float if it is a legal bow position, else raise a ParameterError.

    The error names ``name`` and the allowed range.
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, BETA_ALLOWED) from None
    if not beta_ok(v):
        raise ParameterError(name, value, BETA_ALLOWED)
    return v


def force_ok(value: float) -> bool:
    """Whether ``value`` is a legal bow force (`FORCE_ALLOWED`)."""
    return math.isfinite(value) and value >= 0.0


class Controls(NamedTuple):
    """The bow's three controls, in this order everywhere (gesture, buffer, live model).

    Attributes
    ----------
    F : numpy.ndarray
        Nominal bow force F_nom [N], >= 0 (`FORCE_ALLOWED`).
    v_b : numpy.ndarray
        Bow speed [m/s], along +X (a bow change flips its sign).
    beta : numpy.ndarray
        Bow position x_b/L [1], in `BETA_RANGE`.
    """

    F: np.ndarray
    v_b: np.ndarray
    beta: np.ndarray


def validate_controls(*, F: Any = None, v_b: Any = None, beta: Any = None) -> None:
    """Validate control values (scalars or arrays); ``None`` skips a control.

    :param F: nominal bow force (N), finite and >= 0.
    :param v_b: bow speed (m/s), finite.
    :param beta: relative bow position, 0 < beta < 0.5.
    :raises ParameterError: naming the control (and the first bad index for arrays).
    """
    if v_b is not None:
        _check_array("v_b", v_b, None, None, True, True, "finite values")
    if F is not None:
        _check_array("F", F, 0.0, None, False, True, FORCE_ALLOWED)
    if beta is not None:
        _check_array("beta", beta, *BETA_RANGE, True, True, BETA_ALLOWED)
