"""The `bowsim` command: one entry point, one module per subcommand.

Each subcommand module provides ``build_parser(parser)`` (adds its arguments to the given
``argparse.ArgumentParser``) and ``run(args) -> int``. Modules are imported only when their
subcommand runs, so ``bowsim --help`` stays fast. Path arguments are declared with
``type=InputPath`` / ``type=OutputPath`` (:mod:`bowsim_core.io.outputs`); an output that is one
of the inputs is refused here, for every subcommand, with one line and exit code 2.

Design notes: docs/modules.md (`bowsim_core/cli/__init__.py`).
"""

from __future__ import annotations

import argparse
import importlib
import shlex
import sys
from typing import NoReturn

import bowsim_core
from bowsim_core.errors import DataFileError, ParameterError
from bowsim_core.io.outputs import OutputError, check_outputs

# subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "admittance": ("bowsim_core.cli.admittance", "fit body tables to FRFs (6.3), plot |Y|"),
    "compare": ("bowsim_core.cli.compare",
                "compare a run with a high-speed-video trace or a run"),
    "guettler": ("bowsim_core.cli.guettler", "Guettler diagrams: attacks from rest, (a, F) grid"),
    "recover": ("bowsim_core.io.mcap_io",
                "rewrite a damaged .mcap run keeping every complete chunk"),
    "rrd": ("bowsim_core.cli.rrd", "convert a recorded .mcap run to a Rerun .rrd (bowsim layout)"),
    "schelleng": ("bowsim_core.cli.schelleng", "Schelleng-map sweeps, figures, seed maps M1-M5"),
    "seed-case": ("bowsim_core.analysis.seed_cases",
                  "the seed's reference cases: dual polarisation, hair"),
    "track": ("bowsim_core.analysis.video", "track the string in a high-speed video: a trace CSV"),
}


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose usage errors are one line (no usage block), exit 2."""

    def error(self, message: str) -> NoReturn:
        """Exit with code 2 after a one-line usage error naming ``--help``."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def option_names(parser: argparse.ArgumentParser) -> dict[str, str]:
    """Return destination -> longest option string of every option of ``parser`` and its subparsers.

    For example ``{"n_beta": "--n-beta", ...}``.
    """
    out: dict[str, str] = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                out |= option_names(sub)
        elif action.option_strings:
            out[action.dest] = max(action.option_strings, key=len)
    return out


def one_line(message: str, options: dict[str, str]) -> str:
    """Return ``message`` on one line, its leading core field named by the option.

    The leading core field (``"n_beta = 0 ..."``) is named by the option (``"--n-beta = 0 ..."``)
    when ``options`` has it.
    """
    message = " ".join(part.strip() for part in str(message).splitlines() if part.strip())
    field, sep, rest = message.partition(" = ")
    return options[field] + sep + rest if sep and field in options else message


def main(argv: list[str] | None = None) -> int:
    """Run ``bowsim <subcommand> ...``; returns the process exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    top = ArgumentParser(
        prog="bowsim",
        description="bowsim: time-domain simulation of the bowed cello string.",
        epilog="Run 'bowsim <subcommand> --help' for the options of one subcommand.",
    )
    top.add_argument("--version", action="version", version=f"bowsim {bowsim_core.__version__}")
    names = sorted(SUBCOMMANDS)
    top.add_argument("subcommand", choices=names, metavar="subcommand",
                     help="; ".join(f"{n}: {SUBCOMMANDS[n][1]}" for n in names))
    if not argv or argv[0] not in SUBCOMMANDS:
        top.parse_args(argv[:1])  # prints the help, the version or the error and exits
        return 0
    name, rest = argv[0], argv[1:]
    options: dict[str, str] = {}
    try:
        module = importlib.import_module(SUBCOMMANDS[name][0])
        parser = ArgumentParser(prog=f"bowsim {name}", description=SUBCOMMANDS[name][1])
        module.build_parser(parser)
        options = option_names(parser)
        args = parser.parse_args(rest)
        args.command_line = shlex.join(["bowsim", *argv])
        check_outputs(args)
        return int(module.run(args) or 0)
    except (ParameterError, OutputError) as exc:
        code, text = 2, "error: " + one_line(str(exc), options)
    except (DataFileError, OSError) as exc:
        code, text = 1, "error: " + one_line(str(exc), options)
    except KeyboardInterrupt as exc:  # Ctrl-C; a message says what was kept
        code, text = 1, one_line(str(exc), options) or "interrupted"
    print(f"bowsim {name}: {text}", file=sys.stderr)
    return code
