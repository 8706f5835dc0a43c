"""Exceptions of bowsim_core, and how messages show values, ranges and counts.

Both exceptions subclass ValueError, so generic callers can catch that. Messages show a real
number (Python or numpy) as a number with ``DIGITS`` significant digits (:func:`show`), an
interval as an interval (:func:`interval`) and a count with its noun in the right number
(:func:`plural`).
"""

from __future__ import annotations

import math
import numbers
import re

import numpy as np

DIGITS = 4
"""Significant digits of a number in a message (more where needed, see :func:`show`)."""
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def show(value: object, avoid: str = "") -> str:
    """``value`` as a message shows it.

    :param value: a real number (``DIGITS`` significant digits, or all of its integer part;
        ``np.float64(0.395)`` as ``0.395``), an integer, a bool, a tuple or list of such
        (element-wise), or anything else (its ``repr``, e.g. a string in quotes).
    :param avoid: text the number is shown beside, e.g. the allowed range: a number is given
        more digits until it no longer reads as one of the numbers in it that it differs from
        (``0.09999962`` beside ``[0.1, 0.5)``, not ``0.1``).
    """
    if isinstance(value, bool | np.bool_):
        return str(bool(value)).lower()
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        v = float(value)
        near = {t for t in _NUMBER.findall(avoid) if float(t) != v}
        whole = len(str(int(abs(v)))) if math.isfinite(v) and abs(v) < 1e15 else 0
        for digits in range(max(DIGITS, whole), 18):  # 31500, not 3.15e+04
            text = f"{v:.{digits}g}"
            if text not in near:
                return text
        return repr(v)
    if isinstance(value, tuple | list):
        items = ", ".join(show(v, avoid) for v in value)
        return f"({items})" if isinstance(value, tuple) else f"[{items}]"
    return repr(value)


def interval(lo: float | None, hi: float | None, lo_open: bool = True,
             hi_open: bool = True, unit: str = "") -> str:
    """Return an interval as messages write it, e.g. ``"[0.0174, 0.5)"`` or ``"(0, inf) s"``.

    :param lo: lower end, or None for -inf (always open); :param hi: upper end, or None for
        inf (always open); :param unit: appended after a space.
    """
    left = "(" if lo_open or lo is None else "["
    right = ")" if hi_open or hi is None else "]"
    lo_s = "-inf" if lo is None else show(lo)
    hi_s = "inf" if hi is None else show(hi)
    return f"{left}{lo_s}, {hi_s}{right}" + (f" {unit}" if unit else "")


def plural(n: int, noun: str, nouns: str | None = None) -> str:
    """``"1 window"``, ``"3 windows"``; ``nouns`` for nouns not made plural by an ``s``."""
    return f"{n} {noun if n == 1 else nouns or noun + 's'}"


class ParameterError(ValueError):
    """An invalid parameter or control value.

    :param field: dotted name of the offending field, e.g. ``"string.Q"`` or ``"beta"``.
    :param value: the rejected value (shown with :func:`show`, beside ``allowed``).
    :param allowed: human-readable allowed range or set, e.g. ``"(0, 0.5)"`` (see
        :func:`interval`).
    :param detail: optional extra explanation appended to the message.
    :param message: full message replacing the default
        ``"<field> = <value> is outside the allowed range <allowed>"`` (e.g. for unknown keys
        or invalid combinations); it must still name the field, the value and what is allowed.
    """

    def __init__(self, field: str, value: object, allowed: str, detail: str = "",
                 message: str | None = None) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        msg = message or f"{field} = {show(value, allowed)} is outside the allowed range {allowed}"
        if detail:
            msg += f": {detail}"
        super().__init__(msg)


class DataFileError(ValueError):
    """A malformed data file (CSV table, YAML parameter file).

    :param path: the file (or ``"<text>"`` for in-memory input).
    :param line: 1-based line number of the offending line, or ``None`` for whole-file errors.
    :param message: what was wrong.
    """

    def __init__(self, path: str, line: int | None, message: str) -> None:
        self.path = str(path)
        self.line = line
        self.message = message
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")
