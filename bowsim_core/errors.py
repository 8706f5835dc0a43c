"""Exceptions of bowsim_core. Both subclass ValueError, so generic callers can catch that."""

from __future__ import annotations


class ParameterError(ValueError):
    """An invalid parameter or control value.

    :param field: dotted name of the offending field, e.g. ``"string.Q"`` or ``"beta"``.
    :param value: the rejected value.
    :param allowed: human-readable allowed range or set, e.g. ``"(0, 0.5)"``.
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
        msg = message or f"{field} = {value!r} is outside the allowed range {allowed}"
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
