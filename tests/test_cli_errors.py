"""A user's mistake or a Ctrl-C ends every ``bowsim`` command with one line (issue 15 item 4).

One line on stderr naming the argument, its value and what is allowed, no traceback; exit
code 2 for usage errors, 1 for runtime errors and Ctrl-C (``bowsim_core.cli``). The sweeps
are tiny (rigid body, a few cells of 0.15 s runs) so that the tests stay quick.
"""

from __future__ import annotations

import os
import shlex
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

import bowsim_core
from bowsim_core.analysis.schelleng import MapConfig, load_map, shortest_duration
from bowsim_core.cli import main as bowsim

SWEEP = ["schelleng", "--preset", "M1", "--n-beta", "1", "--n-force", "3", "--duration",
         "0.15", "--workers", "1", "--no-progress"]
"""A three-cell sweep (rigid body, 0.15 s runs) run in this process."""
SHORTEST = shortest_duration(MapConfig.from_preset("M1").params)


def one_line(capsys) -> str:
    """The single line the command wrote to stderr (and nothing else there)."""
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err.rstrip("\n")


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        bowsim(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out == f"bowsim {bowsim_core.__version__}\n"


@pytest.mark.parametrize(("argv", "line"), [
    ([], "bowsim: error: the following arguments are required: subcommand "
         "(see bowsim --help)"),
    (["schelleng", "--preset", "M9"],
     "bowsim schelleng: error: argument --preset: invalid choice: 'M9' (choose from 'M1', "
     "'M2', 'M3', 'M4', 'M5') (see bowsim schelleng --help)"),
    (["schelleng", "--preset", "M1", "--n-beta", "two"],
     "bowsim schelleng: error: argument --n-beta: invalid int value: 'two' "
     "(see bowsim schelleng --help)"),
])
def test_argparse_errors_are_one_line(argv, line, capsys):
    with pytest.raises(SystemExit) as exit_:
        bowsim(argv)
    assert exit_.value.code == 2
    assert one_line(capsys) == line


@pytest.mark.parametrize(("option", "line"), [
    (["--n-beta", "0"], "--n-beta = 0 is outside the allowed range integers >= 1"),
    (["--n-force", "-2"], "--n-force = -2 is outside the allowed range integers >= 1"),
    (["--duration", "0"], f"--duration = 0 is outside the allowed range [{SHORTEST:.3g}, inf) s"),
    (["--v-b", "-1"], "--v-b = -1 is outside the allowed range (0, inf) m/s"),
    (["--workers", "0"], "--workers = 0 is outside the allowed range integers >= 1"),
    (["--batch", "0"], "--batch = 0 is outside the allowed range integers >= 1"),
    (["--max-cells", "0"], "--max-cells = 0 is outside the allowed range integers >= 1"),
])
def test_schelleng_rejects_a_bad_value_and_writes_nothing(option, line, tmp_path, capsys):
    out = tmp_path / "map"
    assert bowsim([*SWEEP, "--out", str(out), *option]) == 2
    assert one_line(capsys) == f"bowsim schelleng: error: {line}"
    assert not out.exists()


def test_schelleng_reproduce_lists_the_known_maps(tmp_path, capsys):
    assert bowsim(["schelleng", "--reproduce", "M2", "M7", "--out", str(tmp_path / "m")]) == 2
    assert one_line(capsys) == ("bowsim schelleng: error: --reproduce 'M7' is not a known map; "
                                "the known maps are M1, M2, M3, M4, M5 (or 'all')")
    assert not (tmp_path / "m").exists()


def test_schelleng_bad_parameter_files(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("string:\n  Q: [1,\n")
    assert bowsim([*SWEEP, "--params", str(bad), "--out", str(tmp_path / "m")]) == 1
    assert one_line(capsys) == (f"bowsim schelleng: error: {bad}:3: malformed YAML: while "
                                "parsing a flow node; expected the node content, but found "
                                "'<stream end>' (column 1)")
    bad.write_text("string:\n  Qx: 30\n")
    assert bowsim([*SWEEP, "--params", str(bad), "--out", str(tmp_path / "m")]) == 2
    assert one_line(capsys).startswith("bowsim schelleng: error: unknown key string.Qx; allowed")
    assert bowsim([*SWEEP, "--params", str(tmp_path / "none.yaml")]) == 1
    assert one_line(capsys) == (f"bowsim schelleng: error: {tmp_path / 'none.yaml'}: no such "
                                "parameter file (and not a YAML mapping either)")
    assert bowsim(["schelleng", "--plot", str(tmp_path)]) == 1
    assert one_line(capsys) == (f"bowsim schelleng: error: {tmp_path / 'metadata.json'}: "
                                "missing (not a Schelleng map directory)")
    assert not (tmp_path / "m").exists()


def test_schelleng_existing_out_says_how_to_resume(tmp_path, capsys):
    out = tmp_path / "map"
    argv = [*SWEEP, "--out", str(out), "--max-cells", "1"]
    assert bowsim(argv) == 0
    assert len(load_map(out).rows) == 1
    resume = shlex.join(["bowsim", *argv, "--resume"])
    assert capsys.readouterr().out.endswith(f"continue with: {resume}\n")
    assert bowsim(argv) == 2  # the same command again
    assert one_line(capsys) == (f"bowsim schelleng: error: --out = {str(out)!r} already holds a "
                                f"sweep; continue it with: {resume} (or choose another --out "
                                "folder)")
    assert len(load_map(out).rows) == 1
    assert bowsim(shlex.split(resume)[1:]) == 0  # the command it names continues the sweep
    assert len(load_map(out).rows) == 2


def test_schelleng_unreachable_scheduler_fails_fast_and_leaves_nothing(tmp_path, capsys):
    pytest.importorskip("distributed.comm")  # imported here: the time below is the wait
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    out = tmp_path / "map"
    t0 = time.monotonic()
    assert bowsim([*SWEEP, "--scheduler", address, "--out", str(out)]) == 1
    assert time.monotonic() - t0 < 5.0
    assert one_line(capsys) == (f"bowsim schelleng: error: --scheduler = {address!r}: no Dask "
                                "scheduler answered within 2 s; expected the address of a "
                                "running scheduler, e.g. tcp://HOST:8786")
    assert not out.exists()
    assert bowsim([*SWEEP, "--scheduler", "HOST:8786:x", "--out", str(out)]) == 2
    assert one_line(capsys).startswith("bowsim schelleng: error: --scheduler = 'HOST:8786:x' "
                                       "is not a Dask address (")
    assert not out.exists()


@pytest.mark.parametrize("engine", [[], ["--dask-local"]], ids=["pool", "dask"])
def test_ctrl_c_during_a_sweep_says_what_is_stored_and_how_to_resume(tmp_path, capsys, engine):
    # with --dask-local, closing the cluster cancels the workers' running tasks: their logs
    # stay quiet, so the one line stays the last
    out = tmp_path / "map"
    argv = ["schelleng", "--preset", "M1", "--n-beta", "2", "--n-force", "3", "--duration",
            "0.15" if not engine else "1.5", "--out", str(out), "--workers", "2", "--batch",
            "1", "--no-progress", *engine]
    cells = out / "cells.csv"
    # a new session, so that the SIGINT goes to the whole process group, as Ctrl-C does
    proc = subprocess.Popen([sys.executable, "-m", "bowsim_core.cli", *argv], text=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        end = time.monotonic() + 300.0
        while proc.poll() is None and time.monotonic() < end and not (
                cells.exists() and len(cells.read_text().splitlines()) >= 3):
            time.sleep(0.02)  # until the first two cells are stored
        assert proc.poll() is None, proc.stderr.read()
        os.killpg(proc.pid, signal.SIGINT)
        err = proc.communicate(timeout=60)[1]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    stored = load_map(out).rows
    lines = cells.read_text()
    assert 2 <= len(stored) < 6
    resume = shlex.join(["bowsim", *argv, "--resume"])
    assert proc.returncode == 1
    *warm_up, last = err.splitlines()  # a cold kernel cache adds the warm-up's progress first
    assert last == (f"bowsim schelleng: interrupted: {len(stored)} of 6 cells are stored in {out}; "
                    f"continue with: {resume}"), err
    assert all(line.startswith(("bowsim: compiling ", "bowsim:   [")) for line in warm_up), err
    # the same command again says how to continue; the command it names resumes
    assert bowsim(argv) == 2
    assert f"already holds a sweep; continue it with: {resume} (or" in one_line(capsys)
    assert bowsim(shlex.split(resume)[1:]) == 0
    assert load_map(out).complete
    assert cells.read_text().startswith(lines)  # the stored cells were kept, and not run again
    assert len(cells.read_text().splitlines()) == 1 + 6


def test_ctrl_c_while_the_kernels_compile_is_an_interruption(tmp_path):
    # a process whose SIGINT handler only takes note (bowsim_nodes.spin) still stops when the
    # warm-up child is interrupted, instead of printing the child's traceback and compiling
    script = ("import signal, sys\n"
              "import bowsim_core\n"
              "from bowsim_core.model.warmup import ensure_compiled\n"
              "signal.signal(signal.SIGINT, lambda *_: None)\n"
              "try:\n"
              "    ensure_compiled()\n"
              "except KeyboardInterrupt as exc:\n"
              "    sys.exit(f'stopped: {exc}')\n")
    cache = tmp_path / "cache"  # a cold cache: the warm-up runs
    cache.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", script], text=True,
                            env={**os.environ, "NUMBA_CACHE_DIR": str(cache)},
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")

    def child_runs():  # exec'd: a SIGINT between fork and exec would be lost with the fork
        for pid in children.read_text().split():
            try:
                if b"bowsim_core.cli.warmup_child" in Path(f"/proc/{pid}/cmdline").read_bytes():
                    return True
            except OSError:  # gone meanwhile
                pass
        return False

    try:
        end = time.monotonic() + 60.0
        while proc.poll() is None and time.monotonic() < end and not child_runs():
            time.sleep(0.01)  # until the warm-up child runs
        os.killpg(proc.pid, signal.SIGINT)
        err = proc.communicate(timeout=60)[1]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    lines = err.splitlines()  # the first-run message, then the interruption
    assert lines[0].startswith("bowsim: compiling the simulation kernels, base model"), err
    assert lines[-1] == "stopped: interrupted while compiling the numba kernels", err
    assert not (cache / ".bowsim-compiled-base").exists()


def test_ctrl_c_while_the_warm_up_child_starts_is_an_interruption(tmp_path):
    # a SIGINT that reaches the child during its interpreter's start-up (site import; a CI run
    # hit it once) makes a fatal start-up error, exit 1, rather than a death by SIGINT
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(
        "import os, signal\n"
        "if os.environ.get('BOWSIM_WARMUP_CHILD'):\n"
        "    os.kill(os.getpid(), signal.SIGINT)\n")
    cache = tmp_path / "cache"
    cache.mkdir()
    script = ("import sys\n"
              "from bowsim_core.model.warmup import ensure_compiled\n"
              "try:\n"
              "    ensure_compiled()\n"
              "except KeyboardInterrupt as exc:\n"
              "    sys.exit(f'stopped: {exc}')\n")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache),
           "PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                          text=True, timeout=120)
    last = proc.stderr.splitlines()[-1]
    assert last == "stopped: interrupted while compiling the numba kernels", proc.stderr
    assert not (cache / ".bowsim-compiled-base").exists()


@pytest.mark.parametrize(("argv", "code", "line"), [
    (["seed-case", "dual", "--duration", "0"], 2,
     "bowsim seed-case: error: --duration = 0 is outside the allowed range [0.05, inf) s"),
    (["compare", "{d}/run.mcap", "{d}/trace.csv"], 1,
     "bowsim compare: error: {d}/trace.csv: no such trace file"),
    (["rrd", "{d}/run.mcap", "-o", "{d}/run.rrd"], 1,
     "bowsim rrd: error: [Errno 2] No such file or directory: '{d}/run.mcap'"),
    (["recover", "{d}/run.mcap", "-o", "{d}/fixed.mcap"], 1,
     "bowsim recover: error: [Errno 2] No such file or directory: '{d}/run.mcap'"),
    (["admittance", "synth", "--noise", "-1", "-o", "{d}/frf.csv"], 2,
     "bowsim admittance: error: --noise = -1 is outside the allowed range [0, inf)"),
    (["admittance", "plot", "--table", "{d}/bad.csv", "-o", "{d}/fig.png"], 1,
     "bowsim admittance: error: {d}/bad.csv:1: header must be "
     "'k,name,f_hz,Q,m_kg,theta_deg', got 'a,b'"),
])
def test_other_subcommands_answer_a_mistake_with_one_line(argv, code, line, tmp_path, capsys):
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    assert bowsim([a.format(d=tmp_path) for a in argv]) == code
    assert one_line(capsys) == line.format(d=tmp_path)
    assert not {p.name for p in Path(tmp_path).iterdir()} - {"bad.csv"}  # nothing written
