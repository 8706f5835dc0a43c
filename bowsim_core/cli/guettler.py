"""``bowsim guettler``: Guettler diagrams of attacks from rest (issue 18, docs/guettler.md).

Examples::

    bowsim guettler                                   # M2 features, β = 0.1 -> guettler_out/M2_b0.1
    bowsim guettler --preset M4 --beta 0.05 --out guettler_out/M4_b0.05
    bowsim guettler --n-a 3 --n-force 3 --workers 1   # a quick look
    bowsim guettler --resume                          # continue an interrupted sweep
    bowsim guettler --compare guettler_out/M2_b0.1 guettler_out/M4_b0.1
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from bowsim_core.analysis.sweep import (
    add_engine_arguments,
    add_model_arguments,
    engine_options,
    run_from_cli,
)
from bowsim_core.io.outputs import OutputPath, write_text

DEFAULT_OUT = Path("guettler_out")


def build_parser(parser: argparse.ArgumentParser) -> None:
    """Add the ``bowsim guettler`` arguments to ``parser``."""
    from bowsim_core.analysis.schelleng import PRESETS

    parser.add_argument("--preset", choices=sorted(PRESETS), default="M2",
                        help="feature set (as bowsim schelleng; default M2, the default "
                             "modal_1d body): " + "; ".join(f"{k}: {v[0]}"
                                                           for k, v in PRESETS.items()))
    what = parser.add_mutually_exclusive_group()
    what.add_argument("--compare", nargs=2, metavar=("DIR_A", "DIR_B"),
                      help="side-by-side plot and summary of two stored diagrams")
    what.add_argument("--plot", metavar="DIR",
                      help="re-draw the figure and summary of a stored diagram")
    parser.add_argument("--beta", type=float, default=0.1, help="bow position (default 0.1)")
    parser.add_argument("--n-a", type=int, default=20, help="accelerations (default 20)")
    parser.add_argument("--a-range", type=float, nargs=2, default=(0.2, 6.0),
                        metavar=("LO", "HI"), help="accelerations m/s² (default 0.2 6)")
    parser.add_argument("--n-force", type=int, default=20, help="forces (default 20)")
    parser.add_argument("--force-range", type=float, nargs=2, default=(0.05, 2.0),
                        metavar=("LO", "HI"), help="forces N (default 0.05 2)")
    parser.add_argument("--v-final", type=float, default=0.1,
                        help="bow speed after the attack m/s (default 0.1)")
    parser.add_argument("--duration", type=float, default=0.0,
                        help="s per run (default v_final / smallest a + 0.2 s)")
    parser.add_argument("--out", type=OutputPath,
                        help="output directory (default guettler_out/<preset>_b<beta>)")
    add_model_arguments(parser)
    add_engine_arguments(parser)


def _config(args):
    from bowsim_core.analysis.guettler_map import GuettlerConfig
    from bowsim_core.model.params import ModelParams

    base = ModelParams.from_yaml(args.params) if args.params else None
    return GuettlerConfig.from_preset(
        args.preset, args.beta, n_a=args.n_a, a=tuple(args.a_range), n_force=args.n_force,
        force=tuple(args.force_range), v_final=args.v_final, duration=args.duration,
        forward_slip=args.forward_slip == "on", base=base)


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def summarize(d) -> dict:
    """Return the counts, wedge fits and transient statistics of a diagram."""
    import numpy as np

    from bowsim_core.analysis.guettler import KINDS
    from bowsim_core.analysis.guettler_map import ACCEPT_S

    t = d.grid("time_s")
    kinds = [r["kind"] for r in d.rows]
    reached = t[np.isfinite(t)]
    return {"config": {k: d.metadata["config"][k] for k in ("preset", "beta", "v_final",
                                                           "duration")},
            "n_cells": len(d.rows), "perfect": int(d.perfect.sum()),
            "reached": int(np.sum(d.grid("reached") == 1)),
            **{f"within_{1e3 * s:.0f}ms": int(np.sum(t <= s)) for s in ACCEPT_S},
            "kinds": {k: kinds.count(k) for k in KINDS if kinds.count(k)},
            "time_ms_min": _num(1e3 * reached.min()) if reached.size else None,
            "time_ms_median": _num(1e3 * np.median(reached)) if reached.size else None,
            "settled": {g: [r["regime"] for r in d.rows].count(g)
                        for g in sorted({r["regime"] for r in d.rows})},
            "perfect_per_a": [int(n) for n in d.perfect.sum(axis=1)],
            "wedge": {name: _fit(f) for name, f in (d.wedge() | {
                "prolonged": d.prolonged_edge()}).items()}}


def _fit(f) -> dict:
    return {"k_through_origin_Ns2_per_m": _num(f.k), "rms_N": _num(f.rms),
            "k_free": _num(f.k_free), "intercept_N": _num(f.c), "power": _num(f.power),
            "n": f.n}


def _markdown(s: dict, name: str) -> str:
    w = s["wedge"]

    def fit(e):
        f = w[e]
        if not f["n"]:
            return f"{e} edge: none"
        free = (f"; free fit F = {f['k_free']:.3g}·a {f['intercept_N']:+.3g} N; power law "
                f"F ∝ a^{f['power']:.2f}" if f["k_free"] is not None else "")
        return (f"{e} edge: F = {f['k_through_origin_Ns2_per_m']:.3g}·a (RMS "
                f"{f['rms_N']:.3g} N, {f['n']} columns){free}")

    return "\n".join([
        f"## {name}: β = {s['config']['beta']:g}, v_final = {s['config']['v_final']:g} m/s, "
        f"{s['config']['duration']:.3g} s runs", "",
        f"* cells {s['n_cells']}; perfect {s['perfect']}; Helmholtz reached {s['reached']}; "
        f"within 50 ms {s['within_50ms']}, within 90 ms {s['within_90ms']}",
        "* kinds: " + ", ".join(f"{k} {v}" for k, v in s["kinds"].items()),
        f"* time to Helmholtz motion where reached: min {_ms(s['time_ms_min'])}, median "
        f"{_ms(s['time_ms_median'])}",
        "* settled (§14, after the slowest attack): "
        + ", ".join(f"{k} {v}" for k, v in s["settled"].items()),
        f"* perfect attacks, {fit('lower')}", f"* perfect attacks, {fit('upper')}",
        f"* onset of prolonged periods (smallest F per a with kind prolonged or both), "
        f"{fit('prolonged')}", ""])


def _ms(x: float | None) -> str:
    return "—" if x is None else f"{x:.0f} ms"


def _report(d, out: Path, name: str, wall: float | None = None) -> None:
    from bowsim_core.analysis.guettler_plot import plot_diagram

    paths = plot_diagram(d, out / "guettler", name=name)
    s = summarize(d) | ({"wall_s": wall} if wall is not None else {})
    write_text(out / "summary.json", json.dumps(s, indent=1) + "\n")
    write_text(out / "summary.md", _markdown(s, name))
    print(_markdown(s, name))
    print("wrote " + ", ".join(str(p) for p in [out / "diagram.csv", *paths,
                                                 out / "summary.md"]))


def run(args) -> int:
    """Entry point of ``bowsim guettler``; returns the exit code."""
    from bowsim_core.analysis.guettler_map import load_diagram, run_diagram
    from bowsim_core.analysis.guettler_plot import plot_compare

    if args.plot:
        d = load_diagram(args.plot)
        _report(d, Path(args.plot), d.metadata["config"]["preset"] or Path(args.plot).name)
        return 0
    if args.compare:
        a, b = (load_diagram(p) for p in args.compare)
        names = tuple(Path(p).name for p in args.compare)
        stem = Path(args.out or args.compare[1]) / f"compare_{names[0]}"
        paths = plot_compare(a, b, stem, names=names)
        diff = int((a.perfect != b.perfect).sum()) if a.perfect.shape == b.perfect.shape else None
        for d, name in zip((a, b), names, strict=True):
            print(_markdown(summarize(d), name))
        print(f"cells whose 'perfect' differs: {diff}")
        print("\n".join(str(p) for p in paths))
        return 0
    cfg = _config(args)
    out = Path(args.out) if args.out else DEFAULT_OUT / f"{args.preset}_b{args.beta:g}"
    resume_command = args.command_line + ("" if args.resume else " --resume")
    d, wall = run_from_cli(out, args.resume,
                           lambda: run_diagram(cfg, out, resume=args.resume,
                                               **engine_options(args)), resume_command)
    if not d.complete:
        print(f"{len(d.rows)} of {len(cfg.cells)} cells stored in {out}; continue with: "
              f"{resume_command}")
        return 0
    _report(d, out, args.preset, wall)
    return 0
