"""``bowsim track`` on rendered SYNTHETIC videos of a simulated run (issue 19): the tracking
goal (RMS <= 0.1 px at CNR 10, Helmholtz corner timing within one frame), every input format,
two views, the geometry sidecar, determinism and the one-line errors."""

from __future__ import annotations

import numpy as np
import pytest

from bowsim_core.analysis import compare, trace, video
from bowsim_core.analysis.video_render import (
    Scene,
    render,
    simulated_probe,
    write_container,
    write_sequence,
)
from bowsim_core.cli import main

FR = 20_000.0
T_START = 0.19  # s: steady Helmholtz motion of the base-model run (spec §16 case)
GOAL_PX = 0.1


@pytest.fixture(scope="module")
def sim():
    """A 0.3 s base-model run at beta = 0.1 (v_b 0.05 m/s, F 0.4 N): t [s], X [m], probe [m]."""
    return simulated_probe(duration=0.3)


def _geometry(tmp_path, scene: Scene, probe: float, frame_rate=FR, name="g.track.yaml"):
    g = scene.geometry(probe, frame_rate)
    path = tmp_path / name
    path.write_text(g.to_yaml())
    return g, path


def _rms_px(tr: trace.VideoTrace, truth_px: np.ndarray, geom, scene, c="x") -> float:
    """RMS of the tracked minus the rendered (exposure-mean) centre, about the means [px]."""
    err = tr.component(c) * 1e3 / scene.mm_per_px + geom.lines[c][0][0] - truth_px
    return float(np.sqrt(np.mean((err - err.mean()) ** 2)))


def test_tracking_goal_on_a_rendered_simulation(sim, tmp_path, capsys):
    t, u, probe = sim
    scene = Scene()  # 64 x 256 px, CNR 10, blur, background gradient, drift, motion blur
    r = render(t, u, FR, 2000, scene, t_start=T_START)
    seq = write_sequence(tmp_path / "frames", r.frames, ".tif")
    geom, gpath = _geometry(tmp_path, scene, probe)
    out = tmp_path / "clip.trace.csv"
    assert main(["track", str(seq), "-g", str(gpath), "-o", str(out)]) == 0
    assert "2000 frames at 20000 Hz" in capsys.readouterr().out
    tr = trace.load_trace(out)  # the format bowsim compare reads
    assert tr.synthetic and tr.frame_rate == FR and tr.time.size == 2000
    assert _rms_px(tr, r.truth_px, geom, scene) <= GOAL_PX
    conf = np.loadtxt(video.confidence_path(out), delimiter=",", skiprows=1)
    assert np.median(conf[:, 1]) > 0.9 and 5 < np.median(conf[:, 2]) < 100
    # against the simulated displacement itself: the lag and the corner within one frame
    ref = compare.Motion("simulation", 0.0, 1.0 / (t[1] - t[0]), u, None, "displacement",
                         probe, "simulate")
    res = compare.compare(ref, compare.motion_from_trace(tr), start=T_START)
    m = res.metrics
    assert abs(m["lag_s"]) <= 1.0 / FR and abs(m["corner_offset_s"]) <= 1.0 / FR
    assert m["correlation"] > 0.999 and abs(m["amplitude_ratio"] - 1) < 0.01


def test_containers_avi_and_mp4(sim, tmp_path):
    t, u, probe = sim
    scene = Scene(shape=(32, 128), column0=64.0, seed=3)
    r = render(t, u, FR, 400, scene, t_start=T_START)
    geom, gpath = _geometry(tmp_path, scene, probe, frame_rate=None)
    for name, args in (("clip.avi", ["--frame-rate", "20000"]), ("clip.mp4", [])):
        path = write_container(tmp_path / name, r.frames, FR)
        v = video.open_video(path)
        assert v.n_frames == 400 and v.shape == (32, 128)
        out = tmp_path / f"{name}.trace.csv"
        assert main(["track", str(path), "-g", str(gpath), "-o", str(out), *args]) == 0
        tr = trace.load_trace(out)
        assert tr.frame_rate == FR  # MP4: from the file; AVI stores a playback rate
        assert _rms_px(tr, r.truth_px, geom, scene) <= GOAL_PX, name


def test_eight_bit_png_line_marking_and_rerun_identical(sim, tmp_path, capsys):
    t, u, probe = sim
    scene = Scene(shape=(32, 128), column0=64.0, contrast=200 * 257.0, background=20 * 257.0,
                  seed=4)
    r = render(t, u, FR, 200, scene, t_start=T_START)
    seq = write_sequence(tmp_path / "png8", np.rint(r.frames / 257.0).astype(np.uint8))
    gpath, out = tmp_path / "m.track.yaml", tmp_path / "m.trace.csv"
    assert main(["track", str(seq / "*.png"), "--line", "20,15.5,107,15.5", "--mm-per-px",
                 "0.01", "--position", str(probe), "--frame-rate", "20000", "-g", str(gpath),
                 "-o", str(out)]) == 0
    assert f"wrote {gpath}" in capsys.readouterr().out
    first = out.read_bytes()
    tr = trace.load_trace(out)
    assert _rms_px(tr, r.truth_px, video.load_geometry(gpath), scene) <= GOAL_PX
    assert main(["track", str(seq / "*.png"), "-g", str(gpath), "-o", str(out)]) == 0
    assert out.read_bytes() == first  # the sidecar reruns it, bit for bit


def test_two_views_give_both_polarisations(sim, tmp_path):
    t, u, probe = sim
    scene = Scene(shape=(32, 256), seed=5)
    y = -0.3 * np.interp(t - 2e-4, t, u)  # the Y view sees another motion
    rx = render(t, u, FR, 300, scene, t_start=T_START)
    ry = render(t, y, FR, 300, Scene(shape=(32, 256), seed=6), t_start=T_START)
    seq = write_sequence(tmp_path / "two", np.concatenate([rx.frames, ry.frames], axis=1))
    line = scene.geometry(probe, FR).lines["x"]
    gpath = tmp_path / "two.track.yaml"
    geom = video.Geometry(lines={"x": line, "y": tuple((c, r + 32) for c, r in line)},
                          mm_per_px=scene.mm_per_px, position=probe, frame_rate=FR)
    gpath.write_text(geom.to_yaml())
    out = tmp_path / "two.trace.csv"
    assert main(["track", str(seq), "-g", str(gpath), "-o", str(out)]) == 0
    tr = trace.load_trace(out)
    assert tr.components == ["x", "y"]
    assert _rms_px(tr, rx.truth_px, geom, scene, "x") <= GOAL_PX
    assert _rms_px(tr, ry.truth_px, geom, scene, "y") <= GOAL_PX


def test_two_diagonal_views_give_both_polarisations(sim, tmp_path):
    # two views at +-45 deg in one frame (e.g. a camera and its mirror image): each sees
    # X cos(theta) + Y sin(theta); bowsim track solves for X and Y
    t, u, probe = sim
    y = -0.3 * np.interp(t - 2e-4, t, u)
    views = {"front": 45.0, "mirror": -45.0}
    scene = Scene(shape=(32, 256), seed=5)
    r = {n: render(t, np.cos(np.radians(a)) * u + np.sin(np.radians(a)) * y, FR, 300,
                   Scene(shape=(32, 256), seed=k), t_start=T_START)
         for k, (n, a) in enumerate(views.items())}
    seq = write_sequence(tmp_path / "diag", np.concatenate([v.frames for v in r.values()], 1))
    line = scene.geometry(probe, FR).lines["x"]
    geom = video.Geometry(lines={"front": line, "mirror": tuple((c, w + 32) for c, w in line)},
                          angles_deg=views, mm_per_px=scene.mm_per_px, position=probe,
                          frame_rate=FR)
    gpath = tmp_path / "diag.track.yaml"
    gpath.write_text(geom.to_yaml())
    assert video.load_geometry(gpath) == geom
    out = tmp_path / "diag.trace.csv"
    assert main(["track", str(seq), "-g", str(gpath), "-o", str(out)]) == 0
    tr = trace.load_trace(out)
    assert tr.components == ["x", "y"]
    a, b = (r[n].truth_px - r[n].truth_px.mean() for n in views)  # rendered centres [px]
    truth = {"x": (a + b) / np.sqrt(2), "y": (a - b) / np.sqrt(2)}
    for c in ("x", "y"):
        err = tr.component(c) * 1e3 / scene.mm_per_px - truth[c]
        assert np.sqrt(np.mean((err - err.mean()) ** 2)) <= GOAL_PX, c
    assert np.ptp(truth["y"]) > 0.2 * np.ptp(truth["x"])  # Y is really there


def _errors_setup(tmp_path):
    scene = Scene(shape=(32, 128), column0=64.0)
    r = render(np.array([0.0, 1.0]), np.zeros(2), FR, 20, scene)
    write_sequence(tmp_path / "f", r.frames)
    write_sequence(tmp_path / "blank", np.full_like(r.frames, 1000))
    (tmp_path / "empty").mkdir()
    (tmp_path / "bad.mp4").write_bytes(b"not a video at all" * 10)
    g = scene.geometry(0.138, FR)
    (tmp_path / "g.yaml").write_text(g.to_yaml())
    (tmp_path / "nofr.yaml").write_text(scene.geometry(0.138, None).to_yaml())
    (tmp_path / "out.yaml").write_text(g.to_yaml().replace("- 107.0", "- 140.0", 1))
    (tmp_path / "key.yaml").write_text(g.to_yaml() + "colour: red\n")
    diag = g.to_yaml().replace("  x:\n", "  d:\n")
    (tmp_path / "one.yaml").write_text(diag + "angles_deg: {d: 45}\n")
    (tmp_path / "noangle.yaml").write_text(diag)
    (tmp_path / "xangle.yaml").write_text(g.to_yaml() + "angles_deg: {x: 30}\n")
    two = g.to_yaml().replace("  x:\n", "  d:\n  - - 20.0\n    - 10.0\n  - - 107.0\n"
                              "    - 10.0\n  x:\n")
    (tmp_path / "parallel.yaml").write_text(two + "angles_deg: {d: 10}\n")


@pytest.mark.parametrize("args, code, message", [
    (["bad.mp4", "-g", "g.yaml"], 1, "bad.mp4: not a readable video"),
    (["nothing.avi", "-g", "g.yaml"], 1, "nothing.avi: no such video file or frame folder"),
    (["empty", "-g", "g.yaml"], 1, "empty: no TIFF/PNG frames"),
    (["f", "-g", "out.yaml"], 2, "lines.x = [[20.0, 15.5], [140.0, 15.5]] px with a band of 15 "
                                 "px leaves the 128 x 32 px frame"),
    (["f", "-g", "nofr.yaml"], 2, "frame_rate is unknown for the image sequence"),
    (["f", "-g", "key.yaml"], 1, "key.yaml: unknown key 'colour'"),
    (["f", "-g", "one.yaml"], 1, "one line at angles_deg = 45 sees X cos(theta) + Y sin(theta) "
                                 "only; give a second view"),
    (["f", "-g", "noangle.yaml"], 1, "angles_deg.d is missing: a line not named x or y needs"),
    (["f", "-g", "xangle.yaml"], 1, "angles_deg.x = 30: a line named x measures 0 deg"),
    (["f", "-g", "parallel.yaml"], 1, "the lines' directions (10, 0 deg) differ by less than "
                                      "15 deg"),
    (["blank", "-g", "g.yaml"], 1, "blank (line x): no string found along the line"),
    (["f", "-g", "g.yaml", "--frame-rate", "-3"], 2, "--frame-rate = -3 is outside"),
    (["f", "--line", "1,2,3"], 2, "'1,2,3' is not COL0,ROW0,COL1,ROW1"),
    (["f", "--line", "20,15.5,107,15.5"], 2, "--mm-per-px is required with --line"),
])
def test_bad_input_is_one_line(tmp_path, capsys, monkeypatch, args, code, message):
    _errors_setup(tmp_path)
    monkeypatch.chdir(tmp_path)
    try:
        assert main(["track", *args]) == code
    except SystemExit as exc:  # argparse's own errors (cli.ArgumentParser: one line, exit 2)
        assert exc.code == code
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and message in err, err
    assert err.startswith("bowsim track: error: ")
