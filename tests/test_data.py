"""Modal data tables (spec §6.5, §9.3): shipped SYNTHETIC files and malformed-row errors."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from bowsim_core.errors import DataFileError
from bowsim_core.io.data import load_body_table, load_stick_table

BODY_HEAD = "# SYNTHETIC test table\nk,name,f_hz,Q,m_kg,theta_deg\n"
STICK_HEAD = "n,f_hz,Q,m_kg,theta_deg\n"


def test_default_body_table():
    t = load_body_table()
    assert len(t) == 51 and t.synthetic
    assert t.names[:5] == ("A0", "CBR", "B1-", "B1+", "A1") and t.names[-1] == "M51"
    assert t.index.tolist() == list(range(1, 52))
    assert (t.f_hz[1], t.Q[1], t.m_kg[1], t.theta_deg[1]) == (143.0, 30.0, 0.45, 5.0)
    assert (t.f_hz[-1], t.Q[-1], t.m_kg[-1], t.theta_deg[-1]) == (5923.4, 23.5, 0.24, -37.6)
    assert np.all(np.diff(t.f_hz) > 0) and t.f_hz[-1] < 6000.0  # 51 modes to 6 kHz (§3.2)
    assert t.sha256 == hashlib.sha256(Path(t.path).read_bytes()).hexdigest()
    assert not t.f_hz.flags.writeable
    assert "SYNTHETIC" in Path(t.path).read_text().splitlines()[0]


def test_default_stick_table():
    t = load_stick_table()
    assert len(t) == 14 and t.synthetic
    assert t.names[0] == "n1"
    # f_k = 60 ((2k+1)/3)^2 for k >= 2 (§9.3)
    k = np.arange(2, 15)
    np.testing.assert_allclose(t.f_hz[1:], 60 * ((2 * k + 1) / 3) ** 2, atol=0.05)
    assert np.all(t.Q == 10) and t.m_kg[0] == 0.01 and t.theta_deg[0] == 82.6


def test_user_table_without_synthetic_marker(tmp_path):
    p = tmp_path / "b.csv"
    p.write_text("k,name,f_hz,Q,m_kg,theta_deg\n\n 2 , X , 100 , 20 , 0.5 , -10\n1,Y,200,30,1,0\n")
    t = load_body_table(p)
    assert not t.synthetic and t.index.tolist() == [2, 1] and t.names == ("X", "Y")
    assert t.theta_deg.tolist() == [-10.0, 0.0]


@pytest.mark.parametrize("rows,line,match", [
    ("1,A,100,20,0.5\n", 3, "missing column.*theta_deg"),
    ("1,A,100,20,0.5,0,7\n", 3, "extra column"),
    ("1,A,1o0,20,0.5,0\n", 3, "f_hz = '1o0' is not a number"),
    ("1,A,100,20,0.5,0\n2,B,200,20,0,0\n", 4, "m_kg = 0 must be > 0"),
    ("1,A,100,20,-0.5,0\n", 3, "m_kg = -0.5 must be > 0"),
    ("1,A,100,0,0.5,0\n", 3, "Q = 0 must be > 0"),
    ("1,A,-100,20,0.5,0\n", 3, "f_hz = -100 must be > 0"),
    ("1,A,100,20,0.5,nan\n", 3, "theta_deg = 'nan' is not finite"),
    ("1,A,100,20,0.5,0\n# c\n1,B,200,20,0.5,0\n", 5, "duplicate k = 1 \\(first on line 3\\)"),
    ("x,A,100,20,0.5,0\n", 3, "k = 'x' is not an integer"),
    ("0,A,100,20,0.5,0\n", 3, "k = 0 must be >= 1"),
    ("1,,100,20,0.5,0\n", 3, "name is empty"),
])
def test_malformed_body_rows(tmp_path, rows, line, match):
    p = tmp_path / "bad.csv"
    p.write_text(BODY_HEAD + rows)
    with pytest.raises(DataFileError, match=match) as exc:
        load_body_table(p)
    assert exc.value.line == line and exc.value.path == str(p)
    assert f"bad.csv:{line}:" in str(exc.value)
    assert isinstance(exc.value, ValueError)


def test_malformed_stick_rows_and_files(tmp_path):
    p = tmp_path / "s.csv"
    p.write_text(STICK_HEAD + "1,60,10,0.01,80\n2,166.7,-10,0.01,70\n")
    with pytest.raises(DataFileError, match="Q = -10 must be > 0") as exc:
        load_stick_table(p)
    assert exc.value.line == 3
    p.write_text("k,name,f_hz,Q,m_kg,theta_deg\n1,A,1,1,1,1\n")  # body header in a stick file
    with pytest.raises(DataFileError, match="header must be 'n,f_hz,Q,m_kg,theta_deg'") as exc:
        load_stick_table(p)
    assert exc.value.line == 1
    p.write_text("# only comments\n")
    with pytest.raises(DataFileError, match="no header"):
        load_stick_table(p)
    p.write_text(STICK_HEAD)
    with pytest.raises(DataFileError, match="no modes"):
        load_stick_table(p)
    with pytest.raises(DataFileError, match="cannot read"):
        load_stick_table(tmp_path / "missing.csv")
    p.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(DataFileError, match="UTF-8"):
        load_stick_table(p)
