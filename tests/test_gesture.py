"""Gesture scripts, recorded player data, the bad-input policy and the control buffer."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from bowsim_core.errors import DataFileError
from bowsim_core.gesture.controls import (
    BadInputPolicy,
    ControlBuffer,
    ControlSanitizer,
    constant_track,
)
from bowsim_core.gesture.script import CsvMapping, load_gesture, parse_gesture, parse_player_csv

CONFIG = Path(__file__).resolve().parents[1] / "bowsim_nodes" / "config"
R = 1000.0
START = "start: {force: 0.5, velocity: 0.05, beta: 0.1}\n"


def script(*segments: str, start: str = START, **kw):
    text = start + "segments:\n" + "".join(f"  - {s}\n" for s in segments)
    return parse_gesture(text, "t.yaml", control_rate=R, **kw)


def error_of(text: str, **kw) -> DataFileError:
    with pytest.raises(DataFileError) as info:
        parse_gesture(textwrap.dedent(text), "bad.yaml", control_rate=R, **kw)
    return info.value


# --- primitives ----------------------------------------------------------------------------

def test_hold_and_constant():
    t = script("hold: {duration: 0.01}", "constant: {duration: 0.02, force: 0.8, beta: 0.12}")
    assert len(t) == 30 and t.duration == pytest.approx(0.03)
    np.testing.assert_array_equal(t.force, [0.5] * 10 + [0.8] * 20)
    np.testing.assert_array_equal(t.beta, [0.1] * 10 + [0.12] * 20)
    np.testing.assert_array_equal(t.velocity, 0.05)
    assert t.source == "script:t.yaml" and not t.loop and t.violations == {}


def test_linear_ramp_from_current_and_from_pair():
    t = script("ramp: {duration: 0.004, force: 0.9}",
               "ramp: {duration: 0.005, velocity: [0.04, 0.08], shape: linear}")
    np.testing.assert_allclose(t.force[:4], [0.6, 0.7, 0.8, 0.9])  # ends exactly on target
    np.testing.assert_allclose(t.velocity[4:], [0.04, 0.05, 0.06, 0.07, 0.08])
    np.testing.assert_allclose(t.force[4:], 0.9)


def test_exponential_ramp_is_geometric():
    t = script("ramp: {duration: 0.01, force: 5.0, shape: exponential}",
               policy=BadInputPolicy(max_force_slew=1e6))
    ratios = t.force[1:] / t.force[:-1]
    np.testing.assert_allclose(ratios, 10 ** 0.1)
    assert t.force[-1] == pytest.approx(5.0)


def test_crescendo_and_diminuendo():
    t = script("crescendo: {duration: 0.5, force: 2.0}", "diminuendo: {duration: 0.5, force: 0.2}")
    assert np.all(np.diff(t.force[:500]) > 0) and np.all(np.diff(t.force[500:]) < 0)
    assert t.force[499] == pytest.approx(2.0) and t.force[-1] == pytest.approx(0.2)
    # the default shape is exponential: constant ratio between samples
    np.testing.assert_allclose(t.force[1:500] / t.force[:499], 4.0 ** (1 / 500))


def test_crescendo_must_increase():
    e = error_of(START + "segments:\n  - crescendo: {duration: 1.0, force: 0.3}\n")
    assert e.line == 3 and "must increase" in str(e)


def test_beta_sweep_log_spaced():
    t = script("beta_sweep: {duration: 1.0, beta: [0.02, 0.2]}",
               policy=BadInputPolicy(max_beta_slew=1.0))
    assert t.beta[0] == pytest.approx(0.02) and t.beta[-1] == pytest.approx(0.2)
    np.testing.assert_allclose(np.diff(np.log(t.beta)), math.log(10) / 999)
    assert t.violations == {}


def test_staircase_schelleng_levels():
    t = script("staircase: {steps: 20, step_duration: 0.05, force: [0.1, 2.5], spacing: log}",
               policy=BadInputPolicy(max_force_slew=1e6))
    levels = t.force[::50]
    np.testing.assert_allclose(levels, 0.1 * 25 ** (np.arange(20) / 19))  # seed §15.1 grid
    assert all(np.all(t.force[k * 50:(k + 1) * 50] == levels[k]) for k in range(20))
    lin = script("staircase: {steps: 3, step_duration: 0.01, beta: [0.05, 0.15], "
                 "spacing: linear}", policy=BadInputPolicy(max_beta_slew=1e3))
    np.testing.assert_allclose(lin.beta[::10], [0.05, 0.1, 0.15])


def test_bow_change_flips_speed_through_zero():
    t = script("bow_change: {duration: 0.004}", "hold: {duration: 0.002}", "bow_change: {}",
               "hold: {duration: 0.002}")
    np.testing.assert_allclose(t.velocity[:4], [0.025, 0.0, -0.025, -0.05])
    np.testing.assert_allclose(t.velocity[4:6], -0.05)
    np.testing.assert_allclose(t.velocity[6:], 0.05)  # instantaneous flip back
    np.testing.assert_array_equal(t.force, 0.5)


def test_repeat_and_loop():
    t = script("repeat: {count: 3, segments: [{hold: {duration: 0.002}}, "
               "{constant: {duration: 0.001, force: 0.6}}, {constant: {duration: 0.001, "
               "force: 0.5}}]}")
    np.testing.assert_allclose(t.force, [0.5, 0.5, 0.6, 0.5] * 3)
    looped = parse_gesture("loop: true\n" + START + "segments:\n  - ramp: {duration: 0.003, "
                           "force: 0.8}\n", control_rate=R)
    f, _, _ = looped.block(0, 7)
    np.testing.assert_allclose(f, [0.6, 0.7, 0.8, 0.6, 0.7, 0.8, 0.6])
    held = script("ramp: {duration: 0.003, force: 0.8}")
    np.testing.assert_allclose(held.block(1, 5)[0], [0.7, 0.8, 0.8, 0.8, 0.8])


def test_constant_track_validates():
    t = constant_track(0.544, 0.05, 0.037)
    assert len(t) == 1 and t.block(100, 3)[2].tolist() == [0.037] * 3
    with pytest.raises(DataFileError, match="beta = 0.5 is outside"):
        constant_track(0.5, 0.05, 0.5)


def test_shipped_scripts_load():
    names = sorted(p.name for p in CONFIG.glob("*.yaml") if not p.name.endswith("params.yaml"))
    assert {"seed_beta0037_F0544.yaml", "seed_beta002_F211.yaml", "crescendo_wedge.yaml",
            "beta_sweep.yaml", "beta_staircase.yaml", "player_synthetic.yaml"} <= set(names)
    for name in names:
        track = load_gesture(CONFIG / name)
        assert len(track) >= 1 and np.all(np.isfinite(track.force))
        assert track.violations == {}, name  # shipped examples respect the default limits
    seed = load_gesture(CONFIG / "seed_beta0037_F0544.yaml")
    assert np.all(seed.beta == 0.037) and np.all(seed.force == 0.544)
    wedge = load_gesture(CONFIG / "crescendo_wedge.yaml")
    assert len(set(wedge.beta.round(6))) >= 2  # the demo crescendo changes beta


# --- line-numbered errors --------------------------------------------------------------------

@pytest.mark.parametrize("text, line, needle", [
    ("start: {force: 0.5, velocity: 0.05, beta: 0.1}\nsegments:\n  - hold: {duration: 1\n",
     4, "malformed YAML"),
    (START + "segments:\n  - ramp: {duration: 1.0, force: -2}\n", 3,
     "segments[0].ramp.force = -2 is outside the allowed range [0, inf) N"),
    (START + "segments:\n  - hold: {duration: 0.1}\n\n  - ramp: {duration: 1, beta: 0.5}\n",
     5, "segments[1].ramp.beta = 0.5 is outside the allowed range (0, 0.5)"),
    (START + "segments:\n  - wobble: {duration: 1}\n", 3, "unknown segment kind 'wobble'"),
    (START + "segments:\n  - hold: {duration: 1, force: 1}\n", 3, "unknown key"),
    (START + "segments:\n  - hold: {}\n", 3, "segments[0].hold.duration is missing"),
    (START + "segments:\n  - hold: {duration: 0.0001}\n", 3, "one control sample"),
    (START + "segments:\n  - ramp: {duration: 1, force: .nan}\n", 3, "outside the allowed"),
    (START + "segments:\n  - ramp: {duration: 1, force: '1.0'}\n", 3, "is not a number"),
    (START + "segments:\n  - ramp: {duration: 1, force: 0.0, shape: exponential}\n", 3,
     "exponential ramp needs non-zero"),
    (START + "segments:\n  - ramp: {duration: 1, force: 1, shape: cubic}\n", 3,
     "segments[0].ramp.shape = 'cubic' is not one of linear, exponential"),
    (START + "segments:\n  - staircase: {steps: 3, step_duration: 0.1, force: [0.1, 1], "
     "spacing: geo}\n", 3, "segments[0].staircase.spacing = 'geo' is not one of log, linear"),
    (START + "segments:\n  - repeat: {count: 2.5, segments: [{hold: {duration: 1}}]}\n", 3,
     "count = 2.5 is not an integer"),
    ("start: {force: 0.5, velocity: 0.05}\nsegments:\n  - hold: {duration: 1}\n", 1,
     "start.beta is missing"),
    (START + "loop: yes please\nsegments:\n  - hold: {duration: 1}\n", 2, "not a boolean"),
    (START + "segments:\n  - !!python/object/apply:os.system ['echo hi']\n", 3,
     "unsupported YAML tag"),
    (START + "segments:\n  - hold: {duration: !!python/name:os.system }\n", 3, "bad value"),
    (START + "segments: []\n", 2, "non-empty list"),
])
def test_errors_name_line_field_value(text, line, needle):
    e = error_of(text)
    assert e.line == line, str(e)
    assert needle in str(e) and str(e).startswith(f"bad.yaml:{line}:")


def test_slew_reject_names_the_segment_line():
    text = (START + "segments:\n  - hold: {duration: 0.1}\n"
            "  - constant: {duration: 0.1, force: 2.5}\n")
    e = error_of(text, policy=BadInputPolicy(mode="reject"))
    assert e.line == 4 and "slew limit" in str(e) and "force" in str(e)
    clamped = parse_gesture(text, control_rate=R)  # default clamp: 2 N step limited at 1000 N/s
    assert clamped.violations == {"slew": 1}  # the second step is exactly 1 N
    np.testing.assert_allclose(clamped.force[99:103], [0.5, 1.5, 2.5, 2.5])


# --- recorded player data --------------------------------------------------------------------

CSV = textwrap.dedent("""\
    # SYNTHETIC test data
    time_ms,force_gf,pos_cm,dist_mm
    0,50,0.0,69
    10,50,0.05,69
    20,60,0.10,69
    30,60,0.15,69.69
    40,70,0.20,69.69
    """)
MAP = CsvMapping(time="time_ms", force="force_gf", bow_position="pos_cm",
                 bow_bridge_distance="dist_mm",
                 units={"time": "ms", "force": "gf", "bow_position": "cm",
                        "bow_bridge_distance": "mm"})


def test_csv_units_resampling_and_differentiation():
    t = parse_player_csv(CSV, MAP, "p.csv", control_rate=R, smoothing_s=0.0)
    assert len(t) == 41 and t.source == "csv:p.csv"
    np.testing.assert_allclose(t.velocity, 0.05)  # 0.05 cm per 10 ms
    np.testing.assert_allclose(t.force[[0, 10, 15, 20]], np.array([50, 50, 55, 60]) * 9.80665e-3)
    np.testing.assert_allclose(t.beta[[0, 40]], [0.1, 0.101])  # 69 mm / 0.69 m
    speed = CsvMapping(time="t", force="F", bow_speed="v", beta="b")
    s = parse_player_csv("t,F,v,b\n0,0.5,0.05,0.1\n0.002,0.6,-0.05,0.1\n", speed,
                         control_rate=R, smoothing_s=0.0)
    np.testing.assert_allclose(s.velocity, [0.05, 0.0, -0.05])


def test_csv_smoothing_is_zero_phase():
    rows = "\n".join(f"{i / 1000},{1.0 if i >= 500 else 0.5},0.05,0.1" for i in range(1000))
    t = parse_player_csv("t,F,v,b\n" + rows, CsvMapping(time="t", force="F", bow_speed="v",
                                                         beta="b"),
                         control_rate=R, smoothing_s=0.003,
                         policy=BadInputPolicy(max_force_slew=1e6))
    assert t.force[499] < 0.75 < t.force[500]  # symmetric about the step: no lag
    assert t.force[0] == pytest.approx(0.5) and t.force[-1] == pytest.approx(1.0)
    assert t.force[480] == pytest.approx(0.5, abs=1e-3) and np.all(np.diff(t.force) >= -1e-12)


@pytest.mark.parametrize("text, line, needle", [
    ("t,F,v,b\n0,0.5,0.05,0.1\n0.001,abc,0.05,0.1\n", 3, "'abc' is not a number"),
    ("t,F,v,b\n0,0.5,0.05,0.1\n0,0.5,0.05,0.1\n", 3, "does not increase"),
    ("t,F,v,b\n0,0.5,0.05,0.1\n0.001,0.5,0.05\n", 3, "3 fields"),
    ("t,F,v\n0,0.5,0.05\n", None, "column 'b' (beta) is not in the header"),
])
def test_csv_malformed(text, line, needle):
    with pytest.raises(DataFileError) as info:
        parse_player_csv(text, CsvMapping(time="t", force="F", bow_speed="v", beta="b"), "x.csv")
    assert info.value.line == line and needle in str(info.value)


@pytest.mark.parametrize("row, rule, needle", [
    ("0.001,nan,0.05,0.1", "non_finite", "column 'F' = nan"),
    ("0.001,-0.2,0.05,0.1", "negative_force", "force = -0.2"),
    ("0.001,0.5,0.05,0.6", "beta_range", "beta = 0.6"),
    ("0.001,0.5,0.05,0.0", "beta_range", "beta = 0.0"),
])
def test_csv_bad_values_reject_or_clamp(row, rule, needle):
    text = "t,F,v,b\n0,0.5,0.05,0.1\n" + row + "\n0.002,0.5,0.05,0.1\n"
    mapping = CsvMapping(time="t", force="F", bow_speed="v", beta="b")
    loose = BadInputPolicy(max_force_slew=1e6, max_beta_slew=1e6)
    with pytest.raises(DataFileError) as info:
        parse_player_csv(text, mapping, "x.csv", smoothing_s=0.0,
                         policy=BadInputPolicy("reject", 1e6, 1e6, 1e6))
    assert info.value.line == 3 and needle in str(info.value)
    t = parse_player_csv(text, mapping, "x.csv", smoothing_s=0.0, policy=loose)
    assert t.violations == {rule: 1}
    assert np.all(t.force >= 0) and np.all((t.beta > 0) & (t.beta < 0.5))
    assert np.all(np.isfinite(t.force))


def test_player_data_yaml(tmp_path):
    (tmp_path / "p.csv").write_text(CSV)
    (tmp_path / "g.yaml").write_text(textwrap.dedent("""\
        player_data:
          file: p.csv
          columns: {time: time_ms, force: force_gf, bow_position: pos_cm,
                    bow_bridge_distance: dist_mm}
          units: {time: ms, force: gf, bow_position: cm, bow_bridge_distance: mm}
          smoothing_s: 0.0
        """))
    t = load_gesture(tmp_path / "g.yaml", control_rate=R)
    np.testing.assert_allclose(t.velocity, 0.05)
    (tmp_path / "h.yaml").write_text("player_data:\n  file: p.csv\n  columns: {time: time_ms, "
                                     "force: force_gf, bow_speed: x, bow_position: pos_cm, "
                                     "beta: b}\n")
    with pytest.raises(DataFileError, match="exactly one of bow_speed, bow_position") as info:
        load_gesture(tmp_path / "h.yaml")
    assert info.value.line == 2
    (tmp_path / "u.yaml").write_text("player_data:\n  file: p.csv\n  columns: {time: time_ms, "
                                     "force: force_gf, bow_position: pos_cm, beta: b}\n"
                                     "  units: {force: kg}\n")
    with pytest.raises(DataFileError, match="'kg' is not one of N, mN, gf"):
        load_gesture(tmp_path / "u.yaml")


# --- live stream sanitizer -------------------------------------------------------------------

def test_sanitizer_clamp_repairs_and_counts():
    s = ControlSanitizer(BadInputPolicy(max_force_slew=100.0, max_beta_slew=1e3))
    ok = s.apply([0.5, 0.5], [0.05, 0.05], [0.1, 0.1], R)
    assert ok.accepted and ok.violations == [] and ok.log_message is None
    bad = s.apply([math.nan, -1.0, 0.5], [0.05, math.inf, 0.05], [0.1, 0.7, 0.0], R)
    assert bad.accepted
    np.testing.assert_allclose(bad.force, [0.5, 0.4, 0.5])  # NaN held, -1 -> 0 then slew-limited
    np.testing.assert_allclose(bad.velocity, 0.05)
    assert bad.beta[1] == 0.495 and bad.beta[2] == 0.005
    assert s.counts == {"non_finite": 2, "negative_force": 1, "beta_range": 2, "slew": 1}
    assert "clamped" in bad.log_message and "breaks rule" in bad.log_message
    again = s.apply([math.nan], [0.05], [0.1], R)
    assert again.log_message is None  # once per burst
    end = s.apply([0.5], [0.05], [0.1], R)
    assert end.accepted and "burst ended after 2 blocks" in end.log_message
    assert s.clamped_blocks == 2 and s.rejected_blocks == 0


def test_sanitizer_reject_keeps_last_good_reference():
    s = ControlSanitizer(BadInputPolicy(mode="reject", max_force_slew=100.0))
    assert s.apply([0.5], [0.05], [0.1], R).accepted
    r = s.apply([0.9], [0.05], [0.1], R)  # 0.4 N in 1 ms > 100 N/s
    assert not r.accepted and r.violations[0].rule == "slew" and "rejected" in r.log_message
    assert s.apply([0.55], [0.05], [0.1], R).accepted  # still compared with 0.5
    assert s.rejected_blocks == 1 and s.counts["slew"] == 1


def test_control_buffer_interpolates_holds_and_overrides():
    b = ControlBuffer((0.1, 0.0, 0.2))
    np.testing.assert_array_equal(b.sample(np.array([0.0, 1.0]))[0], [0.1, 0.1])
    b.insert(0.0, 100.0, [0.0, 1.0, 2.0], [0.05] * 3, [0.1] * 3)
    f, v, beta = b.sample(np.array([-1.0, 0.005, 0.015, 0.5]))
    np.testing.assert_allclose(f, [0.0, 0.5, 1.5, 2.0])
    b.insert(0.01, 100.0, [5.0], [0.05], [0.1])  # live override from t = 10 ms on
    np.testing.assert_allclose(b.sample(np.array([0.005, 0.02]))[0], [2.5, 5.0])
    assert b.last_time == pytest.approx(0.01)
    b.prune(0.0101)
    assert len(b) == 1 and b.sample(np.array([0.0]))[0][0] == 5.0
