"""The whole chain on a rendered SYNTHETIC video of a recorded run (issue 19, items 3-4):
``bowsim compare RUN.mcap VIDEO --track GEOMETRY.yaml`` tracks, aligns and writes the trace,
the comparison and the Rerun view; ``bowsim rrd --video`` puts the video on the run's
timeline at the frame times the lag gives; the shipped example is SYNTHETIC and tracks."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bowsim_core.analysis import compare, trace, video
from bowsim_core.analysis.video_render import EXAMPLE_VIDEO, Scene, render, write_container
from bowsim_core.cli import main
from bowsim_core.views.viz import read_rrd, read_rrd_static

FR = 20_000.0
T_VIDEO = 0.1237  # s: sim time of the rendered first frame (inside the Helmholtz labels)


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    """A 40-block fixture run and a 600-frame MP4 rendered from its own probe motion."""
    pytest.importorskip("rclpy")  # the fixture run is serialised by rclpy
    from mcap_fixtures import write_run

    d = tmp_path_factory.mktemp("chain")
    run = d / "run.mcap"
    write_run(run, n_blocks=40, y_ratio=0.0)
    m = compare.motion_from_run(run)
    t = m.t0 + np.arange(m.x.size) / m.fs
    scene = Scene(shape=(32, 128), column0=64.0, seed=7)
    r = render(t, m.x, FR, 600, scene, t_start=T_VIDEO)
    clip = write_container(d / "clip.mp4", r.frames, FR)
    gpath = d / "clip.track.yaml"
    gpath.write_text(scene.geometry(m.position, FR, beta=0.1).to_yaml())
    return run, clip, gpath, 1.0 / compare.estimate_period(m.x, m.fs)


def _frame0_offset(first_ns: int, f0: float) -> float:
    """Sim time of the first video frame minus T_VIDEO, modulo the period, in frames (the
    fixture motion is periodic, so the lag is found within +-P/2)."""
    p = 1.0 / f0
    d = (first_ns * 1e-9 - T_VIDEO + 0.5 * p) % p - 0.5 * p
    return d * FR


def test_compare_track_writes_trace_comparison_and_video_view(chain, capsys):
    run, clip, gpath, f0 = chain
    assert main(["compare", str(run), str(clip), "--track", str(gpath), "--json"]) == 0
    out = capsys.readouterr().out
    m = json.loads(out[out.index("{"):])
    assert m["correlation"] > 0.999 and abs(m["corner_offset_s"]) <= 1 / FR
    tr = trace.load_trace(video.default_paths(str(clip))[1])
    assert tr.synthetic and tr.beta == 0.1 and tr.time.size == 600
    _, ents = read_rrd(clip.with_name("clip.trace.rrd"))
    assert ents["/video"].rows == 600  # one VideoFrameReference per frame
    assert ents["/video/tracked_x"].rows == ents["/video/simulated_x"].rows == 600
    first = int(ents["/video"].timelines["sim_time"][0])
    assert abs(_frame0_offset(first, f0)) <= 1.0  # the video sits where it was rendered
    sim, trk = ents["/video/x/simulated"].scalars[:, 0], ents["/video/x/tracked"].scalars[:, 0]
    assert np.sqrt(np.mean((sim - trk) ** 2)) < 0.05 * np.ptp(sim)


def test_rrd_video_beside_the_run(chain, tmp_path, capsys):
    run, clip, gpath, f0 = chain
    rrd = tmp_path / "run.rrd"
    assert main(["rrd", str(run), "-o", str(rrd), "--video", str(clip), "--track",
                 str(gpath)]) == 0
    assert "video:  " in capsys.readouterr().out
    _, ents = read_rrd(rrd)
    assert "/string/probe_displacement" in ents and ents["/video"].rows == 600
    assert abs(_frame0_offset(int(ents["/video"].timelines["sim_time"][0]), f0)) <= 1.0
    assert main(["rrd", str(run), "-o", str(rrd), "--track", str(gpath)]) == 2
    assert "--track" in capsys.readouterr().err


def test_shipped_example_video_is_small_synthetic_and_tracks():
    assert EXAMPLE_VIDEO.stat().st_size < 1_000_000
    gpath = video.default_paths(str(EXAMPLE_VIDEO))[0]
    geom = video.load_geometry(gpath)
    assert geom.synthetic and "SYNTHETIC" in geom.description
    tr, tracks = video.track(video.open_video(EXAMPLE_VIDEO), geom)
    assert tr.frame_rate == 20_000 and np.median(tracks["x"].confidence) > 0.95
    period = compare.estimate_period(tr.x, tr.frame_rate)
    assert 1 / period == pytest.approx(146.8, rel=0.01)  # spec §16 item 9


def _live(run, clip, gpath, rrd, *, drop=()):
    """Feed the run's messages (log order, without the topics ``drop``) to a LiveVideo that
    logs into ``rrd``; returns the status :meth:`add` gave (None if none), the message index at
    which it came, the number of messages and the status :meth:`finish` gave."""
    import rerun as rr

    from bowsim_core.io.mcap_io import CdrDecoder, RunReader
    from bowsim_core.views.video_viz import LiveVideo
    from bowsim_core.views.viz import APPLICATION_ID

    rec = rr.RecordingStream(APPLICATION_ID, recording_id="live")
    rec.save(rrd)
    with RunReader(run) as r:
        types = r.topics
        msgs = [(t, CdrDecoder(types[t]).decode(m.data)) for t, m in r.iter_raw()
                if t not in drop]
    live = LiveVideo(clip, gpath, types)
    placed = at = None
    for i, (t, m) in enumerate(msgs):
        status = live.add(rec, t, m)
        if status is not None:
            assert placed is None  # placed once
            placed, at = status, i
    shown = live.finish(rec)
    rec.flush()
    rec.disconnect()
    return placed, at, len(msgs), shown


def test_live_video_is_placed_at_the_first_helmholtz_span_long_enough(chain, tmp_path,
                                                                      monkeypatch):
    # the fixture's labels: Helmholtz from 0.11 s to 0.20 s at beta = 0.1; the video (30 ms)
    # and the lag window (10 ms either side) fit from the label at 0.16 s on
    run, clip, gpath, f0 = chain
    rrd = tmp_path / "live.rrd"
    calls = []
    real = compare.helmholtz_start
    monkeypatch.setattr(compare, "helmholtz_start", lambda *a, **k: calls.append(a[1:]) or
                        real(*a, **k))
    placed, at, n, shown = _live(run, clip, gpath, rrd)
    assert len(calls) == 1  # the kept messages are read only once a span can be long enough
    assert placed is not None and at < n // 2, (at, n)  # during the run, not at its end
    assert "the first Helmholtz span long enough at the trace's beta = 0.1" in placed
    assert shown == (True, placed)
    _, ents = read_rrd(rrd)
    assert ents["/video"].rows == 600
    first = int(ents["/video"].timelines["sim_time"][0])
    # checked every 50 ms from the first label: at 0.16 s the span 0.11-0.16 s is long
    # enough, and the video goes at its centre, 0.12 s, shifted by the lag (within +-P/2)
    assert abs(first * 1e-9 - 0.12) <= 0.5 / f0
    assert abs(_frame0_offset(first, f0)) <= 1.0  # aligned as bowsim compare aligns it
    assert ents["/video/tracked_x"].rows == ents["/video/simulated_x"].rows == 600
    static = read_rrd_static(rrd)
    assert static["/video/status"]["TextDocument:text"] == [[placed]]


def test_live_video_without_labels_is_placed_at_the_end_or_says_why_not(chain, tmp_path):
    run, clip, gpath, f0 = chain
    rrd = tmp_path / "end.rrd"
    placed, _, _, shown = _live(run, clip, gpath, rrd, drop=("/classifier/regime",))
    assert placed is None and shown[0]
    assert "centred in the run (no Helmholtz span long enough)" in shown[1]
    assert abs(_frame0_offset(int(read_rrd(rrd)[1]["/video"].timelines["sim_time"][0]),
                              f0)) <= 1.0
    # without the probe motion the video cannot be placed: the file says so
    rrd = tmp_path / "none.rrd"
    placed, _, _, shown = _live(run, clip, gpath, rrd, drop=("/sim/string",))
    assert placed is None and not shown[0] and shown[1].startswith(f"video {clip} not shown: ")
    _, ents = read_rrd(rrd)
    assert "/video" not in ents
    assert read_rrd_static(rrd)["/video/status"]["TextDocument:text"] == [[shown[1]]]


def test_bridge_node_shows_the_video_once_the_run_has_a_span_for_it(chain, tmp_path,
                                                                     monkeypatch):
    """``rerun_bridge --video``, in process: the same messages as the fixture run, live."""
    from bowsim_nodes.qos import TOPICS
    from mcap_fixtures import bridge_rrd, graph_messages

    from bowsim_core.views.video_viz import LiveVideo

    run, clip, gpath, f0 = chain
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    video = LiveVideo(clip, gpath, {t: TOPICS[t][0] for t in LiveVideo.TOPICS})
    rrd = tmp_path / "bridge.rrd"
    bridge_rrd(rrd, graph_messages(40, y_ratio=0.0), video=video)
    assert "the first Helmholtz span long enough" in video.status
    _, ents = read_rrd(rrd)
    assert ents["/video"].rows == ents["/video/tracked_x"].rows == 600
    assert abs(_frame0_offset(int(ents["/video"].timelines["sim_time"][0]), f0)) <= 1.0
    static = read_rrd_static(rrd)
    assert static["/video/status"]["TextDocument:text"] == [[video.status]]


def test_bridge_video_options_fail_in_one_line_before_a_viewer_starts(chain, tmp_path, capsys):
    from bowsim_nodes.rerun_bridge_node import main as bridge

    run, clip, gpath, f0 = chain
    with pytest.raises(SystemExit) as exc:
        bridge(["--track", str(gpath), "--save", str(tmp_path / "x.rrd")])
    assert exc.value.code == 2
    assert capsys.readouterr().err == (f"rerun_bridge: error: --track {str(gpath)!r} needs "
                                       "--video (see rerun_bridge --help)\n")
    bad = tmp_path / "bad.track.yaml"
    bad.write_text(gpath.read_text().replace("mm_per_px: ", "mm_per_px: -"))
    assert bridge(["--video", str(clip), "--track", str(bad), "--save",
                   str(tmp_path / "x.rrd")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("rerun_bridge: error: ") and "mm_per_px" in err, err
    assert len(err.splitlines()) == 1 and not (tmp_path / "x.rrd").exists()
