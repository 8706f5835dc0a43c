"""An attack on the Guettler plane (bowsim_core.views.plane.GuettlerPlaneLogger, issue 18 item 4):
a run from rest whose gesture plays an attack gets a point per classifier label at its
measured (a, F), in the label's colour, over the closest shipped (or a given) Guettler
diagram, the same in ``bowsim rrd`` and in the bridge path whatever order the configuration
and the controls come in; a run that is not an attack says why and draws nothing."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("rclpy")
import rerun as rr  # noqa: E402
from mcap_fixtures import graph_messages, write_run  # noqa: E402

from bowsim_core.analysis import guettler_map  # noqa: E402
from bowsim_core.analysis.schelleng import preset_params  # noqa: E402
from bowsim_core.gesture.script import attack_speed  # noqa: E402
from bowsim_core.io.mcap_io import RunReader  # noqa: E402
from bowsim_core.views import plane, viz  # noqa: E402

N_BLOCKS, A, V_FINAL, FORCE, BETA = 30, 2.0, 0.05, 0.5, 0.1  # the fixture's F and β
VELOCITY = attack_speed(np.arange(10 * N_BLOCKS) / 1000.0, A, V_FINAL)  # 1 kHz controls


def _packed(regime: str, alpha: int = 0xFF) -> int:
    r, g, b = plane.regime_rgb(regime)
    return (r << 24) | (g << 16) | (b << 8) | alpha


@pytest.fixture(scope="module")
def attack_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("guettler_plane")
    write_run(d / "run.mcap", n_blocks=N_BLOCKS, velocity=VELOCITY, initial="rest")
    return d, viz.mcap_to_rrd(d / "run.mcap", d / "run.rrd")


def _labels(run_path):
    with RunReader(run_path) as r:
        tab = r.table("/classifier/regime")
    return tab["window_end_sample"], np.array([_packed(str(n)) for n in tab["regime_name"]])


def _points(rrd):
    pts = viz.read_rrd(rrd)[1][plane.ATTACK_ENTITY]
    order = np.argsort(pts.timelines["sample"], kind="stable")
    return pts.timelines["sample"][order], pts.positions[order], pts.colors[order]


def test_attack_points_at_the_measured_a_and_F(attack_run):
    d, rep = attack_run
    end, colors = _labels(d / "run.mcap")
    sample, xy, got_colors = _points(d / "run.rrd")
    np.testing.assert_array_equal(sample, end)
    np.testing.assert_array_equal(xy, np.tile(plane.plane_xy([A], [FORCE]).astype(np.float32),
                                              (end.size, 1)))
    np.testing.assert_array_equal(got_colors, colors)
    assert rep.attack_points == end.size == 20 and len(set(colors)) == 2
    assert rep.attack == (
        f"attack: a = 2 m/s^2, F = 0.5 N, beta = 0.1, v_final = {V_FINAL:g} m/s; diagram: "
        "shipped M2_b0.1 (modal_1d body); matches the run's feature set; cells at beta = 0.1, "
        "v_final = 0.1 m/s")
    static = viz.read_rrd_static(d / "run.rrd")
    ring = static[plane.ATTACK_CELL_ENTITY]["Points2D:positions"][0]
    np.testing.assert_array_equal(np.array(ring, np.float32),
                                  plane.plane_xy([A], [FORCE]).astype(np.float32))


def test_background_is_the_shipped_diagram_coloured_by_transient(attack_run):
    d, _ = attack_run
    diagram = plane.load_shipped_diagram(plane.SHIPPED_GUETTLER / "M2_b0.1.csv")
    cells = viz.read_rrd_static(d / "run.rrd")[plane.G_MAP_ENTITY]
    np.testing.assert_array_equal(
        np.array(cells["Points2D:positions"][0], np.float32),
        plane.plane_xy([r["a"] for r in diagram.rows],
                       [r["F"] for r in diagram.rows]).astype(np.float32))
    colors = cells["Points2D:colors"][0]
    grey = (*plane._UNKNOWN_RGB, plane.G_MAP_ALPHA)
    packed_grey = (grey[0] << 24) | (grey[1] << 16) | (grey[2] << 8) | grey[3]
    assert colors.count(packed_grey) == sum(not r["reached"] for r in diagram.rows) > 0
    assert len(colors) == 400 and len(set(colors)) > 20  # transient lengths as a colour scale
    r = next(r for r in diagram.rows if r["reached"] and not r["perfect"])
    assert plane._cell_label(r) == f"{1e3 * r['time_s']:.0f} ms, {r['kind']}"


@pytest.mark.parametrize("config_last", [False, True])
def test_bridge_path_draws_the_same_points_in_either_order(attack_run, tmp_path, config_last):
    """Live, /sim/config may come after the first controls (another topic): the labels wait
    for the attack to be known, and the points are those of the conversion."""
    d, rep = attack_run
    from bowsim_nodes.qos import TOPICS
    from rclpy.serialization import serialize_message

    from bowsim_core.io.mcap_io import CdrDecoder

    sent = [(t, m) for t, m in graph_messages(N_BLOCKS, velocity=VELOCITY, initial="rest")
            if t in TOPICS and t != "/clock"]
    if config_last:
        config = [x for x in sent if x[0] == "/sim/config"]
        sent = [x for x in sent if x[0] != "/sim/config"]
        k = next(i for i, x in enumerate(sent) if x[0] == "/classifier/regime")
        sent = sent[:k + 1] + config + sent[k + 1:]  # after the first label
    rec = rr.RecordingStream(viz.APPLICATION_ID, recording_id="live")
    rec.save(tmp_path / "live.rrd", default_blueprint=viz.blueprint())
    log = viz.RunLogger(rec)
    for topic, msg in sent:
        log.log_message(topic, CdrDecoder(TOPICS[topic][0]).decode(serialize_message(msg)))
    log.finish()
    rec.flush()
    rec.disconnect()
    for a, b in zip(_points(tmp_path / "live.rrd"), _points(d / "run.rrd"), strict=True):
        np.testing.assert_array_equal(a, b)
    assert log.guettler.text == rep.attack


def test_a_run_from_the_sawtooth_or_without_an_attack_says_why(tmp_path):
    write_run(tmp_path / "saw.mcap", n_blocks=20)  # initial_condition unrecorded
    rep = viz.mcap_to_rrd(tmp_path / "saw.mcap", tmp_path / "saw.rrd")
    assert rep.attack_points == 0 and rep.attack.startswith(
        "not an attack: the run starts from an unrecorded state, not from rest; diagram: "
        "shipped M2_b0.1")
    assert plane.ATTACK_ENTITY not in viz.read_rrd(tmp_path / "saw.rrd")[1]
    write_run(tmp_path / "const.mcap", n_blocks=20, initial="rest")  # the bow moves at once
    rep = viz.mcap_to_rrd(tmp_path / "const.mcap", tmp_path / "const.rrd")
    assert rep.attack_points == 0 and rep.attack.startswith(
        "not an attack: the bow moves at the first control sample (v_b = 0.05 m/s)")
    short = attack_speed(np.arange(200) / 1000.0, 0.2, 0.1)  # the ramp lasts 0.5 s
    write_run(tmp_path / "short.mcap", n_blocks=20, velocity=short, initial="rest")
    rep = viz.mcap_to_rrd(tmp_path / "short.mcap", tmp_path / "short.rrd")
    assert rep.attack_points == 0 and rep.attack.startswith(
        "not an attack: the gesture ends before its ramp does")


def test_closest_shipped_diagram():
    root = plane.SHIPPED_GUETTLER
    m2, m4 = preset_params("M2").features, preset_params("M4").features
    assert plane.closest_diagram(m2, 0.05) == (root / "M2_b0.05.csv", "M2", [])
    assert plane.closest_diagram(m2, 0.08) == (root / "M2_b0.1.csv", "M2", [])
    assert plane.closest_diagram(m4, 0.05) == (root / "M4_b0.1.csv", "M4", [])
    assert plane.closest_diagram(m2, None, root / "none") is None


def _write_diagram(out):
    """A two-cell ``bowsim guettler`` directory: a perfect attack and one not reached."""
    out.mkdir()
    (out / "metadata.json").write_text(json.dumps(
        {"config": {"accels": [1.0, 2.0], "forces": [0.5], "beta": 0.07, "v_final": 0.2}}))
    rows = [{"i": i, "j": 0, "a": a, "F": 0.5, "reached": 1 - i, "time_s": 0.01 if i == 0
             else float("nan"), "periods": 0 if i == 0 else -1,
             "kind": "none" if i == 0 else "multiple_slip", "kind_code": 0 if i == 0 else 2,
             "perfect": 1 - i, "n_slips": 9, "first_slip_s": 0.01, "regime": "helmholtz",
             "code": 0} for i, a in enumerate((1.0, 2.0))]
    guettler_map.TABLE.write(out / "diagram.csv", rows)


def test_rrd_cli_guettler_option(attack_run, tmp_path, capsys):
    from bowsim_core.cli import main

    d, _ = attack_run
    _write_diagram(tmp_path / "diagram")
    assert main(["rrd", str(d / "run.mcap"), "-o", str(tmp_path / "g.rrd"), "--guettler",
                 str(tmp_path / "diagram")]) == 0
    assert ("Guettler plane: 20 labels at the attack's point; attack: a = 2 m/s^2, F = 0.5 N, "
            f"beta = 0.1, v_final = 0.05 m/s; diagram: {tmp_path / 'diagram'} (given); cells at "
            "beta = 0.07, v_final = 0.2 m/s") in capsys.readouterr().out
    cells = viz.read_rrd_static(tmp_path / "g.rrd")[plane.G_MAP_ENTITY]
    white = (255 << 24) | (255 << 16) | (255 << 8) | plane.G_MAP_ALPHA
    assert cells["Points2D:colors"][0][0] == white and len(cells["Points2D:colors"][0]) == 2
    assert main(["rrd", str(d / "run.mcap"), "-o", str(tmp_path / "g.rrd"), "--guettler",
                 str(tmp_path)]) == 1
    assert capsys.readouterr().err == (f"bowsim rrd: error: {tmp_path / 'metadata.json'}: "
                                       "missing (not a Guettler diagram directory)\n")


@pytest.mark.ros
def test_live_bridge_node_draws_the_attack(attack_run, tmp_path):
    """The rerun_bridge node, fed the run's messages over ROS, draws the conversion's points."""
    from bowsim_nodes.qos import TOPICS
    from mcap_fixtures import bridge_rrd

    d, rep = attack_run
    node = bridge_rrd(tmp_path / "bridge.rrd", [
        (t, m) for t, m in graph_messages(N_BLOCKS, velocity=VELOCITY, initial="rest")
        if t in TOPICS])
    for a, b in zip(_points(tmp_path / "bridge.rrd"), _points(d / "run.rrd"), strict=True):
        np.testing.assert_array_equal(a, b)
    assert node.logger.guettler.text == rep.attack
