"""Rerun: an .rrd converted from a run (and one logged message by message, as the bridge does)
reads back with the expected entities, sample counts, timelines and values: the full-rate
recording every sample, the display-rate one the min/max envelope of each bin; the blueprint
has the expected panels, the orbit only with a Y signal."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rclpy")
import rerun as rr  # noqa: E402
from mcap_fixtures import BLOCK, FS, helmholtz_block, write_run  # noqa: E402
from rerun.chunk import RrdReader  # noqa: E402

from bowsim_core.errors import DataFileError  # noqa: E402
from bowsim_core.io.mcap_io import RunReader  # noqa: E402
from bowsim_core.views import plane, viz  # noqa: E402

N_BLOCKS, SKIP = 40, (25,)
SIGNAL_ENTITIES = {s.entity for s in viz.SERIES if not s.entity.startswith("/gesture")}
GESTURE_ENTITIES = {s.entity for s in viz.SERIES if s.entity.startswith("/gesture")}


@pytest.fixture(scope="module")
def run_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("viz") / "run.mcap"
    write_run(p, n_blocks=N_BLOCKS, skip=SKIP)
    return p


@pytest.fixture(scope="module")
def converted(run_path, tmp_path_factory):
    """The run converted at display rate and at full rate: (report, display, full) paths."""
    d = tmp_path_factory.mktemp("rrd")
    rep = viz.mcap_to_rrd(run_path, d / "run.rrd", full_rate_path=d / "run_full.rrd")
    return rep, d / "run.rrd", d / "run_full.rrd"


def _views(path, store=-1):
    """``display name -> (class, origin, contents)`` of the views of a stored blueprint."""
    bp = viz.read_rrd_blueprint(path)[store]
    out = {}
    for ent, comps in bp.items():
        if ent.startswith("/view/") and "ViewBlueprint:display_name" in comps:
            contents = bp.get(f"{ent}/ViewContents", {}).get("ViewContents:query", [[]])[0]
            out[comps["ViewBlueprint:display_name"][0][0]] = (
                comps["ViewBlueprint:class_identifier"][0][0],
                comps["ViewBlueprint:space_origin"][0][0], contents)
    return out


def _check(ents, labels):
    n_valid = (N_BLOCKS - len(SKIP)) * BLOCK
    assert set(ents) == SIGNAL_ENTITIES | GESTURE_ENTITIES | {
        viz.REGIME_ENTITY, viz.ORBIT, viz.CHANGES_ENTITY, plane.GESTURE_ENTITY}
    assert ents[plane.GESTURE_ENTITY].rows == labels  # one point per label (test_plane.py)
    for e in SIGNAL_ENTITIES:
        assert ents[e].rows == n_valid, e
        sample = np.sort(ents[e].timelines["sample"])
        expected = np.setdiff1d(np.arange(N_BLOCKS * BLOCK), np.arange(25 * BLOCK, 26 * BLOCK))
        np.testing.assert_array_equal(sample, expected)
        sim_ns = np.sort(ents[e].timelines["sim_time"])  # float s -> int ns truncates (§3.2)
        assert np.abs(sim_ns - expected * 1e9 / FS).max() <= 1.0
    for e in GESTURE_ENTITIES:
        assert ents[e].rows == (N_BLOCKS - len(SKIP)) * 10
    assert ents[viz.REGIME_ENTITY].rows == labels
    assert "StateChange:state" in ents[viz.REGIME_ENTITY].components
    assert ents[viz.ORBIT].rows == N_BLOCKS - len(SKIP)
    # values: F_eff and F_nom of block 3 on /contact/force, v_x v_y on /string/probe_velocity
    pv = ents["/string/probe_velocity"]
    order = np.argsort(pv.timelines["sample"], kind="stable")
    ref = helmholtz_block(3 * BLOCK)
    np.testing.assert_array_equal(pv.scalars[order][3 * BLOCK:4 * BLOCK],
                                  np.column_stack([ref.probe_velocity_x, ref.probe_velocity_y]))


def test_mcap_to_rrd_entities_and_counts(run_path, converted):
    rep, display, full = converted
    with RunReader(run_path) as r:
        labels = r.message_count("/classifier/regime")
    assert rep.recording_id == "test-run" and rep.labels == labels and rep.orbits == 39
    assert rep.full_rate_path == full
    ids, ents = viz.read_rrd(full)
    assert ids == ["test-run-full"]
    _check(ents, labels)
    ids, ents = viz.read_rrd(display)
    assert ids == ["test-run"] and set(ents) == set(viz.read_rrd(full)[1])
    assert ents[viz.ORBIT].rows == 39 and ents["/gesture/beta"].rows == (N_BLOCKS - 1) * 10
    bins = np.unique(np.setdiff1d(np.arange(N_BLOCKS * BLOCK),
                                  np.arange(25 * BLOCK, 26 * BLOCK)) // viz.envelope_bin(FS))
    for e in SIGNAL_ENTITIES:  # two rows (min, max) per 1 ms bin with samples
        assert ents[e].rows == 2 * bins.size, e
    for path in (display, full):
        assert len(RrdReader(str(path)).blueprints()) == 1  # default blueprint stored


def test_envelopes_are_the_min_max_of_the_full_rate_data(converted):
    """Each bin of the display recording holds the min and the max of the full-rate samples
    of that bin (gap samples are not there), both rows at the bin's first sample."""
    _, display, full = converted
    _, shown = viz.read_rrd(display)
    _, every = viz.read_rrd(full)
    n = viz.envelope_bin(FS)
    assert n == 44  # round(44.1 kHz x 1 ms)
    moving = set()
    for e in SIGNAL_ENTITIES:
        s = every[e].timelines["sample"]
        order = np.argsort(s, kind="stable")
        s, v = s[order], every[e].scalars[order]
        bins, first = np.unique(s // n, return_index=True)
        lo, hi = np.minimum.reduceat(v, first), np.maximum.reduceat(v, first)
        d_order = np.lexsort((np.arange(shown[e].rows), shown[e].timelines["sample"]))
        ds, dv = shown[e].timelines["sample"][d_order], shown[e].scalars[d_order]
        np.testing.assert_array_equal(ds, np.repeat(bins * n, 2), err_msg=e)
        np.testing.assert_array_equal(dv[0::2], lo, err_msg=e)
        np.testing.assert_array_equal(dv[1::2], hi, err_msg=e)
        assert np.abs(np.sort(shown[e].timelines["sim_time"]) - np.repeat(bins * n, 2) * 1e9
                      / FS).max() <= 1.0
        if (hi > lo).any():
            moving.add(e)
    assert {"/bridge/force", "/string/probe_velocity"} <= moving  # bins that are no points


def test_blueprint_panels(converted, tmp_path):
    """One axis each for the gesture's F, v_b and beta; the orbit panel only when the run has
    a Y signal (without dual polarisation Y is zero: no orbit entity either); the regime
    changes table shows only sim time and the text; the time cursor opens paused on sim_time
    (at the start of the data)."""
    _, display, _ = converted
    views = _views(display)
    for name, entity in (("Gesture: bow force F_nom [N]", "/gesture/force"),
                         ("Gesture: bow speed v_b [m/s]", "/gesture/velocity"),
                         ("Gesture: bow position beta", "/gesture/beta")):
        assert views[name] == ("TimeSeries", "/", [f"+ {entity}"])
    assert views["X-Y orbit at the probe [mm]"] == ("2D", viz.ORBIT, ["$origin/**"])
    assert views["Regime"][0] == "StateTimeline" and views["Regime changes"][0] == "TextLog"
    assert sum(c == "TimeSeries" for c, _, _ in views.values()) == 9
    bp = viz.read_rrd_blueprint(display)[0]
    log_view = next(k for k, v in bp.items()
                    if v.get("ViewBlueprint:display_name") == [["Regime changes"]])
    cols = bp[f"{log_view}/TextLogColumns"]
    assert cols["TextLogColumns:timeline_columns"] == [[{"visible": True,
                                                         "timeline": viz.SIM_TIME}]]
    assert len(cols["TextLogColumns:text_log_columns"][0]) == 1  # the body only
    assert bp["/time_panel"]["TimePanelBlueprint:timeline"] == [[viz.SIM_TIME]]
    assert bp["/time_panel"]["TimePanelBlueprint:play_state"] == [[1]]  # paused: at the start

    no_y = tmp_path / "x_only.mcap"
    write_run(no_y, n_blocks=20, y_ratio=0.0)
    rep = viz.mcap_to_rrd(no_y, tmp_path / "x_only.rrd")
    _, ents = viz.read_rrd(tmp_path / "x_only.rrd")
    assert rep.orbits == 0 and viz.ORBIT not in ents and "/bridge/force" in ents
    assert set(_views(display)) - set(_views(tmp_path / "x_only.rrd")) == {
        "X-Y orbit at the probe [mm]"}


def test_live_logging_matches_conversion(run_path, converted, tmp_path):
    """The bridge path (one decoded message at a time) gives the same entities, rows and
    values as the conversion, at display and at full rate; the orbit panel is sent with the
    first block with a Y signal."""
    _, display, full_path = converted
    for full in (False, True):
        rec = rr.RecordingStream(viz.APPLICATION_ID, recording_id="live")
        rec.save(tmp_path / "live.rrd", default_blueprint=viz.blueprint())
        log = viz.RunLogger(rec, full_rate=full, announce_orbit=True)
        with RunReader(run_path) as r:
            for topic in r.topics:
                for m in r.messages(topic):
                    log.log_message(topic, m)
        log.finish()
        rec.flush()
        rec.disconnect()
        ids, ents = viz.read_rrd(tmp_path / "live.rrd")
        _, ref = viz.read_rrd(full_path if full else display)
        assert ids == ["live"] and ents[viz.CHANGES_ENTITY].rows == 2
        assert set(ents) == set(ref)
        for e in SIGNAL_ENTITIES | GESTURE_ENTITIES:
            o, o_ref = (np.lexsort((np.arange(x.rows), x.timelines["sample"]))
                        for x in (ents[e], ref[e]))
            np.testing.assert_array_equal(ents[e].timelines["sample"][o],
                                          ref[e].timelines["sample"][o_ref], err_msg=e)
            np.testing.assert_array_equal(ents[e].scalars[o], ref[e].scalars[o_ref],
                                          err_msg=e)
        assert sorted(len(_views(tmp_path / "live.rrd", i)) for i in (0, 1)) == [
            len(_views(display)) - 1, len(_views(display))]  # without, then with the orbit


def test_regime_timeline(run_path):
    with RunReader(run_path) as r:
        spans = viz.regime_timeline(r)
    assert [s.regime for s in spans] == ["helmholtz", "multiple_slip"]
    assert sum(s.windows for s in spans) == 29
    assert spans[0].start_s == pytest.approx(11 * BLOCK / FS)
    assert "helmholtz" in viz.format_regime_timeline(spans)


def test_rrd_cli_and_errors(run_path, tmp_path, capsys):
    from bowsim_core.cli import main

    assert main(["rrd", str(run_path), "-o", str(tmp_path / "c.rrd"), "--full-rate",
                 str(tmp_path / "c_full.rrd")]) == 0
    out = capsys.readouterr().out
    assert "regime timeline" in out and f"rerun {(tmp_path / 'c.rrd').resolve()}" in out
    assert f"{(tmp_path / 'c_full.rrd').resolve()} (recording test-run-full" in out
    assert main(["rrd", str(run_path), "-o", str(tmp_path / "c.rrd"), "--full-rate",
                 str(tmp_path / "c.rrd")]) == 2
    assert capsys.readouterr().err == (f"bowsim rrd: error: --full-rate "
                                       f"{str(tmp_path / 'c.rrd')!r} is the -o file; choose "
                                       "another path\n")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(run_path.read_bytes()[:5000])
    assert main(["rrd", str(bad), "-o", str(tmp_path / "x.rrd")]) == 1
    assert "bowsim recover" in capsys.readouterr().err
    with pytest.raises(DataFileError, match="no such"):
        viz.read_rrd(tmp_path / "missing.rrd")


def test_bridge_node_logs_live_topics(tmp_path, monkeypatch):
    """The rerun_bridge node, in process with synthetic publishers, writes the same layout."""
    from mcap_fixtures import bridge_rrd, graph_messages

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    node = bridge_rrd(tmp_path / "bridge.rrd", graph_messages(20))
    _, ents = viz.read_rrd(tmp_path / "bridge.rrd")
    assert node.received["/sim/string"] == 20 and node.received["/classifier/regime"] == 10
    bins = np.unique(np.arange(20 * BLOCK) // viz.envelope_bin(FS)).size  # the last one too
    assert ents["/bridge/force"].rows == 2 * bins and ents["/gesture/beta"].rows == 200
    assert ents[viz.ORBIT].rows == 20 and ents[viz.REGIME_ENTITY].rows == 10
    assert ents[plane.GESTURE_ENTITY].rows == 10


def test_regime_timeline_counts_windows_in_the_right_number():
    spans = [viz.RegimeSpan("helmholtz", 0.1, 0.1, 1), viz.RegimeSpan("aperiodic", 0.11, 0.3, 20)]
    rows = viz.format_regime_timeline(spans).splitlines()[1:]
    assert rows[0].endswith("helmholtz        (1 window)")
    assert rows[1].endswith("aperiodic        (20 windows)")
