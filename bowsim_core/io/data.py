"""Modal data tables: the body modes at the bridge (spec §6.5) and the bow-stick modes (§9.3).

CSV format
----------
UTF-8 text, one mode per line, comma-separated, no quoting:

* Lines whose first non-blank character is ``#`` are comments; blank lines are ignored. The
  shipped defaults start with comment lines saying that they are SYNTHETIC.
* The first other line is the header, exactly

  - body table: ``k,name,f_hz,Q,m_kg,theta_deg``
  - stick table: ``n,f_hz,Q,m_kg,theta_deg``

Design notes: docs/modules.md (`bowsim_core/io/data.py`).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from bowsim_core.errors import DataFileError, plural

__all__ = ["ModalTable", "load_body_table", "load_stick_table", "BODY_TABLE", "STICK_TABLE",
           "BODY_HEADER", "STICK_HEADER"]

BODY_HEADER = ("k", "name", "f_hz", "Q", "m_kg", "theta_deg")
STICK_HEADER = ("n", "f_hz", "Q", "m_kg", "theta_deg")
BODY_TABLE = "body_modes_synthetic_v1.csv"
STICK_TABLE = "stick_modes_synthetic_v1.csv"


@dataclass(frozen=True, eq=False)
class ModalTable:
    """A table of modes (read-only float64 arrays, one entry per mode).

    Attributes
    ----------
    index : ndarray of int
        Mode numbers (column ``k`` or ``n``).
    names : tuple of str
        Mode labels (the body's ``name`` column; ``"n<index>"`` for the stick table).
    f_hz, Q, m_kg, theta_deg : ndarray
        Frequency (Hz), quality factor, effective mass (kg) and angle (degrees).
    path : str
        The file read.
    sha256 : str
        Hex SHA-256 of the file's bytes (recorded in run metadata).
    synthetic : bool
        Whether a comment line of the file contains the word SYNTHETIC.
    """

    index: np.ndarray
    names: tuple[str, ...]
    f_hz: np.ndarray
    Q: np.ndarray
    m_kg: np.ndarray
    theta_deg: np.ndarray
    path: str
    sha256: str
    synthetic: bool

    def __len__(self) -> int:
        """Return the number of modes."""
        return int(self.f_hz.size)

    @property
    def theta_rad(self) -> np.ndarray:
        """Mode angles in radians."""
        return np.deg2rad(self.theta_deg)



def parse_number(path, lineno: int, name: str, cell: str) -> float:
    """One numeric CSV cell, or a `DataFileError` naming the file, line, column and value.

    :param path: the file (for the message).
    :param lineno: 1-based line number of the row.
    :param name: the column name.
    :param cell: the cell's text (surrounding blanks are ignored).
    :returns: the finite value.
    """
    text = cell.strip()
    try:
        v = float(text)
    except ValueError:
        raise DataFileError(str(path), lineno, f"{name} = {text!r} is not a number") from None
    if not math.isfinite(v):
        raise DataFileError(str(path), lineno, f"{name} = {text!r} is not finite")
    return v

def data_file(name: str) -> Path:
    """Return the path of a file shipped in ``bowsim_core/data/``."""
    return Path(str(resources.files("bowsim_core") / "data" / name))


def _parse(path: Path, header: tuple[str, ...]) -> ModalTable:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DataFileError(str(path), None, f"cannot read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DataFileError(str(path), None, f"not UTF-8 text ({exc.reason})") from None
    has_name = "name" in header
    seen_header = False
    synthetic = False
    cols: dict[str, list] = {h: [] for h in header}
    first_line: dict[int, int] = {}
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            synthetic = synthetic or "SYNTHETIC" in stripped
            continue
        fields = [x.strip() for x in stripped.split(",")]
        if not seen_header:
            if tuple(fields) != header:
                raise DataFileError(str(path), lineno,
                                    f"header must be {','.join(header)!r}, got {stripped!r}")
            seen_header = True
            continue
        if len(fields) != len(header):
            missing = header[len(fields):] if len(fields) < len(header) else ()
            what = (f"missing {'column' if len(missing) == 1 else 'columns'} "
                    f"{', '.join(missing)}" if missing
                    else plural(len(fields) - len(header), "extra column"))
            raise DataFileError(str(path), lineno,
                                f"{what}: expected {len(header)} values "
                                f"({','.join(header)}), got {len(fields)}")
        row = dict(zip(header, fields, strict=True))
        idx_col = header[0]
        try:
            idx = int(row[idx_col])
        except ValueError:
            raise DataFileError(str(path), lineno, f"{idx_col} = {row[idx_col]!r} is not an "
                                                   "integer") from None
        if idx < 1:
            raise DataFileError(str(path), lineno, f"{idx_col} = {idx} must be >= 1")
        if idx in first_line:
            raise DataFileError(str(path), lineno, f"duplicate {idx_col} = {idx} (first on line "
                                                   f"{first_line[idx]})")
        first_line[idx] = lineno
        cols[idx_col].append(idx)
        if has_name:
            if not row["name"]:
                raise DataFileError(str(path), lineno, "name is empty")
            cols["name"].append(row["name"])
        for key in ("f_hz", "Q", "m_kg", "theta_deg"):
            v = parse_number(path, lineno, key, row[key])
            if key != "theta_deg" and v <= 0.0:
                raise DataFileError(str(path), lineno, f"{key} = {row[key]} must be > 0")
            cols[key].append(v)
    if not seen_header:
        raise DataFileError(str(path), None, f"no header line {','.join(header)!r}")
    if not cols[header[0]]:
        raise DataFileError(str(path), None, "the table has no modes")

    def ro(a, dtype=np.float64):
        arr = np.asarray(a, dtype=dtype)
        arr.setflags(write=False)
        return arr

    index = ro(cols[header[0]], np.int64)
    names = tuple(cols["name"]) if has_name else tuple(f"n{i}" for i in index)
    return ModalTable(index=index, names=names, f_hz=ro(cols["f_hz"]), Q=ro(cols["Q"]),
                      m_kg=ro(cols["m_kg"]), theta_deg=ro(cols["theta_deg"]), path=str(path),
                      sha256=hashlib.sha256(raw).hexdigest(), synthetic=synthetic)


def load_body_table(path: str | Path | None = None) -> ModalTable:
    """Load a body-mode table (header ``k,name,f_hz,Q,m_kg,theta_deg``).

    :param path: CSV file; ``None`` loads the shipped SYNTHETIC 51-mode table (§6.5).
    :raises DataFileError: unreadable or malformed file (with the line number).
    """
    return _parse(Path(path) if path is not None else data_file(BODY_TABLE), BODY_HEADER)


def load_stick_table(path: str | Path | None = None) -> ModalTable:
    """Load a bow-stick mode table (header ``n,f_hz,Q,m_kg,theta_deg``).

    :param path: CSV file; ``None`` loads the shipped SYNTHETIC 14-mode table (§9.3).
    :raises DataFileError: unreadable or malformed file (with the line number).
    """
    return _parse(Path(path) if path is not None else data_file(STICK_TABLE), STICK_HEADER)
