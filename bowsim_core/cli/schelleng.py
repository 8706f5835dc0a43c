"""``bowsim schelleng``: Schelleng-map sweeps, figures and the seed reproduction (spec §15).

Examples::

    bowsim schelleng --preset M2              # 20 x 20 map on all cores -> schelleng_out/M2
    bowsim schelleng --preset M4 --forward-slip off --out maps/M4_fs_off
    bowsim schelleng --preset M2 --n-beta 6 --n-force 6 --duration 0.5
    bowsim schelleng --preset M2 --scheduler tcp://10.0.0.5:8786
    bowsim schelleng --preset M2 --resume              # continue an interrupted sweep
    bowsim schelleng --reproduce all                   # M1..M5: figures + summaries + README table
    bowsim schelleng --compare schelleng_out/M2 schelleng_out/M4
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
from bowsim_core.errors import ParameterError
from bowsim_core.io.outputs import OutputPath, write_text

DEFAULT_OUT = Path("schelleng_out")

BASELINES = {"M2": "M1", "M3": "M2", "M4": "M2", "M5": "M4"}
"""For the reproduction: the map each preset is compared with (seed statements, README)."""

SEED_STATEMENTS = {
    "M1": "rigid body: zero minimum bow force; F_max similar to the flexible body",
    "M2": "flexible (modal) body: a minimum bow force appears; F_max similar to rigid",
    "M3": "dual polarisation: map not much different from the modal body (Fig. 3b vs 2b)",
    "M4": "longitudinal hair: more playable than a rigid bow, and more frequent ALF",
    "M5": "all features: like M4 (stick modes add little), playable range a bit wider",
}


def build_parser(parser: argparse.ArgumentParser) -> None:
    """Add the ``bowsim schelleng`` arguments to ``parser``."""
    from bowsim_core.analysis.schelleng import PRESETS

    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--preset", choices=sorted(PRESETS),
                      help="run one map: " + "; ".join(f"{k}: {v[0]}"
                                                      for k, v in PRESETS.items()))
    what.add_argument("--reproduce", nargs="+", metavar="MAP",
                      help="reproduce the seed's maps (M1..M5 or 'all'): figure, comparison "
                           "with its baseline map and summary per map, plus a README table")
    what.add_argument("--compare", nargs=2, metavar=("DIR_A", "DIR_B"),
                      help="side-by-side and difference plot of two stored maps")
    what.add_argument("--plot", metavar="DIR", help="re-draw the figure of a stored map")
    parser.add_argument("--n-beta", type=int, default=20, help="β values (default 20)")
    parser.add_argument("--n-force", type=int, default=20, help="force values (default 20)")
    parser.add_argument("--duration", type=float, default=1.0, help="s per run (default 1.0)")
    parser.add_argument("--v-b", type=float, default=0.05, help="bow speed m/s (default 0.05)")
    parser.add_argument("--check-halves", action="store_true",
                        help="classifier stationarity check (two halves must agree)")
    parser.add_argument("--out", type=OutputPath,
                        help="output directory (default schelleng_out/<preset>[_fs_off])")
    add_model_arguments(parser)
    add_engine_arguments(parser)


def _config(args, preset: str):
    from bowsim_core.analysis.schelleng import MapConfig
    from bowsim_core.model.params import ModelParams

    base = ModelParams.from_yaml(args.params) if args.params else None
    return MapConfig.from_preset(preset, forward_slip=args.forward_slip == "on",
                                 n_beta=args.n_beta, n_force=args.n_force,
                                 duration=args.duration, v_b=args.v_b,
                                 check_halves=args.check_halves, base=base)


def _map_dir(root: Path, preset: str, args) -> Path:
    return root / (preset + ("_fs_off" if args.forward_slip == "off" else ""))


def _resume_command(args) -> str:
    """Return the command that continues the sweep(s) of ``args``.

    That is the same one, plus ``--resume`` for a single map (a reproduction resumes by itself).
    """
    return args.command_line + (" --resume" if args.preset and not args.resume else "")


def _run_one(args, preset: str, out: Path, resume: bool | None):
    from bowsim_core.analysis.schelleng import load_map, run_map

    cfg = _config(args, preset)
    if resume is None:  # reproduction: reuse a finished map, resume an unfinished one
        resume = (out / "metadata.json").exists()
        if resume and (out / "map.csv").exists():
            smap = load_map(out)
            if cfg.matches(smap.metadata):
                return smap, 0.0
    return run_from_cli(out, resume,
                        lambda: run_map(cfg, out, resume=resume, **engine_options(args)),
                        _resume_command(args))


def summarize(smap, rigid=None) -> dict:
    """Return counts, slopes and per-column bounds of a map (and F_max against the rigid map)."""
    from bowsim_core.analysis.schelleng_bounds import F_MAX_SLOPE_BETA_MAX, analytic_bounds
    from bowsim_core.model.params import ModelParams
    from bowsim_core.model.states import REGIMES

    cfg = smap.metadata["config"]
    b = smap.bounds()
    params = ModelParams.from_dict(cfg["params"])
    curves = analytic_bounds(params, smap.betas, cfg["v_b"])
    rb = rigid.bounds() if rigid is not None else None
    cols = []
    for i, beta in enumerate(smap.betas):
        col = {"beta": float(beta), "j_lo": int(b.j_lo[i]), "j_hi": int(b.j_hi[i]),
               "F_min": _num(b.F_min[i]), "F_max": _num(b.F_max[i]),
               "F_max_hyperbolic": float(curves["F_max_hyperbolic"][i])}
        if "F_min_woodhouse" in curves:
            col["F_min_woodhouse"] = float(curves["F_min_woodhouse"][i])
        if rb is not None:
            col["j_hi_rigid"], col["F_max_rigid"] = int(rb.j_hi[i]), _num(rb.F_max[i])
            col["j_lo_rigid"] = int(rb.j_lo[i])
        cols.append(col)
    out = {"preset": cfg["preset"], "n_cells": len(smap.rows),
           "counts": {r: smap.count(r) for r in REGIMES if smap.count(r)},
           "helmholtz": smap.count("helmholtz"), "alf": smap.count("alf"),
           "f_max_slope": _num(b.f_max_slope.slope), "f_max_slope_columns": b.f_max_slope.n,
           "f_min_slope": _num(b.f_min_slope.slope), "f_min_slope_columns": b.f_min_slope.n,
           "columns": cols}
    if rb is not None:
        both = [c for c in cols if c["beta"] <= F_MAX_SLOPE_BETA_MAX
                and c["F_max"] is not None and c["F_max_rigid"] is not None]
        out["f_max_vs_rigid_within_one_step"] = sum(
            abs(c["j_hi"] - c["j_hi_rigid"]) <= 1 for c in both)
        out["f_max_vs_rigid_columns"] = len(both)
        out["j_lo_below_rigid_minus_one"] = sum(c["j_lo"] < c["j_lo_rigid"] - 1 for c in cols)
    return out


def _num(x) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _fmt(x, spec=".3g") -> str:
    return "—" if x is None else format(x, spec)


def summary_markdown(s: dict, wall_s: float | None = None) -> str:
    """Return the summary of one map as markdown."""
    lines = [f"## {s['preset']}: {SEED_STATEMENTS.get(s['preset'], '')}", "",
             f"* cells: {s['n_cells']}; " + ", ".join(f"{k} {v}" for k, v in s["counts"].items()),
             f"* Helmholtz cells: {s['helmholtz']}; ALF cells: {s['alf']}",
             f"* F_max slope: {_fmt(s['f_max_slope'])} over {s['f_max_slope_columns']} columns "
             "(β ≤ 0.125); F_min slope: "
             f"{_fmt(s['f_min_slope'])} over {s['f_min_slope_columns']} columns"]
    if "f_max_vs_rigid_columns" in s:
        lines.append(f"* F_max vs rigid (M1): j_hi within one grid step in "
                     f"{s['f_max_vs_rigid_within_one_step']} of {s['f_max_vs_rigid_columns']} "
                     f"columns with β ≤ 0.125; columns with j_lo < j_lo,rigid − 1: "
                     f"{s['j_lo_below_rigid_minus_one']}")
    if wall_s:
        lines.append(f"* wall time: {wall_s:.1f} s")
    rigid = "F_max_rigid" in s["columns"][0]
    head = "| β | j_lo | j_hi | F_min [N] | F_max [N] | F_max,hyp [N] |"
    head += " F_min Woodhouse [N] |" if "F_min_woodhouse" in s["columns"][0] else ""
    head += " F_max rigid [N] | j_hi rigid |" if rigid else ""
    lines += ["", head, "|" + "---|" * (head.count("|") - 1)]
    for c in s["columns"]:
        row = (f"| {c['beta']:.4f} | {c['j_lo']} | {c['j_hi']} | {_fmt(c['F_min'])} | "
               f"{_fmt(c['F_max'])} | {c['F_max_hyperbolic']:.3g} |")
        if "F_min_woodhouse" in c:
            row += f" {c['F_min_woodhouse']:.3g} |"
        if rigid:
            row += f" {_fmt(c['F_max_rigid'])} | {c['j_hi_rigid']} |"
        lines.append(row)
    return "\n".join(lines) + "\n"


def _reproduce(args) -> int:
    from bowsim_core.analysis.schelleng import PRESETS
    from bowsim_core.analysis.schelleng_plot import plot_compare, plot_map

    names = sorted(PRESETS) if args.reproduce == ["all"] else args.reproduce
    bad = [n for n in names if n not in PRESETS]
    if bad:
        raise ParameterError("--reproduce", bad[0], "the known maps",
                             message=f"--reproduce {bad[0]!r} is not a known map; the known "
                             f"maps are {', '.join(sorted(PRESETS))} (or 'all')")
    root = Path(args.out or DEFAULT_OUT)
    needed = sorted(set(names) | {"M1"} | {BASELINES[n] for n in names if n in BASELINES})
    maps, walls = {}, {}
    for name in needed:
        out = _map_dir(root, name, args)
        maps[name], walls[name] = _run_one(args, name, out, None)
        if not maps[name].complete:
            print(f"{name}: {len(maps[name].rows)} cells done (--max-cells); continue with: "
                  f"{_resume_command(args)}")
            return 0
    table = ["| map | configuration | seed says | Helmholtz | ALF | F_max slope | F_min slope "
             "| F_max vs rigid (±1 step) | baseline: changed labels |", "|---" * 9 + "|"]
    for name in needed:  # the requested maps and the baselines they are compared with
        out = _map_dir(root, name, args)
        smap = maps[name]
        s = summarize(smap, maps["M1"] if name != "M1" else None)
        s["wall_s"] = walls[name] or None
        plot_map(smap, out / "schelleng", name=name)
        changed = ""
        if name in BASELINES:
            base = maps[BASELINES[name]]
            plot_compare(base, smap, out / f"compare_{BASELINES[name]}",
                         names=(BASELINES[name], name))
            diff = int((base.codes != smap.codes).sum())
            s["changed_vs_baseline"] = {"baseline": BASELINES[name], "cells": diff}
            changed = f"{diff} vs {BASELINES[name]}"
        write_text(out / "summary.json", json.dumps(s, indent=1) + "\n")
        write_text(out / "summary.md", summary_markdown(s, walls[name]))
        print(summary_markdown(s, walls[name]))
        rig = (f"{s['f_max_vs_rigid_within_one_step']}/{s['f_max_vs_rigid_columns']}"
               if "f_max_vs_rigid_columns" in s else "—")
        table.append(f"| {name} | {PRESETS[name][0]} | {SEED_STATEMENTS[name]} | "
                     f"{s['helmholtz']} | {s['alf']} | {_fmt(s['f_max_slope'], '.2f')} | "
                     f"{_fmt(s['f_min_slope'], '.2f')} | {rig} | {changed or '—'} |")
    report = root / ("reproduce.md" if args.forward_slip == "on" else "reproduce_fs_off.md")
    write_text(report, "\n".join(table) + "\n")
    print("\n".join(table))
    print(f"wrote {report} and per-map figures and summaries under {root}")
    return 0


def run(args) -> int:
    """Entry point of ``bowsim schelleng``; returns the exit code."""
    from bowsim_core.analysis.schelleng import load_map
    from bowsim_core.analysis.schelleng_plot import plot_compare, plot_map

    if args.reproduce:
        return _reproduce(args)
    if args.compare:
        a, b = (load_map(d) for d in args.compare)
        stem = Path(args.out or args.compare[1]) / f"compare_{Path(args.compare[0]).name}"
        paths = plot_compare(a, b, stem, names=tuple(Path(d).name for d in args.compare))
        print("\n".join(str(p) for p in paths))
        return 0
    if args.plot:
        smap = load_map(args.plot)
        paths = plot_map(smap, Path(args.plot) / "schelleng")
        print("\n".join(str(p) for p in paths))
        return 0
    out = Path(args.out) if args.out else _map_dir(DEFAULT_OUT, args.preset, args)
    smap, wall = _run_one(args, args.preset, out, args.resume)
    if not smap.complete:
        print(f"{len(smap.rows)} of {smap.betas.size * smap.forces.size} cells stored in {out};"
              f" continue with: {_resume_command(args)}")
        return 0
    paths = plot_map(smap, out / "schelleng", name=args.preset)
    s = summarize(smap)
    write_text(out / "summary.json", json.dumps(s | {"wall_s": wall}, indent=1) + "\n")
    write_text(out / "summary.md", summary_markdown(s, wall))
    print(summary_markdown(s, wall))
    print("wrote " + ", ".join(str(p) for p in [out / "map.csv", *paths, out / "summary.md"]))
    return 0
