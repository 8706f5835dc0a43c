"""`make demo`: the end-to-end bowsim experiment, from a bow gesture to an MCAP and a Rerun file.

1. Runs the node graph in one process (``python -m bowsim_nodes.bringup``: gesture, simulator,
   classifier and recorder on one executor) in fast mode with the shipped gesture
   ``crescendo_wedge.yaml``: two crescendos across the Schelleng wedge, at beta = 0.1 and 0.05,
   with the bow sliding from one to the other between them.
2. The recorder writes every topic to ``runs/demo.mcap`` (rosbag2's MCAP conventions).
3. Converts the run to ``runs/demo.rrd`` (display rate: min/max envelopes per 1 ms) and
   ``runs/demo_full.rrd`` (every sample) with the project's Rerun blueprint (the gesture on
   the Schelleng plane over the shipped M2 map included), prints the regime timeline the
   classifier published, the file paths, and the command that opens the result. With them
   goes the shipped SYNTHETIC high-speed video (``bowsim rrd --video``): tracked, aligned by
   the compare lag, beside the run in ``runs/demo.rrd``.
4. Compares the run with the shipped (synthetic) high-speed-video trace of Helmholtz motion
   at beta = 0.1, in the run's Helmholtz part at that beta, and says what the figures mean.
5. The whole chain from that video: ``bowsim compare runs/demo.mcap VIDEO --track
   GEOMETRY.yaml`` (trace, comparison and ``runs/example_video_synthetic.trace.rrd``).
6. An attack from rest (``attack_from_rest.yaml``: a = 2 m/s² to 0.1 m/s at F = 0.5 N,
   β = 0.1) through the same graph into ``runs/attack.mcap`` and ``runs/attack.rrd``: its
   point on the Guettler plane over the shipped M2 diagram, in the colour of each label.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "runs"
GESTURE = "crescendo_wedge.yaml"
DURATION_S = 6.3  # sim time covered by the gesture script
ATTACK, ATTACK_S = "attack_from_rest.yaml", 1.0
EXAMPLE_TRACE = ROOT / "bowsim_core" / "data" / "example_trace_synthetic.csv"
EXAMPLE_VIDEO = ROOT / "bowsim_core" / "data" / "example_video_synthetic.mp4"


def run_graph(gesture: str, duration_s: float, mcap: Path) -> bool:
    """The node graph in one process on ``gesture`` for ``duration_s``, recorded to ``mcap``."""
    mcap.unlink(missing_ok=True)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="OFF")  # one process: no discovery
    cmd = [sys.executable, "-m", "bowsim_nodes.bringup", "--gesture", gesture, "--mode", "fast",
           "--duration", str(duration_s), "--record", "on",
           "--", "--ros-args", "-p", f"recorder:output:={mcap}"]
    print("bowsim demo: " + " ".join(cmd[1:]), flush=True)
    t0 = time.monotonic()
    proc = subprocess.run(cmd, env=env, cwd=ROOT)
    if proc.returncode != 0 or not mcap.exists():
        print(f"bowsim demo: the graph run failed (exit {proc.returncode}); see its log above",
              file=sys.stderr)
        return False
    print(f"bowsim demo: graph run took {time.monotonic() - t0:.1f} s wall", flush=True)
    return True


def main() -> int:
    from bowsim_core.cli import main as bowsim
    from bowsim_core.cli.rrd import report_run
    from bowsim_core.views.viz import ensure_analytics_disabled

    RUNS.mkdir(exist_ok=True)
    mcap, rrd, full = RUNS / "demo.mcap", RUNS / "demo.rrd", RUNS / "demo_full.rrd"
    if not run_graph(GESTURE, DURATION_S, mcap):
        return 1
    ensure_analytics_disabled()
    # the video and its geometry sidecar into runs/: the trace is written beside the video
    video = RUNS / EXAMPLE_VIDEO.name
    for src in (EXAMPLE_VIDEO, EXAMPLE_VIDEO.with_name(EXAMPLE_VIDEO.stem + ".track.yaml")):
        shutil.copyfile(src, RUNS / src.name)
    report_run(mcap, rrd, full_rate_path=full, video=str(video))
    print("\nbowsim demo: comparison with the shipped SYNTHETIC high-speed-video trace", flush=True)
    rc = bowsim(["compare", str(mcap), str(EXAMPLE_TRACE)])
    print("\nbowsim demo: the shipped SYNTHETIC high-speed video, tracked and compared",
          flush=True)
    rc = rc or bowsim(["compare", str(mcap), str(video), "--track",
                       str(RUNS / "example_video_synthetic.track.yaml")])
    print("\nbowsim demo: an attack from rest, on the Guettler plane", flush=True)
    if not run_graph(ATTACK, ATTACK_S, RUNS / "attack.mcap"):
        return 1
    report_run(RUNS / "attack.mcap", RUNS / "attack.rrd")
    return rc


if __name__ == "__main__":
    sys.exit(main())
