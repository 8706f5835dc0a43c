"""``bowsim admittance``: fit a body table to measured FRFs, plot admittances, make test FRFs.

::

    bowsim admittance fit FRF.csv --modes TABLE.csv -o body.csv [--band LO HI] [--plot fig.png]
    bowsim admittance poles FRF.csv -o modes.csv
    bowsim admittance plot [--table body.csv] [--measured FRF.csv] -o fig.png
    bowsim admittance synth [--table body.csv] [--noise 0.01] -o FRF.csv

File formats and the method: ``docs/admittance.md``.
"""

from __future__ import annotations

import argparse

import numpy as np

from bowsim_core.analysis import admittance as adm
from bowsim_core.errors import ParameterError
from bowsim_core.io.data import load_body_table
from bowsim_core.io.outputs import InputPath, OutputPath


def build_parser(parser: argparse.ArgumentParser) -> None:
    """Add the ``fit``, ``poles``, ``plot`` and ``synth`` actions."""
    sub = parser.add_subparsers(dest="action", required=True, metavar="action")

    fit = sub.add_parser("fit", help="fit masses and angles at fixed f and Q (spec 6.3); "
                                     "write a body table")
    fit.add_argument("frf", type=InputPath,
                     help="measured FRF (.csv or .npz, see docs/admittance.md)")
    fit.add_argument("--modes", type=InputPath,
                     help="CSV with columns f_hz and Q (a body table works); "
                          "default: poles from conductance peaks (see 'poles')")
    fit.add_argument("-o", "--output", type=OutputPath, required=True,
                     help="body table CSV to write")
    _band_arg(fit)
    fit.add_argument("--fixture-cutoff", type=float, default=adm.FIXTURE_CUTOFF_HZ,
                     metavar="HZ", help="drop modes below this frequency [Hz] "
                                        "(default %(default)g)")
    fit.add_argument("--plot", action="append", type=OutputPath, default=[], metavar="FIG",
                     help="also plot measurement vs reconstruction (.png/.svg; repeatable)")

    poles = sub.add_parser("poles", help="starter f_k, Q_k from conductance peaks")
    poles.add_argument("frf", type=InputPath, help="measured FRF (.csv or .npz)")
    poles.add_argument("-o", "--output", type=OutputPath, required=True,
                       help="mode list CSV to write")
    _band_arg(poles)
    poles.add_argument("--min-prominence", type=float, default=0.1,
                       help="peak prominence as a fraction of its height (default %(default)g)")

    plot = sub.add_parser("plot", help="|Y| in dB re 1 s/kg, three panels (seed Fig. 1)")
    plot.add_argument("--table", type=InputPath,
                      help="body table CSV (default: the built-in table, "
                           "unless only --measured is given)")
    plot.add_argument("--measured", type=InputPath,
                      help="measured FRF (.csv or .npz), drawn solid")
    plot.add_argument("-o", "--output", action="append", type=OutputPath, required=True,
                      metavar="FIG",
                      help=".png or .svg (repeatable)")

    synth = sub.add_parser("synth", help="write the Eq. (1') FRF of a table, with optional noise")
    synth.add_argument("--table", type=InputPath,
                       help="body table CSV (default: the built-in table)")
    synth.add_argument("-o", "--output", type=OutputPath, required=True,
                       help="FRF file to write (.csv or .npz)")
    synth.add_argument("--f-min", type=float, default=2.0, help="[Hz] (default %(default)g)")
    synth.add_argument("--f-max", type=float, default=8000.0, help="[Hz] (default %(default)g)")
    synth.add_argument("--df", type=float, default=0.5, help="spacing [Hz] (default %(default)g)")
    synth.add_argument("--noise", type=float, default=0.0,
                       help="rms relative complex noise (default %(default)g)")
    synth.add_argument("--seed", type=int, default=0, help="noise seed (default %(default)d)")


def _band_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--band", nargs=2, type=float, metavar=("LO", "HI"),
                   help="trusted band [Hz] (default: the whole file)")


def run(args: argparse.Namespace) -> int:
    """Run one action (a bad file or parameter ends in one line, see bowsim_core.cli)."""
    return {"fit": _fit, "poles": _poles, "plot": _plot, "synth": _synth}[args.action](args)


def _fit(args: argparse.Namespace) -> int:
    frf = adm.load_frf(args.frf)
    if args.modes:
        names, f_k, Q_k = adm.load_mode_list(args.modes)
        origin = f"modes from {args.modes}"
    else:
        f_k, Q_k = adm.identify_poles(frf, args.band)
        names = None
        origin = f"{f_k.size} modes from conductance peaks (bowsim admittance poles)"
    result = adm.fit_modal_table(frf, f_k, Q_k, names=names, band=args.band,
                                 fixture_cutoff_hz=args.fixture_cutoff)
    adm.write_body_table(args.output, result.table, [origin] + result.provenance())
    for fig in args.plot:
        adm.plot_admittance(fig, result.table, frf, title=f"{args.frf}: fit")
    print(f"wrote {args.output}: {len(result.table.names)} modes "
          f"({len(result.dropped)} dropped); misfit "
          + ", ".join(f"Y_{c} {result.misfit[c]:.4f}" for c in adm.COMPONENTS))
    return 0


def _poles(args: argparse.Namespace) -> int:
    frf = adm.load_frf(args.frf)
    f_k, Q_k = adm.identify_poles(frf, args.band, args.min_prominence)
    adm.write_mode_list(args.output, f_k, Q_k, [
        f"starter poles from conductance peaks of Re(Y_xx+Y_yy) in {args.frf}",
        "half-power Q; overlapping modes merge: check before fitting"])
    print(f"wrote {args.output}: {f_k.size} modes")
    return 0


def _plot(args: argparse.Namespace) -> int:
    measured = adm.load_frf(args.measured) if args.measured else None
    table = None
    if args.table or measured is None:
        table = load_body_table(args.table)
    for out in args.output:
        adm.plot_admittance(out, table, measured)
        print(f"wrote {out}")
    return 0


def _synth(args: argparse.Namespace) -> int:
    if not (0 < args.f_min < args.f_max and args.df > 0):
        raise ParameterError("--f-min/--f-max/--df", (args.f_min, args.f_max, args.df),
                                 "0 < f_min < f_max and df > 0")
    table = load_body_table(args.table)
    f = np.arange(args.f_min, args.f_max + 0.5 * args.df, args.df)
    frf = adm.table_frf(table, f, noise=args.noise, seed=args.seed)
    adm.write_frf(args.output, frf, [
        f"Eq. (1') admittances of {args.table or 'the built-in body table'}",
        f"noise {args.noise:g} rms relative complex, seed {args.seed}"])
    print(f"wrote {args.output}: {f.size} points")
    return 0
