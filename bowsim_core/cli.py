"""The `bowsim` command: one entry point, one module per subcommand.

Each subcommand module provides ``build_parser(parser)`` (adds its arguments to the given
``argparse.ArgumentParser``) and ``run(args) -> int``. Modules are imported only when their
subcommand runs, so ``bowsim --help`` stays fast. Path arguments are declared with
``type=InputPath`` / ``type=OutputPath`` (:mod:`bowsim_core.outputs`); an output that is one
of the inputs is refused here, for every subcommand, with one line and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from bowsim_core.outputs import OutputError, check_outputs

# subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "admittance": ("bowsim_core.admittance_cli", "fit body tables to FRFs (6.3), plot |Y|"),
    "compare": ("bowsim_core.compare", "compare a run with a high-speed-video trace or a run"),
    "recover": ("bowsim_core.mcap_io", "rewrite a damaged .mcap run keeping every complete chunk"),
    "rrd": ("bowsim_core.viz", "convert a recorded .mcap run to a Rerun .rrd (bowsim layout)"),
    "schelleng": ("bowsim_core.schelleng_cli", "Schelleng-map sweeps, figures, seed maps M1-M5"),
    "seed-case": ("bowsim_core.seed_cases", "the seed's reference cases: dual polarisation, hair"),
}


def main(argv: list[str] | None = None) -> int:
    """Run ``bowsim <subcommand> ...``; returns the process exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    top = argparse.ArgumentParser(
        prog="bowsim",
        description="bowsim: time-domain simulation of the bowed cello string.",
        epilog="Run 'bowsim <subcommand> --help' for the options of one subcommand.",
    )
    names = sorted(SUBCOMMANDS)
    top.add_argument("subcommand", choices=names, metavar="subcommand",
                     help="; ".join(f"{n}: {SUBCOMMANDS[n][1]}" for n in names))
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in SUBCOMMANDS:
        top.parse_args(argv[:1])  # prints help or the "invalid choice" error and exits
        return 0
    name, rest = argv[0], argv[1:]
    module = importlib.import_module(SUBCOMMANDS[name][0])
    parser = argparse.ArgumentParser(prog=f"bowsim {name}", description=SUBCOMMANDS[name][1])
    module.build_parser(parser)
    args = parser.parse_args(rest)
    try:
        check_outputs(args)
    except OutputError as exc:
        print(f"bowsim {name}: error: {exc}", file=sys.stderr)
        return 2
    return int(module.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
