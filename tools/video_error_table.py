"""Tracking error of ``bowsim track`` against noise: the table of docs/video.md.

    python tools/video_error_table.py [--frames 2000]

Renders SYNTHETIC 64 x 256 px videos (bowsim_core.analysis.video_render.Scene defaults: blur,
background gradient, illumination drift, motion blur over half a frame) of the probe motion
of a 0.3 s base-model run (beta 0.1, v_b 0.05 m/s, F 0.4 N) at 20 kHz, from 0.19 s, at each
contrast-to-noise ratio; tracks them in memory and compares with the rendered exposure-mean
centre (RMS, max) and with the simulated displacement (bowsim_core.analysis.compare: lag, Helmholtz
corner offset). Prints a Markdown table, then the figures as one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace

import numpy as np

from bowsim_core.analysis import compare, video
from bowsim_core.analysis.video_render import Scene, render, simulated_probe

FR, T_START = 20_000.0, 0.19
CNRS = (2.5, 5.0, 10.0, 20.0, 40.0, math.inf)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2000, help="frames per video")
    args = ap.parse_args()
    t, u, probe = simulated_probe(duration=0.3)
    ref = compare.Motion("simulation", 0.0, 1.0 / (t[1] - t[0]), u, None, "displacement",
                         probe, "simulate")
    rows = []
    for cnr in CNRS:
        scene = replace(Scene(), cnr=cnr)
        r = render(t, u, FR, args.frames, scene, t_start=T_START)
        geom = scene.geometry(probe, FR)
        tr, tracks = video.track(video.Video.from_array(r.frames, FR), geom)
        err = tracks["x"].position + geom.lines["x"][0][0] - r.truth_px
        err -= err.mean()
        m = compare.compare(ref, compare.motion_from_trace(tr), start=T_START).metrics
        rows.append({"cnr": cnr, "rms_px": float(np.sqrt(np.mean(err ** 2))),
                     "max_px": float(np.abs(err).max()), "lag_frames": m["lag_s"] * FR,
                     "corner_offset_frames": m["corner_offset_s"] * FR,
                     "median_confidence": float(np.median(tracks["x"].confidence)),
                     "failed_frames": tracks["x"].failed})
    print("| CNR | RMS error [px] | max error [px] | lag [frames] | corner offset [frames] "
          "| median confidence | failed frames |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for w in rows:
        print(f"| {w['cnr']:g} | {w['rms_px']:.4f} | {w['max_px']:.3f} | "
              f"{w['lag_frames']:+.3f} | {w['corner_offset_frames']:+.3f} | "
              f"{w['median_confidence']:.3f} | {w['failed_frames']} |")
    print(json.dumps({"frames": args.frames, "rows": rows}, allow_nan=True))


if __name__ == "__main__":
    main()
