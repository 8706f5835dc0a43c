"""Run the experiment graph N times and check that every recording is complete.

    python tools/run_completeness.py --runs 20                 # in-process bringups
    python tools/run_completeness.py --runs 20 --launch-env E  # ros2 launch, E sourced first

A developer's measurement (issue 14 item 1), not a test. Each run is fast mode with
``crescendo_wedge.yaml`` for 6.3 s, recording on; the first run warms the numba cache and is
not counted. A recording is complete when it has every contract topic; the signal topics run
from first_sample 0 to the end of the run without a gap; ``/clock`` reaches the end; the
controls' ``sequence`` runs 0, 1, ... and their ``first_sample`` from 0 past the end; the
classifier's windows end every hop from the first full window to the end; and the recorder's
metadata counts no gap. Recordings and logs go to a temporary folder, kept on a failure.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from bowsim_core.io.mcap_io import RunReader

GESTURE, DURATION_S, FS, BLOCK, HOP, WINDOW = "crescendo_wedge.yaml", 6.3, 44100, 4410, 441, 4410
SIGNALS = ("/sim/string", "/sim/bridge", "/sim/contact")
TOPICS = {*SIGNALS, "/sim/config", "/clock", "/diagnostics", "/gesture/controls",
          "/classifier/regime", "/classifier/regime_change"}


def problems(path: Path) -> list[str]:
    """What the recording at ``path`` lacks (empty: complete)."""
    end = round(DURATION_S * FS)
    try:
        reader = RunReader(path)
    except Exception as exc:  # noqa: BLE001 (a measurement: any unreadable file is a failure)
        return [f"unreadable: {exc}"]
    out = []
    with reader as r:
        out += [f"no {t}" for t in sorted(TOPICS - set(r.topics))]
        for topic in set(SIGNALS) & set(r.topics):
            firsts = [int(m["first_sample"]) for m in r.messages(topic)]
            if firsts != list(range(0, end, BLOCK)):
                out.append(f"{topic}: {len(firsts)} blocks from {firsts[:1]} to {firsts[-1:]}")
        if "/clock" in r.topics:
            last = max(int(m["clock"]["sec"]) * 10**9 + int(m["clock"]["nanosec"])
                       for m in r.messages("/clock"))
            if last != round(DURATION_S * 1e9):
                out.append(f"/clock ends at {last} ns")
        if "/gesture/controls" in r.topics:
            controls = r.messages("/gesture/controls")
            seqs = [int(m["sequence"]) for m in controls]
            firsts = [int(m["first_sample"]) for m in controls]
            n = len(controls[0]["force"])
            if seqs != list(range(len(seqs))) or firsts != list(range(0, n * len(firsts), n)) \
                    or firsts[-1] + n < DURATION_S * 1000:
                out.append(f"/gesture/controls: sequences {seqs[:1]}..{seqs[-1:]} of "
                           f"{len(seqs)}, first_sample {firsts[:1]}..{firsts[-1:]}")
        if "/classifier/regime" in r.topics:
            ends = [int(m["window_end_sample"]) for m in r.messages("/classifier/regime")]
            if ends != list(range(WINDOW, end + 1, HOP)):
                out.append(f"/classifier/regime: {len(ends)} windows ending {ends[:1]} to "
                           f"{ends[-1:]}")
        topics = json.loads(r.metadata().get("bowsim", {}).get("topics", "{}"))
        gaps = {t: s["gaps"] for t, s in topics.items() if s.get("gaps")}
        if gaps:
            out.append(f"metadata gaps {gaps}")
    return out


def command(out: Path, launch_env: str | None) -> list[str]:
    args = {"gesture": GESTURE, "mode": "fast", "duration": str(DURATION_S), "record": "on",
            "output": str(out)}
    if launch_env:
        line = " ".join(f"{k}:={v}" for k, v in args.items())
        return ["bash", "-c", f". {launch_env} && exec ros2 launch bowsim_nodes "
                f"experiment.launch.py {line}"]
    return [sys.executable, "-m", "bowsim_nodes.bringup",
            *(x for k, v in args.items() for x in (f"--{k}", v))]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--launch-env", help="shell file to source before `ros2 launch` "
                        "(the upstream CLI); without it, in-process bringups")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bowsim-completeness."))
    env = dict(os.environ)
    if not args.launch_env:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"  # one process
    complete = 0
    for i in range(args.runs + 1):
        out = folder / f"run{i}.mcap"
        proc = subprocess.run(command(out, args.launch_env), env=env, capture_output=True,
                              text=True, timeout=600)
        (folder / f"run{i}.log").write_text(proc.stdout + proc.stderr)
        found = problems(out) + ([f"exit code {proc.returncode}"] if proc.returncode else [])
        line = next((x for x in (proc.stdout + proc.stderr).splitlines()
                     if "bowsim run:" in x), "no summary line")
        label = "warm-up" if i == 0 else f"{i}/{args.runs}"
        print(f"run {label}: {'complete' if not found else '; '.join(found)} | {line.strip()}",
              flush=True)
        complete += i > 0 and not found
    kind = "launches" if args.launch_env else "bringups"
    print(f"complete: {complete} of {args.runs} {kind} (every topic from first_sample 0 to "
          f"the last block); files in {folder}")
    if complete == args.runs:
        shutil.rmtree(folder)
    return 0 if complete == args.runs else 1


if __name__ == "__main__":
    raise SystemExit(main())
