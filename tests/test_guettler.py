"""Attacks from rest and the transient classification (issue 18, docs/guettler.md).

Constructed contact-state sequences check each criterion of `classify_transient`; simulated
attacks check the rest start (every feature's state at rest), the attack gesture, and the
two sides of Guettler's wedge (prolonged periods at high force and low acceleration,
multiple slipping at low force and high acceleration).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from bowsim_core.analysis.guettler import (
    ATTACK_TOL,
    KINDS,
    N_HELMHOLTZ,
    classify_transient,
    measure_attack,
    slip_episodes,
)
from bowsim_core.analysis.schelleng import preset_params
from bowsim_core.errors import DataFileError, ParameterError
from bowsim_core.gesture.script import attack_speed, parse_gesture
from bowsim_core.model.params import ModelParams
from bowsim_core.model.simulator import Simulator, simulate
from bowsim_core.model.states import SLIP_BACKWARD, STICK

FS, F0, FC, BETA = 88200.0, 146.8, 13230.0, 0.1
N0 = FS / F0  # 600.8 samples


def states(periods: list[tuple[float, ...]], start: int = 300, tail: float = 0.5) -> np.ndarray:
    """A contact-state sequence: stick until ``start``, then per period (length in N0, then the
    slips inside it as (offset, length) pairs in N0), then ``tail`` N0 of stick."""
    out = [np.full(start, STICK, np.uint8)]
    for length, *slips in periods:
        p = np.full(int(round(length * N0)), STICK, np.uint8)
        for off, dur in zip(slips[::2], slips[1::2], strict=True):
            p[int(round(off * N0)):int(round((off + dur) * N0))] = SLIP_BACKWARD
        out.append(p)
    out.append(np.full(int(round(tail * N0)), STICK, np.uint8))
    return np.concatenate(out)


HELMHOLTZ = (1.0, 0.0, BETA)
PROLONGED = (1.5, 0.0, BETA)
DOUBLE = (1.0, 0.0, BETA, 0.45, 0.05)  # a second, short slip within the period


def classify(s, **kw):
    return classify_transient(s, FS, F0, BETA, FC, **kw)


def test_helmholtz_from_the_first_slip_is_perfect():
    tr = classify(states([HELMHOLTZ] * 8, start=300))
    assert tr.reached and tr.perfect and tr.periods == 0 and tr.kind == "none"
    assert tr.time_s == pytest.approx(300 / FS) and tr.first_slip_s == tr.time_s
    assert tr.n_slips == 8


@pytest.mark.parametrize(("head", "kind", "periods"), [
    ([PROLONGED] * 3, "prolonged", 3),
    ([DOUBLE] * 2, "multiple_slip", 4),  # two slip-onset intervals per nominal period
    ([PROLONGED, DOUBLE], "both", 3),
    ([(1.0, 0.0, 0.02)], "aperiodic", 1),  # the right period, a slip of 0.2 beta
    ([(3.0, 0.0, 2.9)], "multiple_slip", 1),  # slipping for 3 periods is not a long stick
])
def test_pre_helmholtz_kinds(head, kind, periods):
    s = states(head + [HELMHOLTZ] * 6)
    tr = classify(s)
    assert tr.reached and not tr.perfect and tr.kind == kind and tr.periods == periods
    starts, _ = slip_episodes(s)
    assert tr.time_s == pytest.approx(starts[periods] / FS)


def test_fewer_than_n_helmholtz_periods_is_not_reached():
    s = states([PROLONGED] + [HELMHOLTZ] * (N_HELMHOLTZ - 1) + [PROLONGED] * 2)
    tr = classify(s)
    assert not tr.reached and math.isnan(tr.time_s) and tr.periods == -1
    assert tr.kind == "prolonged"
    assert classify(s, n_helmholtz=N_HELMHOLTZ - 1).reached


def test_a_string_that_never_slips_and_the_merge_rule():
    assert classify(np.zeros(20000, np.uint8)).kind == "no_slip"
    s = states([HELMHOLTZ] * 12)
    one_gap = s.copy()
    first = int(np.flatnonzero(s != STICK)[0])
    one_gap[first + 20] = STICK  # a 1-sample stick inside the first slip (§14 step 2: merged)
    assert classify(one_gap) == classify(s)
    s[:first + 2000] = STICK  # slips before the bow starts are ignored
    late = classify(s, bow_start=(first + 2000) / FS)
    assert late.reached and late.periods == 0


def test_min_slip_drops_short_slips():
    s = states([HELMHOLTZ] * 8)
    starts, _ = slip_episodes(s)
    s[starts[1] - 200:starts[1] - 195] = SLIP_BACKWARD  # a 5-sample slip in the second stick
    assert classify(s).periods == 2 and classify(s).kind == "multiple_slip"
    assert classify(s, min_slip=6) == classify(states([HELMHOLTZ] * 8))


@pytest.mark.parametrize(("kw", "field"), [({"beta": 0.6}, "beta"), ({"fs": -1.0}, "fs"),
                                           ({"bow_start": -1.0}, "bow_start")])
def test_bad_values_name_the_argument(kw, field):
    args = {"fs": FS, "f0": F0, "beta": BETA, "f_c": FC} | kw
    with pytest.raises(ParameterError, match=f"^{field} = "):
        classify_transient(np.zeros(10, np.uint8), **args)


# --- the rest start and the attack gesture ----------------------------------------------------
def test_attack_segment_and_initial_in_a_gesture_script():
    track = parse_gesture("start: {force: 0.2, velocity: 0.0, beta: 0.1}\ninitial: rest\n"
                          "segments:\n  - attack: {duration: 0.1, acceleration: 2.0, "
                          "velocity: 0.1, force: 0.4}\n", "a.yaml", control_rate=1000.0)
    assert track.initial == "rest" and len(track) == 100
    t = np.arange(100) / 1000.0
    np.testing.assert_array_equal(track.velocity, np.minimum(2.0 * t, 0.1))
    assert np.all(track.force == 0.4) and np.all(track.beta == 0.1)
    assert track.velocity[0] == 0.0 and track.velocity[-1] == 0.1
    np.testing.assert_array_equal(attack_speed(t, 2.0, -0.1), -track.velocity)


def _controls(script: str, r: float = 1000.0):
    track = parse_gesture("start: {force: 0.5, velocity: 0.0, beta: 0.1}\nsegments:\n"
                          + script, "a.yaml", control_rate=r)
    return np.arange(len(track)) / r, track.velocity, track.force, track.beta


@pytest.mark.parametrize(("a", "v", "r"), [(2.0, 0.1, 1000.0), (0.37, -0.2, 1000.0),
                                           (5.9, 0.1, 250.0)])
def test_an_attack_is_measured_from_its_controls(a, v, r):
    """The (a, F) point of an attack segment after a hold at rest, from the control samples
    alone: exact a, v_final, F and β; undecided until the ramp's end is seen."""
    t, vel, F, b = _controls(f"  - hold: {{duration: 0.05}}\n  - attack: {{duration: 1, "
                             f"acceleration: {a}, velocity: {v}, force: 0.8, beta: 0.07}}\n", r)
    start = round(0.05 * r)
    got, why = measure_attack(t, vel, F, b)
    assert why == "" and got is not None
    assert got.a == pytest.approx(a, rel=1e-12) and got.v_final == v
    assert (got.F, got.beta, got.start_s) == (0.8, 0.07, t[start])
    ramp_end = start + math.ceil(abs(v) / a * r - 1e-9)
    assert got.ramp_end_s == t[ramp_end]
    assert measure_attack(t[:ramp_end + 1], vel[:ramp_end + 1], F[:ramp_end + 1],
                          b[:ramp_end + 1]) == (None, "")  # the held speed not seen yet
    assert measure_attack(t[:ramp_end + 2], vel[:ramp_end + 2], F[:ramp_end + 2],
                          b[:ramp_end + 2])[0] == got
    assert measure_attack(t[:start], vel[:start], F[:start], b[:start]) == (None, "")


@pytest.mark.parametrize(("script", "why"), [
    ("  - hold: {duration: 0.01}\n  - constant: {duration: 0.2, velocity: 0.1}\n",
     "the bow reaches 0.1 m/s within one control sample"),
    ("  - attack: {duration: 0.2, acceleration: 1, velocity: 0.1}\n"
     "  - constant: {duration: 0.1, velocity: 0.2}\n", None),  # an attack, then anything
    ("  - ramp: {duration: 0.1, velocity: [0.0, 0.1], force: [0.5, 0.6]}\n"
     "  - hold: {duration: 0.1}\n", "the force changes by 16.7 % during the ramp"),
    ("  - ramp: {duration: 0.05, velocity: [0.0, 0.05]}\n"
     "  - ramp: {duration: 0.05, velocity: [0.06, 0.2]}\n  - hold: {duration: 0.1}\n",
     "the bow speed differs from a·t by"),
    ("  - attack: {duration: 0.2, acceleration: 1, velocity: 0.1, force: 0}\n",
     "the bow force is 0 during the ramp"),
])
def test_gestures_that_are_not_attacks_say_why(script, why):
    got, reason = measure_attack(*_controls(script))
    if why is None:
        assert reason == "" and got.a == pytest.approx(1.0) and got.v_final == 0.1
    else:
        assert got is None and reason.startswith(why), reason
    assert measure_attack(*_controls("  - constant: {duration: 0.1, velocity: 0.1}\n")) == (
        None, "the bow moves at the first control sample (v_b = 0.1 m/s)")
    assert ATTACK_TOL == 0.05


@pytest.mark.parametrize(("text", "message"), [
    ("initial: still\n", "bad.yaml:2: gesture.initial = 'still' is not one of sawtooth, rest"),
    ("segments:\n  - attack: {duration: 0.01, acceleration: 1.0, velocity: 0.1}\n",
     "bad.yaml:3: segments[0].attack.duration = 0.01 s is shorter than the ramp "
     "velocity/acceleration = 0.1 s"),
    ("segments:\n  - attack: {duration: 1, acceleration: 0, velocity: 0.1}\n",
     "bad.yaml:3: segments[0].attack.acceleration = 0 is outside the allowed range (0, inf) "
     "m/s^2"),
])
def test_bad_attack_scripts_name_the_line(text, message):
    body = "start: {force: 0.2, velocity: 0.0, beta: 0.1}\n" + text
    if "segments" not in text:
        body += "segments:\n  - hold: {duration: 0.1}\n"
    with pytest.raises(DataFileError) as info:
        parse_gesture(body, "bad.yaml", control_rate=1000.0)
    assert str(info.value) == message


def test_unknown_initial_condition_is_refused():
    with pytest.raises(ParameterError, match="^initial = 'still' is not one of sawtooth, rest$"):
        Simulator(ModelParams(), 0.1, initial="still")


def test_rest_start_is_at_rest_for_every_feature():
    """String, torsion, body, hair and stick at rest: with the bow still on the string
    nothing moves (M5: modal_2d body, dual polarisation, both hair lines, stick modes)."""
    blk = simulate(preset_params("M5"), 0.02, v_b=0.0, F=0.5, beta=0.1, initial="rest").internal
    for name in ("bow_point_velocity", "bridge_force_x", "bridge_force_y", "friction_force",
                 "contact_velocity", "fluctuating_force", "torsion_velocity"):
        assert not np.any(getattr(blk, name)), name
    assert np.all(blk.state == STICK)
    saw = simulate(preset_params("M5"), 0.02, v_b=0.05, F=0.0, beta=0.1).internal
    assert np.any(saw.bridge_force_x)  # the sawtooth (of v_b = 0.05 m/s) rings


def _attack(a: float, F: float, T: float = 0.25, preset: str = "M1"):
    p = preset_params(preset)
    fs = p.numerics.fs
    t = np.arange(int(round(T * fs))) / fs
    blk = simulate(p, T, v_b=attack_speed(t, a, 0.05), F=F, beta=BETA, initial="rest").internal
    return classify_transient(blk.state, fs, p.string.f0, BETA, p.numerics.f_c), blk


def test_attacks_from_rest_show_both_sides_of_the_wedge():
    """Guettler (2002): too much force for the acceleration gives prolonged periods first, too
    little gives multiple slipping; the first slip waits until the static friction μ_s F is
    reached, so it comes later at a higher force and sooner at a higher acceleration."""
    high, blk = _attack(0.5, 1.5)
    assert blk.bow_point_velocity[0] == 0.0 and blk.state[0] == STICK
    assert high.kind in ("prolonged", "both") and high.marks[0] == "P"
    low, _ = _attack(6.0, 0.05)
    assert low.kind in ("multiple_slip", "both") and low.marks[0] == "M"
    first = {(a, F): _attack(a, F, 0.08)[0].first_slip_s for a in (0.5, 6.0) for F in (0.1, 0.6)}
    assert first[0.5, 0.1] < first[0.5, 0.6] and first[6.0, 0.1] < first[6.0, 0.6]
    assert first[6.0, 0.1] < first[0.5, 0.1] and first[6.0, 0.6] < first[0.5, 0.6]


def test_rest_start_is_deterministic_and_differs_from_the_sawtooth():
    p = dataclasses.replace(ModelParams(), features=preset_params("M1").features)
    a = simulate(p, 0.01, v_b=0.05, F=0.3, beta=0.1, initial="rest").internal
    b = simulate(p, 0.01, v_b=0.05, F=0.3, beta=0.1, initial="rest").internal
    c = simulate(p, 0.01, v_b=0.05, F=0.3, beta=0.1).internal
    np.testing.assert_array_equal(a.bridge_force_x, b.bridge_force_x)
    assert not np.array_equal(a.bridge_force_x, c.bridge_force_x)


# --- bowsim guettler ---------------------------------------------------------------------------
GRID = ["guettler", "--preset", "M1", "--n-a", "3", "--a-range", "2", "6", "--n-force", "3",
        "--force-range", "0.1", "1", "--duration", "0.15", "--workers", "1", "--no-progress"]
"""A 3 x 3 diagram (rigid body, 0.15 s runs) run in this process."""


def test_guettler_cli_writes_table_figure_and_summary(tmp_path, capsys):
    from bowsim_core.analysis.guettler_map import load_diagram
    from bowsim_core.cli import main as bowsim

    out = tmp_path / "d"
    assert bowsim(GRID + ["--out", str(out)]) == 0
    d = load_diagram(out)
    assert d.complete and len(d.rows) == 9
    for name in ("diagram.csv", "metadata.json", "guettler.png", "guettler.svg",
                 "summary.json", "summary.md"):
        assert (out / name).is_file(), name
    assert {r["kind"] for r in d.rows} <= set(KINDS)
    assert all(r["perfect"] == (r["periods"] == 0) for r in d.rows)
    assert bowsim(GRID + ["--out", str(out)]) == 2  # holds a sweep: refused, one line
    assert "already holds a sweep; continue it with: " in capsys.readouterr().err
    assert bowsim(["guettler", "--compare", str(out), str(out), "--out", str(tmp_path)]) == 0
    assert (tmp_path / "compare_d.png").is_file()
    assert "cells whose 'perfect' differs: 0" in capsys.readouterr().out


@pytest.mark.parametrize(("extra", "line"), [
    (["--beta", "0.7"], "bowsim guettler: error: --beta = 0.7 is outside the allowed range "
                        "(0, 0.5)"),
    (["--v-final", "0"], "bowsim guettler: error: --v-final = 0 is outside the allowed range "
                         "(0, inf) m/s"),
])
def test_guettler_cli_bad_values_are_one_line(extra, line, tmp_path, capsys):
    from bowsim_core.cli import main as bowsim

    assert bowsim(GRID + ["--out", str(tmp_path / "x")] + extra) == 2
    err = capsys.readouterr().err
    assert err == line + "\n"


def test_wedge_edges_of_a_constructed_diagram():
    """Perfect cells between F = 0.1 a and F = 0.3 a: the fitted edges are those lines."""
    from bowsim_core.analysis.guettler_map import GuettlerDiagram, fit_edge

    accels, forces = np.geomspace(0.5, 5.0, 12), np.geomspace(0.02, 2.0, 60)
    rows = []
    for i, a in enumerate(accels):
        for j, F in enumerate(forces):
            perfect = 0.1 * a <= F <= 0.3 * a
            kind = "none" if perfect else "prolonged" if F > 0.3 * a else "multiple_slip"
            rows.append({"i": i, "j": j, "perfect": int(perfect),
                         "kind_code": KINDS.index(kind)})
    d = GuettlerDiagram(accels, forces, rows, {})
    w = d.wedge()
    assert w["lower"].k == pytest.approx(0.1, rel=0.05) and w["lower"].n == 12
    assert w["upper"].k == pytest.approx(0.3, rel=0.05)
    assert w["lower"].power == pytest.approx(1.0, abs=0.05)
    assert d.prolonged_edge().k == pytest.approx(0.3, rel=0.1)
    line = fit_edge(accels, 0.2 * accels + 0.05)
    assert line.k_free == pytest.approx(0.2) and line.c == pytest.approx(0.05)
    assert fit_edge(np.array([]), np.array([])).n == 0
