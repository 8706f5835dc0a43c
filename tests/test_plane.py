"""The gesture on the Schelleng plane (bowsim_core.views.plane): read back from the .rrd, each label
is a point at the (β, F_nom) of the window it classifies, in the label's colour, the same in
the conversion and in the bridge path; the background cells sit on the map's grid in their
labels' colours (discs), from a given ``bowsim schelleng`` directory or the closest shipped map."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

pytest.importorskip("rclpy")
import rerun as rr  # noqa: E402
from mcap_fixtures import BLOCK, write_run  # noqa: E402

from bowsim_core.analysis.schelleng import SchellengMap, load_map, preset_params  # noqa: E402
from bowsim_core.io.mcap_io import RunReader  # noqa: E402
from bowsim_core.model.params import ModelParams  # noqa: E402
from bowsim_core.model.states import REGIMES  # noqa: E402
from bowsim_core.views import plane, viz  # noqa: E402

N_BLOCKS = 30
BETAS = np.where(np.arange(N_BLOCKS) < 18, 0.1, 0.05)  # the bow moves at block 18
FORCE = 0.5  # the fixture's F_nom [N]


def _packed(regime: str, alpha: int = 0xFF) -> int:
    r, g, b = plane.regime_rgb(regime)
    return (r << 24) | (g << 16) | (b << 8) | alpha


def _write_map(out, betas, forces, labels):
    """A ``bowsim schelleng`` directory with ``labels[i][j]`` at (betas[i], forces[j])."""
    out.mkdir()
    (out / "metadata.json").write_text(json.dumps(
        {"config": {"betas": list(betas), "forces": list(forces), "v_b": 0.05}}))
    rows = [{"i": i, "j": j, "beta": b, "F": f, "regime": labels[i][j],
             "code": REGIMES.index(labels[i][j]), "q": 1.0, "k": 1.0, "d": 0.1, "rho": 1.0,
             "m": 0, "confidence": 1.0, "F_eff_max": f, "F_eff_min": f, "V_bEff_min": 0.0,
             "V_bEff_max": 0.05, "F_br_max": 1.0}
            for i, b in enumerate(betas) for j, f in enumerate(forces)]
    SchellengMap.from_rows(betas, forces, rows, {}).write_csv(out / "map.csv")
    return rows


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("plane")
    write_run(d / "run.mcap", n_blocks=N_BLOCKS, beta=BETAS)
    rows = _write_map(d / "map", [0.05, 0.1], [0.2, 0.5, 1.0],
                      [["multiple_slip", "helmholtz", "aperiodic"],
                       ["helmholtz", "helmholtz", "raman_higher"]])
    rep = viz.mcap_to_rrd(d / "run.mcap", d / "run.rrd", schelleng=d / "map")
    return d, rows, rep


def _expected_points(run_path):
    """Per label: (log10 β, −log10 F) of the block its window ends with, and its colour."""
    with RunReader(run_path) as r:
        tab = r.table("/classifier/regime")
    last_block = tab["window_end_sample"] // BLOCK - 1
    xy = np.column_stack([np.log10(BETAS[last_block]), np.full(last_block.size,
                                                               -np.log10(FORCE))])
    return tab["window_end_sample"], xy, np.array([_packed(str(n)) for n in tab["regime_name"]])


def test_gesture_points_on_the_plane(run):
    d, _, rep = run
    end, xy, colors = _expected_points(d / "run.mcap")
    _, ents = viz.read_rrd(d / "run.rrd")
    pts = ents[plane.GESTURE_ENTITY]
    order = np.argsort(pts.timelines["sample"], kind="stable")
    np.testing.assert_array_equal(pts.timelines["sample"][order], end)
    np.testing.assert_array_equal(pts.positions[order], xy.astype(np.float32))  # Rerun's f32
    np.testing.assert_array_equal(pts.colors[order], colors)
    assert rep.plane_points == end.size == 20
    assert len(set(colors)) == 2 and len(set(xy[:, 0])) == 2  # two labels, two bow positions


def test_background_cells_from_a_given_map(run):
    d, rows, rep = run
    assert rep.background.startswith(f"map: {d / 'map'} (given)")
    cells = viz.read_rrd_static(d / "run.rrd")[plane.MAP_ENTITY]
    np.testing.assert_array_equal(np.array(cells["Points2D:positions"][0], np.float32),
                                  plane.plane_xy([r["beta"] for r in rows],
                                                 [r["F"] for r in rows]).astype(np.float32))
    # discs touch along β (the finer log step: 0.05 -> 0.1 is log10 2, forces 2.5 and 2)
    np.testing.assert_array_equal(cells["Points2D:radii"][0], [np.float32(0.5 * np.log10(2))])
    assert cells["Points2D:colors"][0] == [_packed(r["regime"], plane.MAP_ALPHA) for r in rows]

def test_bridge_path_draws_the_same_points(run, tmp_path):
    """Messages one at a time in publication order (labels after their blocks, as live)."""
    d, _, _ = run
    rec = rr.RecordingStream(viz.APPLICATION_ID, recording_id="live")
    rec.save(tmp_path / "live.rrd", default_blueprint=viz.blueprint())
    log = viz.RunLogger(rec, schelleng=d / "map")
    from bowsim_nodes.qos import TOPICS
    from mcap_fixtures import graph_messages
    from rclpy.serialization import serialize_message

    from bowsim_core.io.mcap_io import CdrDecoder
    for topic, msg in graph_messages(N_BLOCKS, beta=BETAS):
        if topic in TOPICS and topic != "/clock":
            log.log_message(topic, CdrDecoder(TOPICS[topic][0]).decode(serialize_message(msg)))
    log.finish()
    rec.flush()
    rec.disconnect()
    _, live = viz.read_rrd(tmp_path / "live.rrd")
    _, ref = viz.read_rrd(d / "run.rrd")
    a, b = live[plane.GESTURE_ENTITY], ref[plane.GESTURE_ENTITY]
    oa, ob = (np.argsort(x.timelines["sample"], kind="stable") for x in (a, b))
    np.testing.assert_array_equal(a.positions[oa], b.positions[ob])
    np.testing.assert_array_equal(a.colors[oa], b.colors[ob])
    assert log.plane.background == viz.mcap_to_rrd(d / "run.mcap", tmp_path / "x.rrd",
                                                   schelleng=d / "map").background


def test_closest_shipped_map(tmp_path):
    for name in ("M1", "M4"):
        _write_map(tmp_path / name, [0.1], [0.5], [["helmholtz"]])
    assert plane.closest_shipped(preset_params("M4").features, tmp_path) == ("M4", [])
    assert plane.closest_shipped(preset_params("M5").features, tmp_path) == (
        "M4", ["body", "dual_polarization", "stick_modes"])
    rigid = dataclasses.replace(ModelParams().features, body="rigid", torsion=False)
    assert plane.closest_shipped(rigid, tmp_path) == ("M1", ["torsion"])
    assert plane.closest_shipped(rigid, tmp_path / "none") is None


def test_rrd_cli_schelleng_option(run, tmp_path, capsys):
    from bowsim_core.cli import main

    d, _, _ = run
    assert main(["rrd", str(d / "run.mcap"), "-o", str(tmp_path / "c.rrd"), "--schelleng",
                 str(d / "map")]) == 0
    assert f"Schelleng plane: 20 labels on the gesture's path; map: {d / 'map'} (given)" in (
        capsys.readouterr().out)
    assert main(["rrd", str(d / "run.mcap"), "-o", str(tmp_path / "c.rrd"), "--schelleng",
                 str(tmp_path)]) == 1
    assert capsys.readouterr().err == (f"bowsim rrd: error: {tmp_path / 'metadata.json'}: "
                                       "missing (not a Schelleng map directory)\n")


def test_default_background_is_the_shipped_map_of_the_run_features(run, tmp_path):
    """The fixture's run has the default features (those of M2): its shipped map, every cell."""
    d, _, _ = run
    assert plane.closest_shipped(ModelParams().features) == ("M2", [])
    rep = viz.mcap_to_rrd(d / "run.mcap", tmp_path / "default.rrd")
    assert rep.background.startswith(
        "map: shipped M2 (modal_1d body); matches the run's feature set")
    cells = viz.read_rrd_static(tmp_path / "default.rrd")[plane.MAP_ENTITY]
    assert len(cells["Points2D:positions"][0]) == 400
    assert cells["Points2D:colors"][0].count(_packed("helmholtz", plane.MAP_ALPHA)) == sum(
        r["regime"] == "helmholtz" for r in load_map(plane.SHIPPED / "M2").rows)


def test_a_restarted_run_forgets_the_earlier_gesture(tmp_path):
    """Live, a restart counts samples from 0 again: a label of the new run takes the new
    run's (β, F), not the earlier run's at the same time."""
    rec = rr.RecordingStream(viz.APPLICATION_ID, recording_id="restart")
    rec.save(tmp_path / "restart.rrd")
    log = plane.PlaneLogger(rec)
    for beta, n in ((0.1, 30), (0.05, 10)):  # 30 ms at 0.1 with no label, restart at 0.05
        log.add_controls(np.arange(n) / 1000.0, np.full(n, beta), np.full(n, FORCE))
    log.log_labels(np.array([BLOCK // 2]), 44100.0, ["helmholtz"], viz._time_columns)
    rec.flush()
    rec.disconnect()
    pts = viz.read_rrd(tmp_path / "restart.rrd")[1][plane.GESTURE_ENTITY]
    np.testing.assert_array_equal(pts.positions, [[np.float32(np.log10(0.05)),
                                                   np.float32(-np.log10(FORCE))]])
