"""The whole chain on a rendered SYNTHETIC video of a recorded run (issue 19, items 3-4):
``bowsim compare RUN.mcap VIDEO --track GEOMETRY.yaml`` tracks, aligns and writes the trace,
the comparison and the Rerun view; ``bowsim rrd --video`` puts the video on the run's
timeline at the frame times the lag gives; the shipped example is SYNTHETIC and tracks."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bowsim_core import compare, trace, video
from bowsim_core.cli import main
from bowsim_core.video_render import EXAMPLE_VIDEO, Scene, render, write_container
from bowsim_core.viz import read_rrd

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
