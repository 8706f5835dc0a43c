"""Schelleng-map sweeps (spec §15.1): β × F grids of simulated runs, classified by §14.

Python API::

    from bowsim_core.analysis.schelleng import MapConfig, run_map, load_map
    cfg = MapConfig.from_preset("M2", forward_slip=True, n_beta=20, n_force=20, duration=1.0)
    smap = run_map(cfg, "maps/M2")            # all local cores, progress bar with ETA
    smap.codes                                # (n_beta, n_force) regime codes
    smap.bounds()                             # F_min/F_max/j_lo/j_hi and slopes (§15.2)

Execution and storage are `bowsim_core.analysis.sweep`'s (a local pool or Dask; ``metadata.json``,
``cells.csv`` as cells finish, ``resume=True``); the complete table is ``map.csv``.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Sequence

import numpy as np

from bowsim_core.analysis import classifier, sweep
from bowsim_core.analysis.schelleng_bounds import GridBounds, extract_bounds
from bowsim_core.errors import ParameterError
from bowsim_core.model.params import BETA_ALLOWED, ModelParams, beta_ok
from bowsim_core.model.states import REGIME_CODE

__all__ = [
    "COLUMNS",
    "PRESETS",
    "MapConfig",
    "SchellengMap",
    "beta_grid",
    "force_grid",
    "load_map",
    "run_cells",
    "run_map",
    "shortest_duration",
]

FORMAT = "bowsim-schelleng-1"

PRESETS: dict[str, tuple[str, dict]] = {
    "M1": ("rigid body", {"body": "rigid"}),
    "M2": ("modal_1d body", {"body": "modal_1d"}),
    "M3": ("modal_2d body + dual polarisation",
           {"body": "modal_2d", "dual_polarization": True}),
    "M4": ("modal_1d body + longitudinal hair (rigid frog and tip), dual off",
           {"body": "modal_1d", "hair_longitudinal": True}),
    "M5": ("modal_2d body + dual polarisation + longitudinal hair + stick modes",
           {"body": "modal_2d", "dual_polarization": True, "hair_longitudinal": True,
            "stick_modes": True}),
}
"""The seed's maps (spec §15.1): name -> (description, Features overrides). Torsion and
bending stiffness are on in every map; features not named keep their off state."""

_MAP_OFF = {"body": "rigid", "dual_polarization": False, "hair_transverse": None,
            "hair_longitudinal": False, "stick_modes": False}

COLUMNS = ("i", "j", "beta", "F", "regime", "code", "q", "k", "d", "rho", "m", "confidence",
           "F_eff_max", "F_eff_min", "V_bEff_min", "V_bEff_max", "F_br_max")
"""Columns of the per-cell table (spec §15.1): grid indices, β, F [N], the §14 label and its
features, and over the classified window the extremes of F_eff [N] and V_bEff [m/s] and the
largest |F_br,X| [N] (a growth check)."""
_STR_COLUMNS = frozenset({"regime"})
TABLE = sweep.Table(COLUMNS, frozenset({"i", "j", "code", "m"}), _STR_COLUMNS,
                    lambda row: "" if row["regime"] in REGIME_CODE
                    else f"unknown regime {row['regime']!r}")
"""The per-cell CSV (`bowsim_core.analysis.sweep.Table`)."""


def preset_params(name: str, forward_slip: bool = True,
                  base: ModelParams | None = None) -> ModelParams:
    """Return the model of seed map ``name`` (M1…M5, spec §15.1) on ``base``.

    ``base`` is the default parameters when None.
    """
    if name not in PRESETS:
        raise ParameterError("preset", name, "one of " + ", ".join(PRESETS))
    base = ModelParams() if base is None else base
    features = dataclasses.replace(base.features, **(_MAP_OFF | PRESETS[name][1]),
                                   torsion=True, bending_stiffness=True,
                                   forward_slip=bool(forward_slip))
    return dataclasses.replace(base, features=features)


def beta_grid(n: int = 20, lo: float = 0.02, hi: float = 0.2) -> np.ndarray:
    """Log-spaced β values lo·(hi/lo)^{i/(n−1)} (spec §15.1: 0.02·10^{i/19}, i = 0…19)."""
    return log_grid("n_beta", n, lo, hi)


def force_grid(n: int = 20, lo: float = 0.1, hi: float = 2.5) -> np.ndarray:
    """Log-spaced forces lo·(hi/lo)^{j/(n−1)} [N] (spec §15.1: 0.1·25^{j/19}, j = 0…19)."""
    return log_grid("n_force", n, lo, hi)


def log_grid(name: str, n: int, lo: float, hi: float) -> np.ndarray:
    """Return n log-spaced values lo·(hi/lo)^{k/(n−1)}.

    Raises ParameterError naming ``name`` if n < 1.
    """
    if int(n) != n or n < 1:
        raise ParameterError(name, n, "integers >= 1")
    if n == 1:
        return np.array([float(lo)])
    return lo * (hi / lo) ** (np.arange(n) / (n - 1))


def shortest_duration(params: ModelParams) -> float:
    """Shortest run [s] whose classified window (its last 0.4) the classifier accepts."""
    need = classifier.min_window(params.numerics.fs, params.string.f0)
    return (math.ceil(need / classifier.RUN_WINDOW_FRACTION) + 1) / params.numerics.fs


@dataclasses.dataclass(frozen=True)
class MapConfig:
    """One Schelleng map: a model, a β × F grid and the run protocol (spec §15.1).

    Attributes
    ----------
    params : ModelParams
        The model (features included).
    betas, forces : tuple of float
        Grid values, increasing; forces in N.
    v_b : float
        Bow speed [m/s].
    duration : float
        Seconds per run; the last 0.4 of each run is classified.
    check_halves : bool
        Classifier stationarity check (§14).
    preset : str
        Preset name (M1…M5) or "" for a custom configuration.
    """

    params: ModelParams
    betas: tuple[float, ...]
    forces: tuple[float, ...]
    v_b: float = 0.05
    duration: float = 1.0
    check_halves: bool = False
    preset: str = ""
    FORMAT = FORMAT

    def __post_init__(self) -> None:
        """Check the grids (increasing, β allowed, forces >= 0 N), v_b and the duration."""
        for name in ("betas", "forces"):
            vals = np.asarray(getattr(self, name), float)
            if vals.ndim != 1 or vals.size == 0 or not np.all(np.isfinite(vals)):
                raise ParameterError(name, getattr(self, name), "a non-empty list of numbers")
            if np.any(np.diff(vals) <= 0):
                raise ParameterError(name, tuple(vals), "strictly increasing values")
            object.__setattr__(self, name, tuple(float(v) for v in vals))
        if not all(beta_ok(b) for b in self.betas):
            raise ParameterError("betas", self.betas, f"values in {BETA_ALLOWED}")
        if not all(f >= 0 for f in self.forces):
            raise ParameterError("forces", self.forces, "values >= 0 N")
        if not (math.isfinite(self.v_b) and self.v_b > 0):
            raise ParameterError("v_b", self.v_b, "(0, inf) m/s")
        shortest = shortest_duration(self.params)
        if not (math.isfinite(self.duration) and self.duration >= shortest):
            raise ParameterError("duration", self.duration, f"[{shortest:.3g}, inf) s")

    @classmethod
    def from_preset(cls, name: str, *, forward_slip: bool = True, n_beta: int = 20,
               n_force: int = 20, duration: float = 1.0, v_b: float = 0.05,
               check_halves: bool = False, base: ModelParams | None = None) -> MapConfig:
        """Return a seed map M1…M5 (spec §15.1) on the log grid of §15.1 (or a coarser one)."""
        return cls(preset_params(name, forward_slip, base), tuple(beta_grid(n_beta)),
                   tuple(force_grid(n_force)), v_b, duration, check_halves, name)

    @property
    def cells(self) -> list[tuple[int, int]]:
        """All (i, j) grid indices, β-major."""
        return [(i, j) for i in range(len(self.betas)) for j in range(len(self.forces))]

    def identity(self) -> dict:
        """Everything that determines the table (compared on resume)."""
        return {
            "preset": self.preset,
            "params": self.params.to_dict(),
            "betas": list(self.betas),
            "forces": list(self.forces),
            "v_b": self.v_b,
            "duration": self.duration,
            "check_halves": self.check_halves,
        }

    def matches(self, metadata: dict) -> bool:
        """Whether a stored sweep's ``metadata.json`` describes this configuration."""
        return sweep.matches(self, metadata)


def _model_constants(params: ModelParams) -> dict:
    """f0, Z0, f_s and f_c of a model (for the classifier)."""
    return {"f0": params.string.f0, "Z0": params.string.Z0, "fs": params.numerics.fs,
            "f_c": params.numerics.f_c}


def _run_cell(cfg: MapConfig, consts: dict, sim, i: int, j: int) -> dict:
    """Simulate and classify cell (i, j) with ``sim``, the Simulator of column i."""
    beta, F = cfg.betas[i], cfg.forces[j]
    sim.reset()  # the §11 sawtooth start: identical to simulate(params, duration, v_b, F, beta)
    blk = sim.step(int(round(cfg.duration * sim.fs)), v_b=cfg.v_b, F=F)
    lab = classifier.classify_run(blk.bridge_force_x, blk.state, blk.sample_rate,
                                  consts["f0"], beta, cfg.v_b, consts["f_c"], Z0=consts["Z0"],
                                  check_halves=cfg.check_halves)
    w = slice(lab.window_start, lab.window_end)
    F_eff, V_bEff = blk.effective_force[w], blk.effective_bow_velocity[w]
    return {"beta": beta, "F": F, "regime": lab.regime, "code": lab.code,
            "q": lab.q, "k": lab.k, "d": lab.d, "rho": lab.rho, "m": lab.m,
            "confidence": lab.confidence, "F_eff_max": float(F_eff.max()),
            "F_eff_min": float(F_eff.min()), "V_bEff_min": float(V_bEff.min()),
            "V_bEff_max": float(V_bEff.max()),
            "F_br_max": float(np.abs(blk.bridge_force_x[w]).max())}


def run_cells(cfg: MapConfig, cells: Sequence[tuple[int, int]]) -> list[dict]:
    """Simulate and classify a batch of cells (the unit of work of every engine).

    The reflection functions depend on β only, so one ``Simulator`` is built per β column
    of the batch and reset to the sawtooth start for each force. It runs without the probe
    output, which a cell does not use (`Simulator`'s ``probe``: the rest is the same bit for
    bit).
    """
    from bowsim_core.model.simulator import Simulator

    consts = _model_constants(cfg.params)
    rows, sims = [], {}
    for i, j in cells:
        if i not in sims:
            sims = {i: Simulator(cfg.params, cfg.betas[i], probe=False)}
        rows.append({"i": i, "j": j} | _run_cell(cfg, consts, sims[i], i, j))
    return rows


def _classifier_settings() -> dict:
    names = ("RUN_WINDOW_FRACTION", "FREE_V_B", "CONTINUOUS_SLIP_DUTY", "DECAYED_RMS_FRACTION",
             "MERGE_GAP", "MIN_SLIP", "LAG_MIN", "LAG_MAX", "RHO_MIN", "RHO_DROP", "Q_TOL",
             "K_TOL", "D_LO_BETA", "D_HI_BETA", "D_HI_FC", "RAMAN_ORDERS", "RAMAN_TOL", "Q_LONG",
             "K_ALF")
    return {n: getattr(classifier, n) for n in names}


def run_map(cfg: MapConfig, out_dir: str | os.PathLike | None = None, *,
            workers: int | None = None, scheduler: str | None = None,
            dask_local: bool = False, resume: bool = False, batch: int | None = None,
            max_cells: int | None = None, progress: bool = True,
            on_row: Callable[[dict], None] | None = None) -> SchellengMap:
    """Run (or resume) a Schelleng map on a local pool or Dask.

    It runs `bowsim_core.analysis.sweep.run_sweep`, whose keywords these are; ``map.csv`` is
    written once the map is complete.

    :returns: the map; incomplete (``complete`` False) if ``max_cells`` stopped it early.
    :raises KeyboardInterrupt: on Ctrl-C, with a message saying how many cells are stored.
    """
    warm = dataclasses.replace(cfg, duration=shortest_duration(cfg.params))
    done, meta = sweep.run_sweep(
        cfg, run_cells, TABLE, out_dir, warm=lambda: run_cells(warm, cfg.cells[:1]),
        metadata={"classifier": _classifier_settings()}, desc=f"schelleng {cfg.preset or 'map'}",
        workers=workers, scheduler=scheduler, dask_local=dask_local, resume=resume,
        batch=batch, max_cells=max_cells, progress=progress, on_row=on_row)
    smap = SchellengMap.from_rows(cfg.betas, cfg.forces, done.values(), meta)
    if out_dir is not None and smap.complete:
        smap.write_csv(os.path.join(out_dir, "map.csv"))
    return smap


# --- results ------------------------------------------------------------------------------
@dataclasses.dataclass
class SchellengMap:
    """A (possibly incomplete) labelled map.

    Attributes
    ----------
    betas, forces : ndarray
        The grid (n_β,), (n_F,).
    rows : list of dict
        The table (``COLUMNS``), sorted by (i, j).
    metadata : dict
        The sweep's metadata (``metadata.json``).
    """

    betas: np.ndarray
    forces: np.ndarray
    rows: list[dict]
    metadata: dict

    @classmethod
    def from_rows(cls, betas, forces, rows, metadata) -> SchellengMap:
        """Build a map from its grids, its rows (sorted by (i, j)) and its metadata."""
        return cls(np.asarray(betas, float), np.asarray(forces, float),
                   sorted(rows, key=lambda r: (r["i"], r["j"])), metadata)

    @property
    def complete(self) -> bool:
        """Whether every cell of the grid is present."""
        return len(self.rows) == self.betas.size * self.forces.size

    def grid(self, column: str, fill=math.nan) -> np.ndarray:
        """One column of the table as an (n_β, n_F) array (missing cells = ``fill``)."""
        dtype = object if column in _STR_COLUMNS else float
        g = np.full((self.betas.size, self.forces.size), fill, dtype=dtype)
        for r in self.rows:
            g[r["i"], r["j"]] = r[column]
        return g

    @property
    def codes(self) -> np.ndarray:
        """Regime codes, (n_β, n_F) ints; missing cells are ``unknown``."""
        return self.grid("code", REGIME_CODE["unknown"]).astype(int)

    def count(self, regime: str) -> int:
        """Return the number of cells labelled ``regime``."""
        return sum(1 for r in self.rows if r["regime"] == regime)

    def bounds(self) -> GridBounds:
        """F_min, F_max, j_lo, j_hi and slopes from the labels (spec §15.2)."""
        return extract_bounds(self.codes, self.betas, self.forces)

    def write_csv(self, path: str | os.PathLike) -> None:
        """Write the table (header ``COLUMNS``)."""
        TABLE.write(path, self.rows)


def load_map(out_dir: str | os.PathLike) -> SchellengMap:
    """Load a stored map (``map.csv`` if complete, else the ``cells.csv`` written so far).

    :param out_dir: a directory written by :func:`run_map`.
    :raises DataFileError: missing or malformed files.
    """
    rows, meta, betas, forces = sweep.load_stored(out_dir, TABLE, "map.csv", "Schelleng map",
                                                  ("betas", "forces"))
    return SchellengMap.from_rows(betas, forces, rows, meta)
