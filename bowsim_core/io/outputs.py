"""Files that bowsim commands write: never one of their inputs, never left half-written.

* Command-line arguments are declared with ``type=InputPath`` or ``type=OutputPath``;
  :func:`check_outputs` (run by :mod:`bowsim_core.cli` before every subcommand) refuses an
  output that resolves to an input, symlinks and hard links included.
* :func:`atomic_output` yields a temporary path in the final file's folder and renames it over
  the final name only once it is complete (``os.replace``, atomic on POSIX), so a crash
  mid-write leaves the old file or none, never a partial one.
"""

from __future__ import annotations

import argparse
import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


class InputPath(str):
    """A path argument the command reads (``argparse`` ``type=``)."""


class OutputPath(str):
    """A path argument the command writes (``argparse`` ``type=``)."""


class OutputError(ValueError):
    """An output path that would overwrite an input."""


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Return True if ``a`` and ``b`` are the same file (after symlinks; hard links too)."""
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet)
        return os.path.realpath(a) == os.path.realpath(b)


def _marked(args: argparse.Namespace, kind: type) -> list[tuple[str, str]]:
    out = []
    for name, value in vars(args).items():
        for v in value if isinstance(value, (list, tuple)) else (value,):
            if isinstance(v, kind):
                out.append((name, str(v)))
    return out


def check_outputs(args: argparse.Namespace) -> None:
    """Raise :class:`OutputError` if an :class:`OutputPath` argument is an :class:`InputPath` one.

    That is, if it is the same file as one of the :class:`InputPath` arguments.
    """
    inputs = _marked(args, InputPath)
    for out_name, out in _marked(args, OutputPath):
        for in_name, inp in inputs:
            if same_file(out, inp):
                raise OutputError(
                    f"{out_name} {out!r} is the same file as the input {in_name} {inp!r}; "
                    "refusing to overwrite an input, choose another output path")


@contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Write ``path`` through a temporary file next to it.

    Yields the temporary path (hidden, same suffix, so writers that go by the extension
    still work). When the block ends normally the file is synced and renamed over ``path``
    (a symlink is written through to its target); when it raises, the temporary file is
    removed and ``path`` is left as it was.
    """
    final = Path(os.path.realpath(path))
    tmp = final.with_name(f".{final.name}.{secrets.token_hex(4)}.partial{final.suffix}")
    try:
        yield tmp
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, final)
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: str | os.PathLike, text: str) -> None:
    """``Path(path).write_text(text)`` through :func:`atomic_output`."""
    with atomic_output(path) as tmp:
        tmp.write_text(text)
