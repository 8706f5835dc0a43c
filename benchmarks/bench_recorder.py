"""Recorder and Rerun-conversion speed (issue 7).

1. The graph (``python -m bowsim_nodes.bringup``, simulator in fast mode, crescendo gesture)
   runs in one process and the ``recorder`` node in another (Fast DDS, localhost, a reserved
   domain): blocks lost while recording are counted from ``first_sample`` continuity of the
   four block topics; blocks published before the recorder had matched the simulator's
   publishers (cross-process discovery at start-up) are counted separately. The graph waits
   for the recorder (``--wait-for recorder``): in fast mode it simulates the 5 s faster than
   discovery across processes completes, and without the wait the file held none of them.
2. The raw messages of that recording are written again with ``McapRunWriter`` (zstd) into
   memory: messages and CDR megabytes per second of the writer.
3. The recording is converted to ``.rrd`` (``bowsim_core.views.viz.mcap_to_rrd``): scalar samples
   per second.

Prints one JSON object as its last line (keys in benchmarks/README.md).
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from domain_coordinator import domain_id

from bowsim_core.io.mcap_io import McapRunWriter, OfferedQos, RunReader
from bowsim_core.views.viz import mcap_to_rrd

SIM_SECONDS = 5.0
BLOCK_TOPICS = ("/sim/string", "/sim/bridge", "/sim/contact", "/gesture/controls")


def record_graph(out: Path) -> dict:
    """Graph in fast mode + recorder in its own process; returns loss figures."""
    with domain_id() as dom:
        env = dict(os.environ, ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        rec = subprocess.Popen([sys.executable, "-m", "bowsim_nodes.recorder_node", "--ros-args",
                                "-p", f"output:={out}", "-p", "use_sim_time:=true"],
                               env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True)
        time.sleep(2.0)  # recorder up and subscribed before the simulator starts
        t0 = time.perf_counter()
        graph = subprocess.run([sys.executable, "-m", "bowsim_nodes.bringup", "--gesture",
                                "crescendo_wedge.yaml", "--mode", "fast", "--duration",
                                str(SIM_SECONDS), "--wait-for", "recorder"], env=env,
                               capture_output=True, text=True, timeout=600)
        graph_wall = time.perf_counter() - t0
        time.sleep(2.0)  # let the recorder drain its queues
        rec.send_signal(signal.SIGINT)
        err = rec.communicate(timeout=60)[1]
    if graph.returncode != 0 or rec.returncode != 0:
        raise SystemExit(f"graph rc={graph.returncode} recorder rc={rec.returncode}\n"
                         f"{graph.stderr[-2000:]}\n{err[-2000:]}")
    dropped = missed = blocks = 0
    with RunReader(out) as r:
        for topic in BLOCK_TOPICS:
            s = r.signals(topic)
            block = float(np.median(np.diff(s.block_first_samples)))
            dropped += sum(round(g.n_missing / block) for g in s.gaps)
            missed += round(s.first_sample / block)  # published before the recorder matched
            blocks += len(s.block_first_samples)
        b = r.signals("/sim/bridge")
        sim_s = (b.first_sample + b.n_samples) / b.sample_rate
        messages = r.summary.statistics.message_count
    return {"recorder_dropped_msgs": int(dropped), "recorder_missed_start_blocks": int(missed),
            "recorder_graph_blocks": int(blocks), "recorder_graph_messages": int(messages),
            "recorder_graph_rtf": round(sim_s / graph_wall, 3)}


def writer_throughput(src: Path) -> dict:
    """Re-write the recorded raw messages with McapRunWriter into memory (best of 3)."""
    with RunReader(src) as r:
        topics = r.topics
        msgs = [(t, bytes(m.data)) for t, m in r.iter_raw()]
    best = float("inf")
    for _ in range(3):
        buf = io.BytesIO()
        t0 = time.perf_counter()
        w = McapRunWriter(buf)
        for t, ty in topics.items():
            w.add_topic(t, ty, [OfferedQos()])
        for t, d in msgs:
            w.write(t, d)
        w.finish()
        best = min(best, time.perf_counter() - t0)
    mb = sum(len(d) for _, d in msgs) / 1e6
    return {"recorder_msgs_per_s": round(len(msgs) / best),
            "recorder_mb_per_s": round(mb / best, 1)}


def rrd_speed(src: Path, tmp: Path) -> dict:
    t0 = time.perf_counter()
    rep = mcap_to_rrd(src, tmp / "bench.rrd")
    dt = time.perf_counter() - t0
    return {"rrd_convert_samples_per_s": round(rep.samples / dt),
            "rrd_bytes_per_sample": round((tmp / "bench.rrd").stat().st_size / rep.samples, 1)}


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        out = tmp / "graph.mcap"
        figures = record_graph(out)
        figures.update(writer_throughput(out))
        figures.update(rrd_speed(out, tmp))
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
