"""Grid sweeps of simulated cells on a local pool or Dask.

This is the one path of ``bowsim schelleng`` and ``bowsim guettler``.

A sweep is a configuration (``cells``: (i, j) grid indices; ``identity()``: everything that
determines the table; ``FORMAT``), a module-level ``work(cfg, batch) -> rows`` function (run
in worker processes) and a `Table` (CSV columns). Storage (``out_dir``): ``metadata.json``
first; ``cells.csv`` gets one line per cell as each batch finishes (flushed and fsynced), so
an interrupted sweep resumes and computes only the missing cells; the final table is sorted
by (i, j). Floats are written with ``repr`` and so round-trip exactly. Each cell is a pure
function of the configuration and its indices, so every engine gives the same table.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import logging
import multiprocessing
import os
import platform
import signal
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Callable, Generator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

import bowsim_core
from bowsim_core import jit_cache
from bowsim_core.errors import DataFileError, ParameterError
from bowsim_core.io.outputs import write_text


@dataclasses.dataclass(frozen=True)
class Table:
    """The per-cell CSV of a sweep.

    ``columns``, of which ``ints`` are integers and ``strs`` strings (the rest floats);
    ``check(row)`` returns why a parsed row is invalid, or "".
    """

    columns: tuple[str, ...]
    ints: frozenset[str]
    strs: frozenset[str]
    check: Callable[[dict], str] = lambda row: ""

    def format_row(self, row: dict) -> str:
        """Format ``row`` as one CSV line (floats with ``repr``)."""
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(
            [row[c] if c in self.strs | self.ints else repr(float(row[c]))
             for c in self.columns])
        return buf.getvalue()

    def write(self, path: str | os.PathLike, rows: Sequence[dict]) -> None:
        """Write ``rows`` with the header."""
        write_text(path, ",".join(self.columns) + "\n"
                   + "".join(self.format_row(r) for r in rows))

    def parse(self, path: Path, *, repair: bool = False) -> list[dict]:
        """Read a cells/table CSV.

        With ``repair``, an unterminated last line (a write cut short by an interruption) is
        dropped from the file; any other malformed line is an error.
        """
        text = path.read_text()
        if repair and text and not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]
            write_text(path, text)
        lines = text.splitlines()
        if not lines or tuple(lines[0].split(",")) != self.columns:
            raise DataFileError(str(path), 1, "header must be " + ",".join(self.columns))
        rows = []
        for lineno, rec in enumerate(csv.reader(lines[1:]), start=2):
            if len(rec) != len(self.columns):
                raise DataFileError(str(path), lineno, f"expected {len(self.columns)} fields, "
                                    f"got {len(rec)}")
            try:
                row = {c: (v if c in self.strs else int(v) if c in self.ints else float(v))
                       for c, v in zip(self.columns, rec, strict=True)}
            except ValueError as exc:
                raise DataFileError(str(path), lineno, str(exc)) from None
            why = self.check(row)
            if why:
                raise DataFileError(str(path), lineno, why)
            rows.append(row)
        return rows


def jsonable(obj):
    """``obj`` as it reads back from JSON (tuples as lists)."""
    return json.loads(json.dumps(obj))


def matches(cfg, metadata: dict) -> bool:
    """Whether a stored sweep's ``metadata.json`` describes the configuration ``cfg``."""
    return (metadata.get("format") == cfg.FORMAT
            and metadata.get("config") == jsonable(cfg.identity()))


def versions() -> dict:
    """Software versions and git revision, for the metadata."""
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


def start_store(cfg, table: Table, out: Path, resume: bool, extra: dict
                ) -> dict[tuple[int, int], dict]:
    """Create or reopen ``out`` and return the rows already done.

    ``extra`` goes into a new metadata.json.
    """
    meta_path, cells_path = out / "metadata.json", out / "cells.csv"
    out.mkdir(parents=True, exist_ok=True)
    if meta_path.exists():
        if not resume:
            raise ParameterError("out", str(out), "a new directory, or resume=True",
                                 message=f"out = {str(out)!r} already holds a sweep; pass "
                                 "resume=True (--resume) to continue it, or choose a new "
                                 "directory")
        meta = json.loads(meta_path.read_text())
        if not matches(cfg, meta):
            raise ParameterError("out", str(out), "a directory holding this sweep",
                                 message=f"out = {str(out)!r} holds a different sweep (its "
                                 "metadata.json describes another configuration); resume "
                                 "needs the same configuration: "
                                 + ", ".join(cfg.identity()))
        now = versions()
        if meta["versions"] != now:
            meta.setdefault("resumed_with_versions", []).append(now)
            write_text(meta_path, json.dumps(meta, indent=1) + "\n")
            print(f"warning: resuming {out} with different software versions: {now}",
                  file=sys.stderr)
        done = {}
        if cells_path.exists():
            for row in table.parse(cells_path, repair=True):
                done[(row["i"], row["j"])] = row
        return done
    meta = {"format": cfg.FORMAT, "config": jsonable(cfg.identity()), **jsonable(extra),
            "versions": versions(), "created_unix": time.time()}
    write_text(meta_path, json.dumps(meta, indent=1) + "\n")
    write_text(cells_path, ",".join(table.columns) + "\n")
    return {}


def batches(cells: list, batch: int) -> list[list]:
    """Tasks of at most ``batch`` cells, each within one column i (one filter design)."""
    columns: dict[int, list] = {}
    for c in cells:
        columns.setdefault(c[0], []).append(c)
    out = []
    for col in columns.values():
        n_chunks = -(-len(col) // batch)
        out += [[(int(i), int(j)) for i, j in part]
                for part in np.array_split(np.array(col), n_chunks)]
    return out


# --- engines ------------------------------------------------------------------------------
def _start_method() -> str:
    """Choose the multiprocessing start method of a pool that has not warmed up yet.

    forkserver (else spawn) when the children can re-import ``__main__`` (a module, a script
    file, or an interactive session), else fork (e.g. a script piped into ``python -``).
    """
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    methods = multiprocessing.get_all_start_methods()
    if getattr(getattr(main, "__spec__", None), "name", None) or path is None or \
            os.path.isfile(path):
        return "forkserver" if "forkserver" in methods else "spawn"
    return "fork" if "fork" in methods else "spawn"


FORK_WARNING = r"This process \(pid=\d+\) is multi-threaded, use of fork\(\) may lead to deadlocks"
"""CPython's (3.12+) DeprecationWarning at a fork while the OS shows more than one thread."""


def _other_threads() -> int:
    """Threads of this process besides the calling one and the BLAS pools' idle workers.

    The OS's count where it shows one (Linux), so native threads count too (a DDS participant's,
    say); OpenBLAS's pools are left out: they are fork-aware (shut down across a fork), and
    numpy and scipy each start one at import.
    """
    try:
        n = len(os.listdir("/proc/self/task"))
    except OSError:
        return threading.active_count() - 1
    from threadpoolctl import threadpool_info

    blas = sum(max(0, int(lib.get("num_threads") or 1) - 1) for lib in threadpool_info()
               if lib.get("internal_api") == "openblas")
    return max(threading.active_count() - 1, n - 1 - blas)


def _fork_is_exact() -> bool:
    """Whether workers forked from this process now run the kernels Dask workers would.

    They do when every bowsim kernel here came from numba's cache (`jit_cache.compiled_here`),
    and forking is safe when no other thread runs (`_other_threads`).
    """
    return ("fork" in multiprocessing.get_all_start_methods() and _other_threads() == 0
            and not jit_cache.compiled_here())


def _local_engine(work, cfg, tasks: list, workers: int, warm: Callable[[], object]
                  ) -> Generator[list[dict], None, None]:
    """Run the tasks here (one worker) or on a pool of worker processes.

    The pool's workers must run the same machine code as Dask workers, which load the kernels
    from numba's cache, so that the local pool and Dask give bit-identical tables (a freshly
    compiled kernel and the same kernel loaded from the cache can differ in the last bits).
    ``warm()`` (a short run) loads the kernels here, or compiles them into the cache. If they
    all came from the cache (`_fork_is_exact`), the workers are forked from this process and
    start with them loaded (issue 17: no imports, no kernel loads, about 0.6 s sooner).
    Otherwise the pool uses the forkserver (or spawn, `_start_method`): its workers import
    bowsim and load the kernels from the cache that ``warm()`` filled, as Dask workers do.
    """
    if workers == 1:
        for b in tasks:
            yield work(cfg, b)
        return
    warm()
    method = _start_method()
    exact_fork = method != "fork" and _fork_is_exact()
    if exact_fork:
        method = "fork"
    ctx = multiprocessing.get_context(method)
    if method == "forkserver":
        ctx.set_forkserver_preload([work.__module__, "bowsim_core.model.simulator"])
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                             initializer=_quit_on_ctrl_c) as pool:
        with warnings.catch_warnings():  # the first submit forks every worker
            if exact_fork:  # CPython counts the BLAS pools' workers too (`_other_threads`)
                warnings.filterwarnings("ignore", FORK_WARNING, DeprecationWarning)
            futures = [pool.submit(work, cfg, b) for b in tasks]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            for fut in futures:
                fut.cancel()


def _quit_on_ctrl_c() -> None:
    """Pool worker initializer: make Ctrl-C end a worker at once and quietly.

    Ctrl-C (SIGINT to the terminal's process group) ends a worker at once and quietly (the
    default action) instead of with a KeyboardInterrupt traceback; the parent reports the
    interruption.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


DASK_CONNECT_TIMEOUT_S = 2.0
"""How long a Dask scheduler has to answer the first connection [s].

distributed's default is 30 s.
"""


def check_scheduler(scheduler: str) -> None:
    """Connect to the Dask scheduler once (comm handshake).

    A wrong address thus fails within ``DASK_CONNECT_TIMEOUT_S`` and before anything is
    written.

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


class _EarlyCancelRecord(logging.Filter):
    """Drop the one traceback that ``distributed.utils.sync`` logs on an early Ctrl-C.

    ``distributed.utils.sync`` logs it (through tornado) when a Ctrl-C comes before it has its
    future: its ``cancel`` callback then reads an unbound variable (distributed 2026.11); the
    interruption itself is reported in one line.
    """

    def filter(self, record: logging.LogRecord) -> bool:
        return "sync.<locals>.cancel" not in record.getMessage()


def _dask_engine(work, cfg, tasks: list, workers: int, scheduler: str | None
                 ) -> Generator[list[dict], None, None]:
    from distributed import Client, LocalCluster
    from distributed import as_completed as dask_completed

    tornado_log = logging.getLogger("tornado.application")
    if not any(isinstance(f, _EarlyCancelRecord) for f in tornado_log.filters):
        tornado_log.addFilter(_EarlyCancelRecord())

    cluster = None
    if scheduler is None:
        # the worker processes inherit SIGINT ignored (across spawn): Ctrl-C reaches this
        # process only, which closes the cluster (an interrupted worker prints a traceback)
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            # the workers log only CRITICAL: closing the cluster on Ctrl-C cancels their
            # running tasks (a WARNING each) and may cut a heartbeat (an ERROR with a
            # traceback), after the one-line "interrupted" message; a task's own failure
            # still reaches this process through its future
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.CRITICAL)
        finally:
            signal.signal(signal.SIGINT, previous)
    client = Client(cluster if cluster is not None else scheduler)
    try:
        futures = [client.submit(work, cfg, b, pure=False) for b in tasks]
        for fut in dask_completed(futures):
            yield fut.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_sweep(cfg, work, table: Table, out_dir: str | os.PathLike | None, *,
              warm: Callable[[], object], metadata: dict | None = None, desc: str = "sweep",
              workers: int | None = None, scheduler: str | None = None,
              dask_local: bool = False, resume: bool = False, batch: int | None = None,
              max_cells: int | None = None, progress: bool = True,
              on_row: Callable[[dict], None] | None = None
              ) -> tuple[dict[tuple[int, int], dict], dict]:
    """Run (or resume) a sweep; returns (rows by (i, j), metadata).

    :param cfg: the configuration (module docstring); :param work: ``work(cfg, cells)``.
    :param table: the CSV of the cells; :param out_dir: directory for ``metadata.json`` and
        ``cells.csv``, or ``None`` (in memory only).
    :param warm: run here before a pool starts (fills numba's cache for the workers).
    :param metadata: further entries of a new ``metadata.json``; :param desc: progress label.
    :param workers: local processes or LocalCluster workers (default: every core).
    :param scheduler: address of a Dask scheduler, e.g. ``"tcp://10.0.0.5:8786"``.
    :param dask_local: run on a Dask LocalCluster of ``workers`` processes.
    :param resume: continue the sweep stored in ``out_dir``.
    :param batch: most cells per task, within one column (default: about 4 tasks per
        worker, at most 10 cells each).
    :param max_cells: stop after this many new cells (run a long sweep in chunks).
    :param progress: show a progress bar with ETA on stderr.
    :param on_row: called with each finished row (after it is stored).
    :raises KeyboardInterrupt: on Ctrl-C, with a message saying how many cells are stored.
    """
    if scheduler is not None and dask_local:
        raise ParameterError("scheduler", scheduler, "unset when dask_local is requested")
    workers = len(os.sched_getaffinity(0)) if workers is None else int(workers)
    for name, value in (("workers", workers), ("batch", batch), ("max_cells", max_cells)):
        if value is not None and int(value) < 1:
            raise ParameterError(name, value, "integers >= 1")
    if scheduler is not None:
        check_scheduler(scheduler)
    out = Path(out_dir) if out_dir is not None else None
    done = start_store(cfg, table, out, resume, metadata or {}) if out is not None else {}
    todo = [c for c in cfg.cells if c not in done]
    if max_cells is not None:
        todo = todo[: int(max_cells)]
    if batch is None:
        batch = min(10, max(1, -(-len(todo) // (4 * workers))))
    tasks = batches(todo, int(batch))
    if scheduler is not None or dask_local:
        engine = _dask_engine(work, cfg, tasks, workers, scheduler)
    else:
        engine = _local_engine(work, cfg, tasks, min(workers, max(1, len(tasks))), warm)
    bar = None
    if progress:
        from tqdm import tqdm

        class Bar(tqdm):
            monitor_interval = 0  # no monitor thread: the local pool may fork (_fork_is_exact)

        bar = Bar(total=len(cfg.cells), initial=len(done), unit="cell", file=sys.stderr,
                  desc=desc, dynamic_ncols=True)
    cells_file = open(out / "cells.csv", "a") if out is not None else None
    try:
        for rows in engine:
            if cells_file is not None:
                cells_file.write("".join(table.format_row(r) for r in rows))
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
    meta = (json.loads((out / "metadata.json").read_text()) if out is not None
            else {"config": cfg.identity()})
    return done, meta


def load_stored(out_dir: str | os.PathLike, table: Table, final: str, what: str,
                axes: tuple[str, str]) -> tuple[list[dict], dict, list, list]:
    """Return the rows, metadata and the two grid axes of a stored sweep.

    Rows: ``final`` if complete, else the ``cells.csv`` written so far; grid axes:
    ``config[axes[0]]``, ``config[axes[1]]``. ``what`` names the kind of directory in errors.

    :raises DataFileError: missing or malformed files.
    """
    out = Path(out_dir)
    meta_path = out / "metadata.json"
    if not meta_path.exists():
        raise DataFileError(str(meta_path), None, f"missing (not a {what} directory)")
    try:
        meta = json.loads(meta_path.read_text())
        first, second = meta["config"][axes[0]], meta["config"][axes[1]]
    except (ValueError, KeyError, TypeError) as exc:
        raise DataFileError(str(meta_path), None, f"malformed metadata: {exc}") from None
    path = out / final if (out / final).exists() else out / "cells.csv"
    rows = {(r["i"], r["j"]): r for r in table.parse(path)}
    return sorted(rows.values(), key=lambda r: (r["i"], r["j"])), meta, first, second


# --- command line -------------------------------------------------------------------------
def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the model options shared by the sweep subcommands (a preset sets the feature toggles)."""
    from bowsim_core.io.outputs import InputPath

    parser.add_argument("--forward-slip", choices=("on", "off"), default="on",
                        help="forward slip toggle (spec §5.4), default on")
    parser.add_argument("--params", type=InputPath, metavar="YAML",
                        help="base model parameters (the preset sets the feature toggles)")


def add_engine_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the engine, resume and progress options shared by the sweep subcommands."""
    parser.add_argument("--workers", type=int,
                        help="local processes or LocalCluster workers (default: every core; "
                             "an external --scheduler has its own workers)")
    engine = parser.add_mutually_exclusive_group()
    engine.add_argument("--scheduler", metavar="URL",
                        help="run on an existing Dask scheduler, e.g. tcp://HOST:8786")
    engine.add_argument("--dask-local", action="store_true",
                        help="run on a Dask LocalCluster of --workers processes")
    parser.add_argument("--resume", action="store_true",
                        help="continue the sweep stored in --out (only missing cells run)")
    parser.add_argument("--batch", type=int, help="cells per task (default automatic)")
    parser.add_argument("--max-cells", type=int,
                        help="stop after this many new cells (resume later)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def engine_options(args: argparse.Namespace) -> dict:
    """Return the `run_sweep` keywords of `add_engine_arguments`' options (resume excepted)."""
    return {"workers": args.workers, "scheduler": args.scheduler,
            "dask_local": args.dask_local, "batch": args.batch, "max_cells": args.max_cells,
            "progress": not args.no_progress}


def run_from_cli(out: Path, resume: bool, run: Callable[[], object], resume_command: str):
    """Call ``run()`` (a sweep into ``out``) for a subcommand; return (result, wall s).

    Refuse an ``out`` that holds a sweep without ``resume``, and say how to continue after
    Ctrl-C.
    """
    if not resume and (out / "metadata.json").exists():
        raise ParameterError("out", str(out), "a folder without a sweep, or --resume",
                             message=f"out = {str(out)!r} already holds a sweep; continue it "
                             f"with: {resume_command} (or choose another --out folder)")
    t0 = time.perf_counter()
    try:
        result = run()
    except KeyboardInterrupt as exc:
        raise KeyboardInterrupt(f"{str(exc) or 'interrupted'}; continue with: "
                                f"{resume_command}") from None
    return result, time.perf_counter() - t0
