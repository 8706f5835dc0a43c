"""Admittance module (spec §6.1, §6.3, §6.5): FRF files, the modal fit, plots, the command.

The recovery tests fit the default SYNTHETIC table (§6.5, 51 modes) plus two fixture modes
below 10 Hz from its own Eq. (1') admittances on 2 Hz–8 kHz at 0.5 Hz (15 997 points, a
typical hammer-test resolution), with 1 % rms relative complex noise (Y·(1 + ε), Re ε and
Im ε independent normal, σ = 0.71 %, seed 0, independent per point and component).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bowsim_core.analysis import admittance as adm
from bowsim_core.cli import main as bowsim
from bowsim_core.errors import DataFileError, ParameterError
from bowsim_core.io.data import ModalTable, load_body_table
from bowsim_core.model.body import ModalBody, admittance
from bowsim_core.model.params import ModelParams

F_GRID = np.arange(2.0, 8000.0, 0.5)
FIXTURES = {"F1": (3.0, 8.0, 3.0, 30.0), "F2": (7.0, 12.0, 1.5, -60.0)}  # f, Q, m, theta


@pytest.fixture(scope="module")
def table() -> ModalTable:
    return load_body_table()


@pytest.fixture(scope="module")
def suspended(table) -> ModalTable:
    """The body on its suspension: two fixture modes below 10 Hz, then the 51 body modes."""
    fx = np.array(list(FIXTURES.values()))
    return dataclasses.replace(
        table, index=np.arange(1, len(table) + 3), names=tuple(FIXTURES) + table.names,
        f_hz=np.r_[fx[:, 0], table.f_hz], Q=np.r_[fx[:, 1], table.Q],
        m_kg=np.r_[fx[:, 2], table.m_kg], theta_deg=np.r_[fx[:, 3], table.theta_deg])


@pytest.fixture(scope="module")
def measured(suspended) -> adm.FRF:
    return adm.table_frf(suspended, F_GRID, noise=0.01, seed=0)


@pytest.fixture(scope="module")
def fit(suspended, measured) -> adm.ModalFit:
    return adm.fit_modal_table(measured, suspended.f_hz, suspended.Q, names=suspended.names)


# --- recovery (§6.3, issue 4 item 6) ------------------------------------------------------------

def test_fit_keeps_the_51_body_modes_and_drops_the_fixture_modes(fit, table):
    assert fit.table.names == table.names
    assert [d[0] for d in fit.dropped] == ["F1", "F2"]
    assert all("fixture" in d[2] for d in fit.dropped)
    np.testing.assert_array_equal(fit.table.f_hz, table.f_hz)
    np.testing.assert_array_equal(fit.table.Q, table.Q)


def test_fit_recovers_all_51_masses_within_2_percent(fit, table):
    # The worst mode is M49 (5.6 kHz): modal overlap ~2.7 there (bandwidth 277 Hz, spacing
    # 99 Hz), so neighbouring basis functions are nearly collinear; its standard error is
    # 0.68 % at this noise and resolution (seed 0 gives 1.34 %; 20 seeds: at most 1.69 %).
    err = fit.table.m_kg / table.m_kg - 1.0
    assert np.max(np.abs(err)) <= 0.02, dict(zip(table.names, np.round(100 * err, 2), strict=True))


def test_fit_recovers_all_51_angles_within_2_degrees(fit, table):
    # All 51 modes, including M33 (1.7 deg) and M50 (0.6 deg). Their Y_yy shares
    # B = sin^2(theta)/m are 1.5 and 0.11 standard errors (the neighbours dominate Y_yy there),
    # so B is not detected and |theta| = atan(sqrt(B/A)) sits at the noise floor
    # sqrt(sigma_B/A) = 1.4 and 1.8 deg. That is a limit of the data, not of the fit: M50's
    # angle is unidentifiable at 1 % noise, and in about 1 noise draw in 20 it comes out
    # beyond 2 deg (2.8 deg, seed 15). Seed 0 is the only draw used here.
    err = fit.table.theta_deg - table.theta_deg
    assert np.max(np.abs(err)) <= 2.0, dict(zip(table.names, np.round(err, 2), strict=True))


def test_quadrant_signs_and_angle_uncertainty(fit, table):
    body = fit.kept
    B, sB, rng = fit.B[body], fit.sigma_B[body], fit.theta_range_deg[body]
    detected = B > adm.DETECTION_SIGMAS * sB
    true = table.theta_deg
    # Every mode more than 2 deg off X has its Y_yy share detected (all but M33 and M50), and
    # for every detected mode the sign of theta, from the unconstrained Y_xy fit, is right.
    assert np.all(detected[np.abs(true) > 2.0])
    assert detected.sum() >= 49
    assert np.all(np.sign(fit.table.theta_deg[detected]) == np.sign(true[detected]))
    # The reported 3-sigma range of |theta| contains the truth for all 51 modes (a 3-sigma
    # statement per mode: about 0.07 misses expected per noise draw over 51 modes).
    assert np.all((rng[:, 0] <= np.abs(true)) & (np.abs(true) <= rng[:, 1]))
    # The reconstructed Y_xy = sum sgn(C) sqrt(AB) G' matches at the noise level (§6.3 step 4).
    assert fit.misfit["xy"] < 0.011
    assert 0.009 < fit.misfit["xx"] < 0.011 and 0.009 < fit.misfit["yy"] < 0.011


def test_noise_free_fit_is_exact(suspended):
    frf = adm.table_frf(suspended, F_GRID[::4])
    fit = adm.fit_modal_table(frf, suspended.f_hz, suspended.Q, names=suspended.names)
    np.testing.assert_allclose(fit.table.m_kg, suspended.m_kg[2:], rtol=1e-7)
    np.testing.assert_allclose(fit.table.theta_deg, suspended.theta_deg[2:], atol=1e-5)


def test_fixture_modes_must_be_in_the_basis(suspended, measured, table):
    # Without the two fixture modes in the basis, their mass-like tails (Y ~ 1/(i w m)) cannot
    # be represented: the fit is poor at low frequency and low body modes are corrupted.
    bare = adm.fit_modal_table(measured, table.f_hz, table.Q, names=table.names)
    assert bare.misfit["xx"] > 5 * 0.01
    ok = np.isin(table.names, bare.table.names)
    err = np.abs(bare.table.m_kg / table.m_kg[ok] - 1.0)
    assert (~ok).any() or err.max() > 0.02
    kept_all = adm.fit_modal_table(measured, suspended.f_hz, suspended.Q, fixture_cutoff_hz=0)
    assert len(kept_all.table.names) == 53 and not kept_all.dropped


def test_written_table_loads_back_and_reproduces_eq1(fit, tmp_path):
    path = tmp_path / "body.csv"
    adm.write_body_table(path, fit.table, fit.provenance())
    text = path.read_text()
    assert text.count("\n#") + text.startswith("#") >= 3 and "k,name,f_hz,Q,m_kg,theta_deg" in text
    assert "dropped F1 (3 Hz): fixture mode" in text and "M50 |theta| <=" in text
    loaded = load_body_table(path)
    assert loaded.names == fit.table.names
    # Eq. (1') of the loaded table (bowsim_core.model.body) equals the fit's own reconstruction.
    G = adm.modal_basis(F_GRID, fit.f_hz, fit.Q)[:, fit.kept]
    A, B, C = fit.A[fit.kept], fit.B[fit.kept], fit.C[fit.kept]
    own = (G @ A, G @ B, G @ (np.sign(C) * np.sqrt(A * B)))
    Y = admittance(F_GRID, loaded, "modal_2d")
    scale = (np.abs(own[0]), np.abs(own[1]), np.sqrt(np.abs(own[0] * own[1])))
    for y_loaded, y_own, s in zip(Y, own, scale, strict=True):
        assert np.max(np.abs(y_loaded - y_own) / s) < 1e-7


# --- pole identification ------------------------------------------------------------------------

def test_identify_poles_finds_the_isolated_modes(measured, suspended):
    f_k, Q_k = adm.identify_poles(measured)
    # Below 1.1 kHz the modes are isolated (bandwidth < spacing): each is found.
    isolated = suspended.f_hz < 1100
    for f, q in zip(suspended.f_hz[isolated], suspended.Q[isolated], strict=True):
        j = np.argmin(np.abs(f_k - f))
        assert abs(f_k[j] / f - 1) < 0.005, (f, f_k[j])
        if f > 10:  # the 3 Hz fixture peak is cut by the 2 Hz band edge
            assert abs(Q_k[j] / q - 1) < 0.10, (f, q, Q_k[j])


# --- FRF files ----------------------------------------------------------------------------------

@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_frf_file_round_trip(measured, tmp_path, suffix):
    path = tmp_path / f"frf{suffix}"
    adm.write_frf(path, measured, ["test"])
    back = adm.load_frf(path)
    np.testing.assert_allclose(back.f_hz, measured.f_hz, rtol=1e-12)
    for c in adm.COMPONENTS:
        np.testing.assert_allclose(back.component(c), measured.component(c), rtol=1e-9)


HEADER = "f_hz,Re_Yxx,Im_Yxx,Re_Yyy,Im_Yyy,Re_Yxy,Im_Yxy"
ROW1 = "100,0.01,0.002,0.003,0.001,0.0001,0.0002"
ROW2 = "101,0.01,0.002,0.003,0.001,0.0001,0.0002"


@pytest.mark.parametrize("text, line, words", [
    ("", None, "empty file"),
    ("# only a comment\n", None, "empty file"),
    ("f_hz,Re_Yxx,Im_Yxx,Re_Yyy,Im_Yyy,Re_Yxy\n" + ROW1, 1, "missing column 'Im_Yxy'"),
    (HEADER.replace("Re_Yxx", "ReYxx") + "\n" + ROW1, 1, "unknown column 'ReYxx'"),
    (HEADER + ",f_hz\n", 1, "appears twice"),
    (f"# c\n{HEADER}\n{ROW1}\n101,0.01,abc,0.003,0.001,0.0001,0.0002\n", 4,
     "Im_Yxx = 'abc' is not a number"),
    (f"{HEADER}\n{ROW1}\n101,0.01,0.002,nan,0.001,0.0001,0.0002\n", 3,
     "Re_Yyy = 'nan' is not finite"),
    (f"{HEADER}\n{ROW1}\n101,0.01,0.002\n", 3, "3 columns, the header has 7"),
    (f"{HEADER}\n{ROW1}\n{ROW1}\n", 3, "is not greater than the previous"),
    (f"{HEADER}\n{ROW2}\n{ROW1}\n", 3, "frequencies must strictly increase"),
    (f"{HEADER}\n{ROW1}\n", None, "1 data rows"),
    (f"{HEADER}\n{ROW1.replace('100', '0', 1)}\n{ROW2}\n", 2, "must be > 0"),
    (f"# c\n{ROW1}\n{ROW2}\n", 2, "no header line: expected f_hz,Re_Yxx"),
])
def test_malformed_csv_is_refused_with_file_line_and_problem(tmp_path, text, line, words):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(DataFileError) as exc:
        adm.load_frf(path)
    assert exc.value.line == line and str(path) in str(exc.value) and words in str(exc.value)


def test_csv_encoding(tmp_path):
    path = tmp_path / "excel.csv"
    path.write_bytes(f"\ufeff{HEADER}\n{ROW1}\n{ROW2}\n".encode())  # spreadsheet BOM
    assert adm.load_frf(path).f_hz.tolist() == [100.0, 101.0]
    path.write_bytes(b"\xff\xfe" + HEADER.encode("utf-16-le"))
    with pytest.raises(DataFileError, match="not UTF-8 text"):
        adm.load_frf(path)


def _npz(**over):
    f = np.array([100.0, 101.0, 102.0])
    keys = {"f_hz": f, "Y_xx": f * (1 + 1j) * 1e-4, "Y_yy": f * 1e-4 + 0j, "Y_xy": f * 1e-5j}
    keys.update(over)
    return {k: v for k, v in keys.items() if v is not None}


@pytest.mark.parametrize("arrays, words", [
    (_npz(Y_xy=None), "missing key 'Y_xy'"),
    (_npz(Y_yy=np.ones((3, 2))), "key 'Y_yy': shape (3, 2), expected 1-D"),
    (_npz(Y_xx=np.ones(4)), "key 'Y_xx': shape (4,) differs from f_hz (3,)"),
    (_npz(Y_xx=np.array([1, np.nan, 1j])), "key 'Y_xx': element 1"),
    (_npz(f_hz=np.array([100.0, 100.0, 102.0])), "element 1 = 100.0 is not greater"),
    (_npz(f_hz=np.array([100.0, 101.0, 102.0]) + 0j), "dtype complex128 is not real"),
    (_npz(Y_xy=np.array(["a", "b", "c"])), "key 'Y_xy': dtype <U1 is not numeric"),
])
def test_malformed_npz_is_refused_with_file_key_and_problem(tmp_path, arrays, words):
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(DataFileError) as exc:
        adm.load_frf(path)
    assert str(path) in str(exc.value) and words in str(exc.value)


def test_unknown_format_and_missing_file(tmp_path):
    with pytest.raises(DataFileError, match="unknown FRF format '.txt'"):
        adm.load_frf(tmp_path / "a.txt")
    with pytest.raises(DataFileError, match="no such file"):
        adm.load_frf(tmp_path / "a.csv")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(DataFileError, match="not a readable .npz"):
        adm.load_frf(tmp_path / "junk.npz")


@pytest.mark.parametrize("kwargs, words", [
    ({"Q_k": [30.0, -1.0]}, "Q_k[1] = -1 is outside the allowed range (0, inf)"),
    ({"f_k": [100.0, np.nan]}, "f_k[1] = nan"),
    ({"Q_k": [30.0]}, "two 1-D arrays of one nonzero length"),
    ({"names": ["a"]}, "2 names, one per mode"),
    ({"band": (500.0, 100.0)}, "0 <= f_lo < f_hi"),
    ({"band": (100.0, 100.4)}, "a band with at least 3 points for 2 modes"),
    ({"fixture_cutoff_hz": -1.0}, "fixture_cutoff_hz = -1 "),
    ({"f_k": [100.0, 100.0]}, "distinct modes"),
])
def test_bad_fit_arguments_are_refused(measured, kwargs, words):
    args = {"f_k": [100.0, 200.0], "Q_k": [30.0, 30.0]} | kwargs
    with pytest.raises(ParameterError) as exc:
        adm.fit_modal_table(measured, **args)
    assert words in str(exc.value)


def test_mode_list_errors(tmp_path):
    path = tmp_path / "modes.csv"
    path.write_text("name,f_hz\nA,100\n")
    with pytest.raises(DataFileError, match="modes.csv:1: missing column 'Q'"):
        adm.load_mode_list(path)
    path.write_text("name,f_hz,Q\nA,100,30\nB,200,-3\n")
    with pytest.raises(DataFileError, match="modes.csv:3: column Q: -3.0 must be finite and > 0"):
        adm.load_mode_list(path)


# --- plots and the command ------------------------------------------------------------------------

def test_plots_are_written(fit, measured, tmp_path):
    sub = measured.band(20, 8000)
    sub = adm.FRF(sub.f_hz[::4], sub.Y_xx[::4], sub.Y_yy[::4], sub.Y_xy[::4])  # 2 Hz lines
    adm.plot_admittance(tmp_path / "fit.png", fit.table, sub)
    adm.plot_admittance(tmp_path / "table.svg", fit.table)
    png = (tmp_path / "fit.png").read_bytes()
    svg = (tmp_path / "table.svg").read_text()
    assert png.startswith(b"\x89PNG") and len(png) > 20000
    assert "<svg" in svg and len(svg) > 20000


def test_command_synth_fit_plot(suspended, tmp_path, capsys):
    modes = tmp_path / "modes.csv"
    adm.write_body_table(modes, suspended)  # a body table is a valid mode list
    frf, body = tmp_path / "frf.npz", tmp_path / "body.csv"
    assert bowsim(["admittance", "synth", "-o", str(frf), "--df", "2", "--noise", "0.01"]) == 0
    assert bowsim(["admittance", "fit", str(frf), "--modes", str(modes), "-o", str(body),
                   "--plot", str(tmp_path / "fit.svg")]) == 0
    assert "51 modes (2 dropped)" in capsys.readouterr().out
    fitted = load_body_table(body)
    assert fitted.synthetic  # fitted to data made from the SYNTHETIC table: marked so
    assert fitted.names == suspended.names[2:]
    assert np.max(np.abs(fitted.m_kg / suspended.m_kg[2:] - 1)) < 0.05
    # what the simulator does with `body: {table: body.csv}` (simulator.py)
    params = ModelParams.from_yaml(f"body: {{table: '{body}'}}\n")
    assert len(ModalBody.from_table(load_body_table(params.body.table), 88200.0, 0.5)
               .new_state()) == 51
    assert bowsim(["admittance", "poles", str(frf), "-o", str(modes)]) == 0
    assert len(adm.load_mode_list(modes)[1]) >= 20
    assert bowsim(["admittance", "plot", "--table", str(body), "--measured", str(frf),
                   "-o", str(tmp_path / "a.png")]) == 0
    assert (tmp_path / "a.png").stat().st_size > 20000 and (tmp_path / "fit.svg").stat().st_size


def test_command_reports_a_malformed_file(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text(f"{HEADER}\n{ROW1}\n{ROW1}\n")
    assert bowsim(["admittance", "plot", "--measured", str(bad), "-o",
                   str(tmp_path / "x.png")]) == 1  # a runtime error (bowsim_core.cli)
    err = capsys.readouterr().err
    assert f"{bad}:3:" in err and "strictly increase" in err
