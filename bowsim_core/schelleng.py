"""Schelleng-map sweeps (spec §15.1): β × F grids of simulated runs, classified by §14.

Python API::

    from bowsim_core.schelleng import MapConfig, run_map, load_map
    cfg = MapConfig.from_preset("M2", forward_slip=True, n_beta=20, n_force=20, duration=1.0)
    smap = run_map(cfg, "maps/M2")            # all local cores, progress bar with ETA
    smap.codes                                # (n_beta, n_force) regime codes
    smap.bounds()                             # F_min/F_max/j_lo/j_hi and slopes (§15.2)

Execution: local processes (``workers`` defaults to every core), or Dask distributed
(``scheduler="tcp://HOST:PORT"`` for an existing cluster whose workers can import bowsim_core,
or ``dask_local=True`` for a LocalCluster). Each cell is a pure function of the configuration
and its (β, F), so every engine gives the same table.

Storage (``out_dir``): ``metadata.json`` (all parameters, the grid, versions) is written first;
``cells.csv`` gets one line per cell as each batch finishes (flushed and fsynced), so an
interrupted sweep resumes with ``resume=True`` and computes only the missing cells; the final
``map.csv`` is the complete table sorted by (i, j). Floats are written with ``repr`` and so
round-trip exactly.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import multiprocessing
import os
import platform
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Generator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

import bowsim_core
from bowsim_core import classifier
from bowsim_core.errors import DataFileError, ParameterError
from bowsim_core.outputs import write_text
from bowsim_core.params import ModelParams
from bowsim_core.schelleng_bounds import GridBounds, extract_bounds
from bowsim_core.states import REGIME_CODE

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
_INT_COLUMNS = {"i", "j", "code", "m"}
_STR_COLUMNS = {"regime"}


def beta_grid(n: int = 20, lo: float = 0.02, hi: float = 0.2) -> np.ndarray:
    """Log-spaced β values lo·(hi/lo)^{i/(n−1)} (spec §15.1: 0.02·10^{i/19}, i = 0…19)."""
    return _log_grid("n_beta", n, lo, hi)


def force_grid(n: int = 20, lo: float = 0.1, hi: float = 2.5) -> np.ndarray:
    """Log-spaced forces lo·(hi/lo)^{j/(n−1)} [N] (spec §15.1: 0.1·25^{j/19}, j = 0…19)."""
    return _log_grid("n_force", n, lo, hi)


def _log_grid(name: str, n: int, lo: float, hi: float) -> np.ndarray:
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

    def __post_init__(self) -> None:
        for name in ("betas", "forces"):
            vals = np.asarray(getattr(self, name), float)
            if vals.ndim != 1 or vals.size == 0 or not np.all(np.isfinite(vals)):
                raise ParameterError(name, getattr(self, name), "a non-empty list of numbers")
            if np.any(np.diff(vals) <= 0):
                raise ParameterError(name, tuple(vals), "strictly increasing values")
            object.__setattr__(self, name, tuple(float(v) for v in vals))
        if not all(0 < b < 0.5 for b in self.betas):
            raise ParameterError("betas", self.betas, "values in (0, 0.5)")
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
        """A seed map M1…M5 (spec §15.1) on the log grid of §15.1 (or a coarser one)."""
        if name not in PRESETS:
            raise ParameterError("preset", name, "one of " + ", ".join(PRESETS))
        base = ModelParams() if base is None else base
        features = dataclasses.replace(base.features, **(_MAP_OFF | PRESETS[name][1]),
                                       torsion=True, bending_stiffness=True,
                                       forward_slip=bool(forward_slip))
        params = dataclasses.replace(base, features=features)
        return cls(params, tuple(beta_grid(n_beta)), tuple(force_grid(n_force)), v_b,
                   duration, check_halves, name)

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
        return (metadata.get("format") == FORMAT
                and metadata.get("config") == _jsonable(self.identity()))


def _model_constants(params: ModelParams) -> dict:
    """f0, Z0, f_s and f_c of a model (for the classifier)."""
    return {"f0": params.string.f0, "Z0": params.string.Z0, "fs": params.numerics.fs,
            "f_c": params.numerics.f_c}


def _run_cell(cfg: MapConfig, consts: dict, sim, i: int, j: int) -> dict:
    """Simulate and classify cell (i, j) with ``sim``, the Simulator of column i."""
    beta, F = cfg.betas[i], cfg.forces[j]
    sim.reset()  # the §11 sawtooth start: identical to simulate(params, duration, v_b, F, beta)
    blk = sim.step(int(round(cfg.duration * sim.fs)), cfg.v_b, F)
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
    of the batch and reset to the sawtooth start for each force.
    """
    from bowsim_core.simulator import Simulator

    consts = _model_constants(cfg.params)
    rows, sims = [], {}
    for i, j in cells:
        if i not in sims:
            sims = {i: Simulator(cfg.params, cfg.betas[i])}
        rows.append({"i": i, "j": j} | _run_cell(cfg, consts, sims[i], i, j))
    return rows


def _batches(cells: list, batch: int) -> list[list]:
    """Tasks of at most ``batch`` cells, each within one β column (one filter design)."""
    columns: dict[int, list] = {}
    for c in cells:
        columns.setdefault(c[0], []).append(c)
    out = []
    for col in columns.values():
        n_chunks = -(-len(col) // batch)
        out += [[(int(i), int(j)) for i, j in part]
                for part in np.array_split(np.array(col), n_chunks)]
    return out


# --- storage ------------------------------------------------------------------------------
def _versions() -> dict:
    import numba
    import scipy

    def git(*args: str) -> str:
        try:
            return subprocess.run(["git", *args], capture_output=True, text=True, timeout=5,
                                  cwd=Path(bowsim_core.__file__).parent).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    rev = git("rev-parse", "HEAD")
    dirty = bool(git("status", "--porcelain", "--untracked-files=no")) if rev else None
    return {"bowsim": bowsim_core.__version__, "git_revision": rev or "unknown",
            "git_dirty": dirty,
            "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "scipy": scipy.__version__}


def _classifier_settings() -> dict:
    names = ("RUN_WINDOW_FRACTION", "FREE_V_B", "CONTINUOUS_SLIP_DUTY", "DECAYED_RMS_FRACTION",
             "MERGE_GAP", "MIN_SLIP", "LAG_MIN", "LAG_MAX", "RHO_MIN", "RHO_DROP", "Q_TOL",
             "K_TOL", "D_LO_BETA", "D_HI_BETA", "D_HI_FC", "RAMAN_ORDERS", "RAMAN_TOL", "Q_LONG",
             "K_ALF")
    return {n: getattr(classifier, n) for n in names}


def _format_row(row: dict) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(
        [row[c] if c in _STR_COLUMNS | _INT_COLUMNS else repr(float(row[c])) for c in COLUMNS])
    return buf.getvalue()


def _parse_rows(path: Path, *, repair: bool) -> list[dict]:
    """Read a cells/map CSV. With ``repair``, an unterminated last line (a write cut short by
    an interruption) is dropped from the file; any other malformed line is an error."""
    text = path.read_text()
    if repair and text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
        write_text(path, text)
    lines = text.splitlines()
    if not lines or tuple(lines[0].split(",")) != COLUMNS:
        raise DataFileError(str(path), 1, "header must be " + ",".join(COLUMNS))
    rows = []
    for lineno, rec in enumerate(csv.reader(lines[1:]), start=2):
        if len(rec) != len(COLUMNS):
            raise DataFileError(str(path), lineno, f"expected {len(COLUMNS)} fields, got "
                                f"{len(rec)}")
        try:
            row = {c: (v if c in _STR_COLUMNS else int(v) if c in _INT_COLUMNS else float(v))
                   for c, v in zip(COLUMNS, rec, strict=True)}
        except ValueError as exc:
            raise DataFileError(str(path), lineno, str(exc)) from None
        if row["regime"] not in REGIME_CODE:
            raise DataFileError(str(path), lineno, f"unknown regime {row['regime']!r}")
        rows.append(row)
    return rows


def _start_store(cfg: MapConfig, out: Path, resume: bool) -> dict[tuple[int, int], dict]:
    """Create or reopen ``out``; returns the rows already done."""
    meta_path, cells_path = out / "metadata.json", out / "cells.csv"
    out.mkdir(parents=True, exist_ok=True)
    if meta_path.exists():
        if not resume:
            raise ParameterError("out", str(out), "a new directory, or resume=True",
                                 message=f"out = {str(out)!r} already holds a sweep; pass "
                                 "resume=True (--resume) to continue it, or choose a new "
                                 "directory")
        meta = json.loads(meta_path.read_text())
        if not cfg.matches(meta):
            raise ParameterError("out", str(out), "a directory holding this sweep",
                                 message=f"out = {str(out)!r} holds a different sweep (its "
                                 "metadata.json describes another configuration); resume "
                                 "needs the same preset, parameters, grid, v_b, duration and "
                                 "check_halves")
        versions = _versions()
        if meta["versions"] != versions:
            meta.setdefault("resumed_with_versions", []).append(versions)
            write_text(meta_path, json.dumps(meta, indent=1) + "\n")
            print(f"warning: resuming {out} with different software versions: {versions}",
                  file=sys.stderr)
        done = {}
        if cells_path.exists():
            for row in _parse_rows(cells_path, repair=True):
                done[(row["i"], row["j"])] = row
        return done
    meta = {"format": FORMAT, "config": _jsonable(cfg.identity()),
            "classifier": _jsonable(_classifier_settings()), "versions": _versions(),
            "created_unix": time.time()}
    write_text(meta_path, json.dumps(meta, indent=1) + "\n")
    write_text(cells_path, ",".join(COLUMNS) + "\n")
    return {}


def _jsonable(obj):
    return json.loads(json.dumps(obj))


# --- engines ------------------------------------------------------------------------------
def _start_method() -> str:
    """forkserver (else spawn) when the children can re-import ``__main__`` (a module, a script
    file, or an interactive session), else fork (e.g. a script piped into ``python -``)."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    methods = multiprocessing.get_all_start_methods()
    if getattr(getattr(main, "__spec__", None), "name", None) or path is None or \
            os.path.isfile(path):
        return "forkserver" if "forkserver" in methods else "spawn"
    return "fork" if "fork" in methods else "spawn"


def _local_engine(cfg: MapConfig, batches: list, workers: int
                  ) -> Generator[list[dict], None, None]:
    """Run the batches here (one worker) or on a pool of fresh worker processes.

    The pool uses the forkserver (or spawn) start method where it can (``_start_method``):
    its workers load the kernels from numba's cache exactly as Dask workers do, so the local
    pool and Dask give bit-identical tables even when this process compiled its kernels
    itself (a freshly compiled kernel and the same kernel loaded from the cache can differ in
    the last bits). The warm-up run below fills the cache before the workers load it.
    """
    if workers == 1:
        for b in batches:
            yield run_cells(cfg, b)
        return
    ctx = multiprocessing.get_context(_start_method())
    if ctx.get_start_method() == "forkserver":
        ctx.set_forkserver_preload(["bowsim_core.schelleng", "bowsim_core.simulator"])
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                             initializer=_quit_on_ctrl_c) as pool:
        pool.submit(os.getpid)  # start the workers (imports) while this process warms up
        run_cells(dataclasses.replace(cfg, duration=shortest_duration(cfg.params)),
                  [batches[0][0]])
        futures = [pool.submit(run_cells, cfg, b) for b in batches]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            for fut in futures:
                fut.cancel()


def _quit_on_ctrl_c() -> None:
    """Pool worker initializer: Ctrl-C (SIGINT to the terminal's process group) ends a worker at
    once and quietly (the default action) instead of with a KeyboardInterrupt traceback; the
    parent reports the interruption."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


DASK_CONNECT_TIMEOUT_S = 2.0
"""How long a Dask scheduler has to answer the first connection [s] (distributed's default
is 30 s)."""


def _check_scheduler(scheduler: str) -> None:
    """Connect to the Dask scheduler once (comm handshake), so that a wrong address fails within
    ``DASK_CONNECT_TIMEOUT_S`` and before anything is written.

    :raises ParameterError: a malformed address.
    :raises ConnectionError: nothing answered, or not like a Dask scheduler.
    """
    import asyncio

    from distributed.comm import connect

    async def handshake() -> None:
        comm = await connect(scheduler, timeout=DASK_CONNECT_TIMEOUT_S)
        await comm.close()

    try:
        asyncio.run(handshake())
    except ValueError as exc:
        raise ParameterError("scheduler", scheduler, "a Dask address",
                             message=f"scheduler = {scheduler!r} is not a Dask address ({exc}); "
                             "expected e.g. tcp://HOST:8786") from None
    except OSError:
        raise ConnectionError(
            f"scheduler = {scheduler!r}: no Dask scheduler answered within "
            f"{DASK_CONNECT_TIMEOUT_S:g} s; expected the address of a running scheduler, e.g. "
            "tcp://HOST:8786") from None
    except Exception as exc:  # noqa: BLE001 (a peer that is not a Dask scheduler: any error)
        raise ConnectionError(
            f"scheduler = {scheduler!r} did not answer like a Dask scheduler "
            f"({type(exc).__name__}); expected the address of a running scheduler, e.g. "
            "tcp://HOST:8786") from None


def _dask_engine(cfg: MapConfig, batches: list, workers: int, scheduler: str | None
                 ) -> Generator[list[dict], None, None]:
    from distributed import Client, LocalCluster
    from distributed import as_completed as dask_completed

    cluster = None
    if scheduler is None:
        # the worker processes inherit SIGINT ignored (across spawn): Ctrl-C reaches this
        # process only, which closes the cluster (an interrupted worker prints a traceback)
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
        finally:
            signal.signal(signal.SIGINT, previous)
    client = Client(cluster if cluster is not None else scheduler)
    try:
        futures = [client.submit(run_cells, cfg, b, pure=False) for b in batches]
        for fut in dask_completed(futures):
            yield fut.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_map(cfg: MapConfig, out_dir: str | os.PathLike | None = None, *,
            workers: int | None = None, scheduler: str | None = None,
            dask_local: bool = False, resume: bool = False, batch: int | None = None,
            max_cells: int | None = None, progress: bool = True,
            on_row: Callable[[dict], None] | None = None) -> SchellengMap:
    """Run (or resume) a Schelleng map.

    :param cfg: the map.
    :param out_dir: directory for ``metadata.json``, ``cells.csv`` and ``map.csv``; ``None``
        keeps the results in memory only.
    :param workers: local processes or LocalCluster workers (default: every core).
    :param scheduler: address of a Dask scheduler, e.g. ``"tcp://10.0.0.5:8786"``.
    :param dask_local: run on a Dask LocalCluster of ``workers`` processes.
    :param resume: continue the sweep stored in ``out_dir``.
    :param batch: most cells per task, within one β column (default: about 4 tasks per
        worker, at most 10 cells each).
    :param max_cells: stop after this many new cells (run a long sweep in chunks).
    :param progress: show a progress bar with ETA on stderr.
    :param on_row: called with each finished row (after it is stored).
    :returns: the map; incomplete (``complete`` False) if ``max_cells`` stopped it early.
    :raises KeyboardInterrupt: on Ctrl-C, with a message saying how many cells are stored.
    """
    if scheduler is not None and dask_local:
        raise ParameterError("scheduler", scheduler, "unset when dask_local is requested")
    workers = len(os.sched_getaffinity(0)) if workers is None else int(workers)
    for name, value in (("workers", workers), ("batch", batch), ("max_cells", max_cells)):
        if value is not None and int(value) < 1:
            raise ParameterError(name, value, "integers >= 1")
    if scheduler is not None:
        _check_scheduler(scheduler)
    out = Path(out_dir) if out_dir is not None else None
    done = _start_store(cfg, out, resume) if out is not None else {}
    todo = [c for c in cfg.cells if c not in done]
    if max_cells is not None:
        todo = todo[: int(max_cells)]
    if batch is None:
        batch = min(10, max(1, -(-len(todo) // (4 * workers))))
    batches = _batches(todo, int(batch))
    if scheduler is not None or dask_local:
        engine = _dask_engine(cfg, batches, workers, scheduler)
    else:
        engine = _local_engine(cfg, batches, min(workers, max(1, len(batches))))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(cfg.cells), initial=len(done), unit="cell", file=sys.stderr,
                   desc=f"schelleng {cfg.preset or 'map'}", dynamic_ncols=True)
    cells_file = open(out / "cells.csv", "a") if out is not None else None
    try:
        for rows in engine:
            if cells_file is not None:
                cells_file.write("".join(_format_row(r) for r in rows))
                cells_file.flush()
                os.fsync(cells_file.fileno())
            for r in rows:
                done[(r["i"], r["j"])] = r
                if on_row is not None:
                    on_row(r)
            if bar is not None:
                bar.update(len(rows))
    except KeyboardInterrupt:
        if out is None:
            raise
        cells_file.flush()
        stored = (out / "cells.csv").read_text().count("\n") - 1  # what a resume finds
        raise KeyboardInterrupt(f"interrupted: {stored} of {len(cfg.cells)} cells are "
                                f"stored in {out}") from None
    finally:
        engine.close()  # stops its workers now, also when this loop was interrupted
        if cells_file is not None:
            cells_file.close()
        if bar is not None:
            bar.close()
    smap = SchellengMap.from_rows(cfg.betas, cfg.forces, done.values(),
                                  json.loads((out / "metadata.json").read_text())
                                  if out is not None else {"config": cfg.identity()})
    if out is not None and smap.complete:
        smap.write_csv(out / "map.csv")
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
        """Number of cells labelled ``regime``."""
        return sum(1 for r in self.rows if r["regime"] == regime)

    def bounds(self) -> GridBounds:
        """F_min, F_max, j_lo, j_hi and slopes from the labels (spec §15.2)."""
        return extract_bounds(self.codes, self.betas, self.forces)

    def write_csv(self, path: str | os.PathLike) -> None:
        """Write the table (header ``COLUMNS``)."""
        write_text(path, ",".join(COLUMNS) + "\n" + "".join(_format_row(r) for r in self.rows))


def load_map(out_dir: str | os.PathLike) -> SchellengMap:
    """Load a stored map (``map.csv`` if complete, else the ``cells.csv`` written so far).

    :param out_dir: a directory written by :func:`run_map`.
    :raises DataFileError: missing or malformed files.
    """
    out = Path(out_dir)
    meta_path = out / "metadata.json"
    if not meta_path.exists():
        raise DataFileError(str(meta_path), None, "missing (not a Schelleng map directory)")
    try:
        meta = json.loads(meta_path.read_text())
        cfg = meta["config"]
        betas, forces = cfg["betas"], cfg["forces"]
    except (ValueError, KeyError, TypeError) as exc:
        raise DataFileError(str(meta_path), None, f"malformed metadata: {exc}") from None
    path = out / "map.csv" if (out / "map.csv").exists() else out / "cells.csv"
    rows = {(r["i"], r["j"]): r for r in _parse_rows(path, repair=False)}
    return SchellengMap.from_rows(betas, forces, rows.values(), meta)
