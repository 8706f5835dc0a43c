"""Video traces: malformed files give clear errors; alignment recovers a known lag and
amplitude ratio; metrics are the physics of ideal Helmholtz motion; the CLI and Rerun view."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from bowsim_core.analysis import compare, trace
from bowsim_core.errors import DataFileError, ParameterError

F0 = 146.8
P = 1.0 / F0
GOOD = """# frame_rate: 1000
# position: 138
# position_unit: mm
# unit: mm
# beta: 0.08
# a free note: ignored
time,x,y
""" + "".join(f"{i / 1000},{math.sin(i / 5):.6f},0\n" for i in range(40))


def _write(tmp_path, text, name="t.csv", sidecar=None):
    p = tmp_path / name
    p.write_text(text)
    if sidecar is not None:
        p.with_suffix(".yaml").write_text(sidecar)
    return p


def test_load_good_trace_units(tmp_path):
    tr = trace.load_trace(_write(tmp_path, GOOD))
    assert tr.quantity == "displacement" and tr.position == pytest.approx(0.138)
    assert tr.frame_rate == 1000 and tr.components == ["x", "y"] and not tr.synthetic
    assert tr.beta == 0.08
    assert tr.x[5] == pytest.approx(1e-3 * math.sin(1.0), abs=1e-9)
    # metadata from a sidecar YAML instead of the header
    body = GOOD.split("time,x,y\n")[1]
    tr2 = trace.load_trace(_write(tmp_path, "time,x\n" + body.replace(",0\n", "\n"), "s.csv",
                                  "frame_rate: 1000\nposition: 0.138\nunit: m/s\n"))
    assert tr2.quantity == "velocity" and tr2.y is None and tr2.position == 0.138
    assert tr2.beta is None  # optional
    with pytest.raises(DataFileError, match="no 'y' column"):
        tr2.component("y")


@pytest.mark.parametrize("edit, match", [
    (lambda s: s.replace("# frame_rate: 1000\n", ""), "frame_rate' is missing"),
    (lambda s: s.replace("# unit: mm", "# unit: furlong"), "unit = 'furlong' is not one of"),
    (lambda s: s.replace("# frame_rate: 1000", "# frame_rate: -5"),
     r"frame_rate = '-5' is outside the allowed range \(0, inf\)"),
    (lambda s: s.replace("# frame_rate: 1000", "# frame_rate: 1500"),
     "disagrees with the time column"),
    (lambda s: s.replace("# position: 138", "# position: abc"), "position = 'abc' is not a"),
    (lambda s: s.replace("# beta: 0.08", "# beta: 0.7"),
     r"beta = '0.7' is outside the allowed range \(0, 0.5\)"),
    (lambda s: s.replace("# beta: 0.08", "# beta: -0.1"),
     r"beta = '-0.1' is outside the allowed range \(0, 0.5\)"),
    (lambda s: s.replace("# unit: mm", "# unit: mm\n# frame_rte: 3"), "unknown metadata key"),
    (lambda s: s.replace("time,x,y", "t,x,y"), "has no 'time' column"),
    (lambda s: s.replace("time,x,y", "time,a,b"), "neither 'x' nor 'y'"),
    (lambda s: s.replace("0.01,", "0.01,oops,", 1), "is not a number|cells, expected"),
    (lambda s: s.replace("\n0.012,", "\n0.012,nan,0\n0.0125,", 1), "not finite"),
    (lambda s: s.replace("\n0.012,", "\n0.011,", 1), "time must increase"),
    (lambda s: s.split("\n0.01,")[0], "10 frames; at least 16 are needed"),
    (lambda s: s.replace("0.005,", "0.005,1,", 1), "cells, expected 3"),
])
def test_malformed_traces_give_clear_errors(tmp_path, edit, match):
    with pytest.raises(DataFileError, match=match) as exc:
        trace.load_trace(_write(tmp_path, edit(GOOD)))
    assert str(tmp_path / "t.csv") in str(exc.value)


def test_sidecar_conflict_and_missing_file(tmp_path):
    with pytest.raises(DataFileError, match="disagrees with the CSV header"):
        trace.load_trace(_write(tmp_path, GOOD, sidecar="frame_rate: 2000\n"))
    with pytest.raises(DataFileError, match="no such trace file"):
        trace.load_trace(tmp_path / "none.csv")


def _reference(duration=0.3, quantity="displacement"):
    return compare.motion_from_trace(trace.synthetic_trace(
        duration=duration, frame_rate=44100.0, quantity=quantity), "sim")


@pytest.mark.parametrize("lag, gain, period_lock", [(1.2345e-3, 0.8, True),
                                                    (-2.5e-3, 1.3, True),
                                                    (5.0e-3, 0.5, False)])
def test_alignment_recovers_lag_and_amplitude_ratio(lag, gain, period_lock):
    ref = _reference()
    other = compare.motion_from_trace(trace.synthetic_trace(
        duration=0.05, frame_rate=20_000.0, lag=lag, gain=gain, noise=0.02, seed=3,
        y_ratio=0.15), "video")
    start = 14 * P  # a whole number of periods: the other's t=0 is at the same phase
    res = compare.compare(ref, other, start=start, period_lock=period_lock)
    m = res.metrics
    assert m["lag_s"] == pytest.approx(lag, abs=0.1 / 20_000)  # a tenth of a frame
    assert m["amplitude_ratio"] == pytest.approx(gain, rel=0.01)
    assert m["gain"] == pytest.approx(gain, rel=0.01)
    assert m["correlation"] > 0.999
    assert m["period_reference_s"] == pytest.approx(P, rel=1e-3)
    assert m["period_other_s"] == pytest.approx(P, rel=1e-3)
    assert m["yx_ratio_other"] == pytest.approx(0.15, rel=0.03)
    # ideal Helmholtz at x = 0.2 L: the corner splits the period 0.2 / 0.8
    assert m["corner_fraction_reference"] == pytest.approx(0.2, abs=0.01)
    assert m["corner_fraction_other"] == pytest.approx(0.2, abs=0.01)
    assert abs(m["corner_offset_s"]) < 1.0 / 20_000
    # the error is the gain mismatch (plus 2 % tracking noise): |1 - gain| / gain of the other
    assert m["nrmse"] == pytest.approx(abs(1 - gain) / gain, abs=0.03)
    b = res.other["x"] - res.other["x"].mean()
    assert m["rms_error"] == pytest.approx(m["nrmse"] * np.sqrt(np.mean(b ** 2)))


def test_period_lock_restricts_window_and_velocity_traces():
    ref = _reference(quantity="velocity")
    other = compare.motion_from_trace(trace.synthetic_trace(
        duration=0.04, frame_rate=25_000.0, lag=1e-3, quantity="velocity"), "video")
    res = compare.compare(ref, other, start=10 * P, period_lock=True, max_lag=0.5)
    assert res.metrics["max_lag_s"] == pytest.approx(P / 2, rel=1e-3)
    assert res.metrics["lag_s"] == pytest.approx(1e-3, abs=4e-6)
    # a displacement trace against a velocity reference is differentiated first
    disp = compare.motion_from_trace(trace.synthetic_trace(duration=0.04, lag=1e-3), "video")
    res2 = compare.compare(ref, disp, start=10 * P, period_lock=True)
    assert res2.metrics["lag_s"] == pytest.approx(1e-3, abs=2e-5)
    with pytest.raises(ParameterError, match="start"):
        compare.compare(ref, other, start=0.29)
    with pytest.raises(ParameterError, match="component"):
        compare.compare(ref, other, component="z")


def test_position_mismatch_is_reported():
    ref = _reference()
    other = compare.motion_from_trace(trace.synthetic_trace(duration=0.03, position=0.2), "v")
    m = compare.compare(ref, other, start=10 * P).metrics
    assert m["position_mismatch_m"] == pytest.approx(0.062) and "warning" in m


def test_example_trace_is_the_documented_synthetic_file(tmp_path):
    ex = trace.load_trace(trace.EXAMPLE_TRACE)
    assert ex.synthetic and "SYNTHETIC" in ex.description and ex.frame_rate == 20_000
    assert ex.beta == 0.1 and "beta=0.1" in ex.description  # the motion's own bow position
    regenerated = trace.write_example_trace(tmp_path / "ex.csv")
    assert (tmp_path / "ex.csv").read_text() == trace.EXAMPLE_TRACE.read_text()
    np.testing.assert_allclose(ex.x, regenerated.x, rtol=1e-8, atol=1e-15)


def test_compare_cli_with_run_and_two_runs(tmp_path, capsys):
    pytest.importorskip("rclpy")  # the fixture run is serialised by rclpy
    from mcap_fixtures import write_run

    from bowsim_core.cli import main
    from bowsim_core.views.viz import read_rrd

    run = tmp_path / "run.mcap"
    write_run(run, n_blocks=40)
    tr_path = tmp_path / "video.csv"
    trace.write_trace(tr_path, trace.synthetic_trace(duration=0.1, lag=0.002, rounding=0,
                                                     y_ratio=0.3, y_delay=7 / 44100,
                                                     frame_rate=10_000), unit="mm")
    # default placement: centred in the longest Helmholtz span (labels end at 0.11-0.20 s)
    assert compare.helmholtz_start(run, 0.05, 0.01) == pytest.approx(0.13)
    assert compare.helmholtz_start(run, 0.2, 0.01) is None
    rrd = tmp_path / "cmp.rrd"
    assert main(["compare", str(run), str(tr_path), "--start", str(22 * P),
                 "--period-lock", "--json", "--rrd", str(rrd)]) == 0
    m = json.loads(capsys.readouterr().out.split("open in Rerun")[0])
    assert m["lag_s"] == pytest.approx(0.002, abs=2e-5) and m["correlation"] > 0.999
    assert m["yx_ratio_reference"] == pytest.approx(0.3, rel=0.02)
    _, ents = read_rrd(rrd)
    assert ents["/compare/sim/x"].rows == ents["/compare/video/x"].rows == m["frames"]
    for side in ("sim", "video"):  # drawn about their means, so they overlay
        x = ents[f"/compare/{side}/x"].scalars
        assert abs(x.mean()) < 1e-9 * np.abs(x).max() and np.ptp(x) > 0
    # two simulated runs: identical runs align at zero lag with correlation 1
    assert main(["compare", str(run), str(run), "--json"]) == 0
    m2 = json.loads(capsys.readouterr().out)
    assert m2["lag_s"] == pytest.approx(0.0, abs=1e-9) and m2["nrmse"] < 1e-6
    bad = tmp_path / "bad.csv"
    bad.write_text("time,x\n0,1\n")
    assert main(["compare", str(run), str(bad)]) == 1
    assert "frame_rate' is missing" in capsys.readouterr().err


def _wrapped_lag(start):
    """The lag that aligns a trace of phase 0 at its t = 0 with the fixture's motion at
    ``start`` [s], wrapped to +-P/2."""
    frac = (start * F0) % 1.0
    return (frac - (frac >= 0.5)) / F0


def test_compare_cli_places_the_trace_at_its_own_beta(tmp_path, capsys):
    """A run at beta 0.05 (blocks 0-49), then 0.1 (50-79), Helmholtz throughout: a trace at
    beta 0.1 goes into the beta = 0.1 part, and the reading says they agree; a trace that
    does not state its beta goes into the longest Helmholtz span, at 0.05, and the reading
    says the amplitudes differ (Helmholtz amplitude ~ 1/beta); a forced mismatch says so."""
    pytest.importorskip("rclpy")
    from mcap_fixtures import BLOCK, FS, write_run

    from bowsim_core.cli import main

    run = tmp_path / "run.mcap"
    write_run(run, n_blocks=80, beta=[0.05] * 50 + [0.1] * 30,
              regimes=[None] * 10 + [0] * 70)
    tr = trace.synthetic_trace(duration=0.05, frame_rate=10_000, rounding=0, beta=0.1)
    with_beta, without = tmp_path / "b.csv", tmp_path / "nb.csv"
    trace.write_trace(with_beta, tr, unit="mm")
    trace.write_trace(without, replace(tr, beta=None), unit="mm")
    # labels of 4410-sample windows: entirely at beta 0.1 for window ends 60..80 blocks
    start = 0.5 * (60 * BLOCK / FS + 80 * BLOCK / FS - 0.05)
    assert compare.helmholtz_start(run, 0.05, 0.01, beta=0.1) == pytest.approx(start)
    assert compare.helmholtz_start(run, 0.19, 0.01, beta=0.1) is None

    assert main(["compare", str(run), str(with_beta), "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["start_s"] == pytest.approx(start) and "at the trace's beta = 0.1" in m["placement"]
    assert m["beta_reference_min"] == m["beta_reference_max"] == 0.1
    assert m["beta_other_min"] == m["beta_other_max"] == 0.1
    assert m["period_lock"] and m["max_lag_s"] == pytest.approx(P / 2, rel=1e-3)
    assert m["lag_s"] == pytest.approx(_wrapped_lag(start), abs=1e-5)
    assert m["correlation"] > 0.999 and m["nrmse"] < 0.05
    t0, t1 = m["window_reference_s"]
    assert m["reading"] == (
        f"simulation at beta = 0.100 (t {t0:.2f}-{t1:.2f} s) vs video (SYNTHETIC) "
        f"beta = 0.100: shapes agree (corr {m['correlation']:.3f}, NRMSE {m['nrmse']:.2f}, "
        f"amplitude ratio {m['amplitude_ratio']:.2f})")

    assert main(["compare", str(run), str(without)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    # the longest Helmholtz span (window ends 0.11-0.80 s) is mostly at beta 0.05
    assert "the longest Helmholtz span" in out[2] and "0.4300 s" in out[2]
    assert out[-1].startswith("simulation at beta = 0.050 (t 0.4") and "beta unknown: " \
        "shapes agree, amplitudes differ" in out[-1] and "amplitude ratio 0.50" in out[-1]

    assert main(["compare", str(run), str(with_beta), "--start", "0.3", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["placement"] == "--start" and m["beta_reference_max"] == 0.05
    assert "beta = 0.050 (t 0.3" in m["reading"] and "different bow positions" in m["reading"]

    # across the slide the run's beta is reported as a range
    assert main(["compare", str(run), str(with_beta), "--start", "0.48", "--json"]) == 0
    assert "beta = 0.050-0.100 (moving)" in json.loads(capsys.readouterr().out)["reading"]


def test_compare_cli_unlocks_the_lag_on_request(tmp_path, capsys):
    """By default the lag is locked to +-P/2 (the phase within one period); --no-period-lock
    searches +-max-lag, where a periodic motion matches at the lag plus whole periods."""
    pytest.importorskip("rclpy")
    from mcap_fixtures import write_run

    from bowsim_core.cli import main

    run = tmp_path / "run.mcap"
    write_run(run, n_blocks=40)
    tr_path = tmp_path / "video.csv"
    trace.write_trace(tr_path, trace.synthetic_trace(duration=0.05, lag=5e-4, rounding=0,
                                                     frame_rate=10_000), unit="mm")
    argv = ["compare", str(run), str(tr_path), "--start", str(22 * P), "--json"]
    assert main(argv) == 0
    locked = json.loads(capsys.readouterr().out)
    assert locked["period_lock"] and locked["max_lag_s"] == pytest.approx(P / 2, rel=1e-3)
    assert locked["lag_s"] == pytest.approx(5e-4, abs=2e-5)
    assert main([*argv, "--no-period-lock", "--max-lag", "0.009"]) == 0
    free = json.loads(capsys.readouterr().out)
    assert not free["period_lock"] and free["max_lag_s"] == 0.009
    assert abs(free["lag_s"]) <= 0.009
    periods = (free["lag_s"] - 5e-4) / P
    assert abs(periods - round(periods)) * P < 2e-5
