"""Parameters (spec §3): defaults, derived values, YAML round trips and every validation error."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from bowsim_core.errors import DataFileError, ParameterError
from bowsim_core.model.params import (
    Features,
    FrictionParams,
    HairParams,
    ModelParams,
    NumericsParams,
    StickParams,
    StringParams,
    validate_controls,
)

DEFAULT_YAML = Path(__file__).resolve().parents[1] / "bowsim_core" / "data" / "default_params.yaml"


def test_defaults_and_derived_values():
    p = ModelParams()
    s = p.string
    assert (s.f0, s.L, s.T, s.Z0, s.Q, s.B, s.Z_t, s.c_t, s.Q_t) == (
        146.8, 0.69, 111.0, 0.55, 500.0, 3e-4, 1.8, 1060.0, 45.0)
    assert s.c0 == pytest.approx(202.58, abs=0.01)
    assert s.m_s == pytest.approx(s.T / s.c0 ** 2) and s.m_s == pytest.approx(2.705e-3, rel=1e-3)
    assert s.Z_eff == pytest.approx(0.421, abs=5e-4)
    assert s.b == pytest.approx(5.6e-5, rel=0.01)
    assert s.f_torsion == pytest.approx(768.1, abs=0.1)
    h = p.hair
    assert h.c_h == pytest.approx(88.3, abs=0.05) and h.Z_bt0 == pytest.approx(0.680, abs=5e-4)
    assert h.c_h / (2 * h.L_h) == pytest.approx(67.9, abs=0.05)
    assert h.c_L / (2 * h.L_h) == pytest.approx(1769, abs=1)
    assert (p.friction.mu_s, p.friction.mu_d, p.friction.v0) == (0.8, 0.3, 0.1)
    n = p.numerics
    assert n.fs == 88200.0 and n.f_c == pytest.approx(13230.0) and n.decimation == 2
    assert NumericsParams(lowpass_cutoff_hz=10000.0).f_c == 10000.0
    f = p.features
    assert f.body == "modal_1d" and f.torsion and f.bending_stiffness and f.forward_slip
    assert not (f.dual_polarization or f.hair_transverse_on or f.hair_longitudinal
                or f.stick_modes)
    assert Features(dual_polarization=True).hair_transverse_on
    assert p.stick.Q == 10.0 and p.stick.table is None and p.body.table is None


def test_yaml_round_trip_and_shipped_defaults(tmp_path):
    p = ModelParams()
    assert ModelParams.from_yaml(p.to_yaml()) == p
    assert ModelParams.from_yaml(DEFAULT_YAML) == p
    assert ModelParams.from_yaml(str(DEFAULT_YAML)) == p
    q = dataclasses.replace(p, features=Features(body="modal_2d", dual_polarization=True,
                                                 hair_longitudinal=True, stick_modes=True),
                            numerics=NumericsParams(fs=176400.0, lowpass_cutoff_hz=13230.0))
    path = tmp_path / "q.yaml"
    path.write_text(q.to_yaml())
    assert ModelParams.from_yaml(path) == q
    assert q.to_dict()["numerics"]["fs"] == 176400.0


def test_partial_yaml_overrides():
    p = ModelParams.from_yaml("string:\n  B: 3e-4\n  Q: 400\nfeatures:\n  body: rigid\n")
    assert p.string.Q == 400.0 and isinstance(p.string.Q, float) and p.string.B == 3e-4
    assert p.features.body == "rigid" and p.friction == FrictionParams()
    assert ModelParams.from_yaml("") == ModelParams()
    assert ModelParams.from_yaml("string:\n") == ModelParams()


@pytest.mark.parametrize("text,field,match", [
    ("string:\n  Qq: 3\n", "string.Qq", "unknown key string.Qq; allowed keys in 'string': f0"),
    ("strings:\n  Q: 3\n", "strings", "unknown section 'strings'"),
    ("string:\n  Q: 0\n", "string.Q", r"string.Q = 0 is outside the allowed range \(0, inf\)"),
    ("string:\n  Q: -5\n", "string.Q", "string.Q = -5"),
    ("string:\n  L: .nan\n", "string.L", "finite"),
    ("string:\n  f0: high\n", "string.f0", "must be a real number"),
    ("string:\n  T: true\n", "string.T", "must be a real number"),
    ("string:\n  B: -1e-4\n", "string.B", r"\[0, inf\)"),
    ("numerics:\n  fs: 22050\n", "numerics.fs", r"numerics.fs = 22050 .*\[44100, inf\)"),
    ("numerics:\n  output_rate: 40000\n", "numerics.output_rate", "fs/k"),
    ("numerics:\n  lowpass_cutoff_hz: 40000\n", "numerics.lowpass_cutoff_hz", "31500"),
    ("numerics:\n  probe_position: 0.9\n", "numerics.probe_position", r"\(0, L\)"),
    ("friction:\n  mu_d: 0.9\n", "friction.mu_d", r"\[0, 0.8\]"),
    ("friction:\n  v0: 0\n", "friction.v0", "v0 = 0"),
    ("hair:\n  bow_beta: 1.0\n", "hair.bow_beta", r"\(0, 1\)"),
    ("hair:\n  T_h: -60\n", "hair.T_h", "T_h = -60"),
    ("stick:\n  Q: 0\n", "stick.Q", "stick.Q = 0"),
    ("stick:\n  table: 3\n", "stick.table", "file path"),
    ("features:\n  body: wood\n", "features.body", "rigid, modal_1d, modal_2d"),
    ("features:\n  body: modal_2d\n", "features.body", "requires dual_polarization"),
    ("features:\n  stick_modes: true\n", "features.stick_modes", "needs a hair line"),
    ("features:\n  hair_transverse: true\n", "features.hair_transverse", "follows|allowed"),
    ("features:\n  torsion: 1\n", "features.torsion", "true or false"),
    ("- 1\n- 2\n", "<root>", "mapping"),
    ("string: 3\n", "string", "must be a mapping"),
])
def test_invalid_yaml_values(text, field, match):
    with pytest.raises(ParameterError, match=match) as exc:
        ModelParams.from_yaml(text)
    assert exc.value.field == field
    assert isinstance(exc.value, ValueError)


def test_valid_feature_combinations():
    Features(body="modal_2d", dual_polarization=True)
    Features(body="rigid", dual_polarization=True)  # allowed; F_fluc must then vanish (§1.1)
    Features(hair_longitudinal=True, stick_modes=True)
    Features(dual_polarization=True, stick_modes=True, hair_transverse=True)


def test_malformed_yaml_reports_the_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("string:\n  Q: 500\n  L: [0.69\nfriction:\n")
    with pytest.raises(DataFileError, match="malformed YAML") as exc:
        ModelParams.from_yaml(p)
    assert exc.value.path == str(p) and exc.value.line is not None and exc.value.line >= 3


def test_missing_parameter_file(tmp_path):
    with pytest.raises(DataFileError, match="no such parameter file"):
        ModelParams.from_yaml(str(tmp_path / "nope.yaml"))
    with pytest.raises(DataFileError, match="cannot read"):
        ModelParams.from_yaml(tmp_path / "nope.yaml")


def test_direct_construction_validates():
    with pytest.raises(ParameterError, match="string.Z0"):
        StringParams(Z0=0.0)
    with pytest.raises(ParameterError, match="hair.L_h"):
        HairParams(L_h=float("inf"))
    with pytest.raises(ParameterError, match="stick.Q"):
        StickParams(Q=-1.0)
    assert StickParams(Q=None).Q is None
    with pytest.raises(ParameterError, match="must be a StringParams"):
        ModelParams(string=FrictionParams())


def test_validate_controls():
    validate_controls(v_b=0.05, F=0.0, beta=0.1)
    validate_controls(v_b=np.full(10, -0.05), F=np.linspace(0, 2, 10), beta=np.full(10, 0.49))
    validate_controls()
    with pytest.raises(ParameterError, match=r"beta = 0.7 is outside the allowed range \(0, 0.5\)"):
        validate_controls(beta=0.7)
    for bad in (0.0, 0.5, -0.1, math.nan):
        with pytest.raises(ParameterError) as exc:
            validate_controls(beta=bad)
        assert exc.value.field == "beta" and exc.value.allowed == "(0, 0.5)"
    with pytest.raises(ParameterError, match=r"F\[3\] = -0.1 .*\[0, inf\)") as exc:
        validate_controls(F=np.array([0.1, 0.2, 0.3, -0.1, -0.2]))
    assert exc.value.field == "F[3]" and exc.value.value == -0.1
    with pytest.raises(ParameterError, match="v_b"):
        validate_controls(v_b=math.inf)
    with pytest.raises(ParameterError, match=r"v_b\[1\] = nan"):
        validate_controls(v_b=[0.05, math.nan])
    with pytest.raises(ParameterError, match="real number"):
        validate_controls(F="1 N")
    with pytest.raises(ParameterError, match="real number"):
        validate_controls(beta=np.array([True]))
