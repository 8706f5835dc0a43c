"""Commands never overwrite an input and never leave a partial file under the final name
(issue 14 item 6): every ``bowsim`` subcommand that writes, through the one helper
``bowsim_core.io.outputs``."""

from __future__ import annotations

import os

import numpy as np
import pytest

from bowsim_core.analysis import admittance as adm
from bowsim_core.analysis import trace
from bowsim_core.cli import main as bowsim
from bowsim_core.io import outputs
from bowsim_core.io.data import load_body_table
from bowsim_core.model.params import ModelParams

P = 1.0 / 146.8


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """One input file of every kind the commands read."""
    d = tmp_path_factory.mktemp("inputs")
    out = {"frf": d / "frf.csv", "table": d / "table.csv", "params": d / "params.yaml",
           "trace": d / "video.csv"}
    table = load_body_table()
    adm.write_body_table(out["table"], table)
    adm.write_frf(out["frf"], adm.table_frf(table, np.arange(2.0, 8000.0, 1.0)))
    out["params"].write_text(ModelParams().to_yaml())
    trace.write_trace(out["trace"], trace.synthetic_trace(duration=0.1, lag=0.002, rounding=0,
                                                          frame_rate=10_000), unit="mm")
    try:
        from mcap_fixtures import write_run
    except ImportError:  # no rclpy to serialise a run: the commands that read one are skipped
        return out
    out["run"] = d / "run.mcap"
    write_run(out["run"], n_blocks=40)
    out["cut"] = d / "cut.mcap"
    out["cut"].write_bytes(out["run"].read_bytes()[:-3000])
    return out


# command -> (argv with {name} for inputs and {out} for the output, an input it may not be)
COMMANDS = {
    "rrd": (["rrd", "{run}", "-o", "{out}"], "run", ".rrd"),
    "compare --rrd": (["compare", "{run}", "{trace}", "--start", str(22 * P), "--period-lock",
                       "--rrd", "{out}"], "trace", ".rrd"),
    "recover": (["recover", "{cut}", "-o", "{out}"], "cut", ".mcap"),
    "admittance fit": (["admittance", "fit", "{frf}", "--modes", "{table}", "-o", "{out}"],
                       "table", ".csv"),
    "admittance fit --plot": (["admittance", "fit", "{frf}", "--modes", "{table}", "-o",
                               "{out}.csv", "--plot", "{out}"], "frf", ".svg"),
    "admittance poles": (["admittance", "poles", "{frf}", "-o", "{out}"], "frf", ".csv"),
    "admittance plot": (["admittance", "plot", "--measured", "{frf}", "-o", "{out}"], "frf",
                        ".png"),
    "admittance synth": (["admittance", "synth", "--table", "{table}", "--df", "4", "-o",
                          "{out}"], "table", ".csv"),
    "schelleng": (["schelleng", "--preset", "M2", "--params", "{params}", "--out", "{out}"],
                  "params", ""),
}
NEEDS_ROS = {"rrd", "compare --rrd", "recover"}


def _argv(name, files, out):
    argv, _, _ = COMMANDS[name]
    if name in NEEDS_ROS and "run" not in files:
        pytest.skip("needs rclpy to write the fixture run")
    return [a.format(out=out, **{k: str(v) for k, v in files.items()}) for a in argv]


@pytest.mark.parametrize("link", ["same path", "symlink", "hard link"])
@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_output_that_is_an_input_is_refused(name, link, files, tmp_path, capsys):
    victim = files[COMMANDS[name][1]]
    if link == "same path":
        out = victim
    else:
        out = tmp_path / f"alias{victim.suffix}"
        (os.symlink if link == "symlink" else os.link)(victim, out)
    before = victim.read_bytes()
    argv = _argv(name, files, out)
    if name == "admittance fit --plot":  # the figure is the output that hits the input
        argv[argv.index(f"{out}.csv")] = str(tmp_path / "body.csv")
    assert bowsim(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "same file as the input" in err and "Traceback" not in err
    assert victim.read_bytes() == before


@pytest.mark.parametrize("name", sorted(set(COMMANDS) - {"schelleng"}))
def test_a_crash_before_the_rename_leaves_no_partial_output(name, files, tmp_path,
                                                            monkeypatch):
    """Everything is written to a temporary file; the final name appears only at the rename
    (here made to fail, as a crash at the last moment), or not at all."""
    out = tmp_path / f"out{COMMANDS[name][2]}"
    out.write_bytes(b"previous result")
    seen = []

    def crash(src, dst):
        seen.append((os.path.getsize(src), os.path.dirname(src)))
        raise RuntimeError("simulated crash")

    monkeypatch.setattr(outputs.os, "replace", crash)
    with pytest.raises(RuntimeError, match="simulated crash"):
        bowsim(_argv(name, files, out))
    assert seen and seen[0][0] > 0 and seen[0][1] == str(tmp_path)  # complete, same folder
    assert out.read_bytes() == b"previous result"
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # no temporary file left
    monkeypatch.undo()
    assert bowsim(_argv(name, files, out)) == 0
    assert out.stat().st_size > len(b"previous result")


def test_atomic_output_writes_through_a_symlink_and_keeps_it(tmp_path):
    target = tmp_path / "real.txt"
    target.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(target)
    outputs.write_text(link, "new")
    assert link.is_symlink() and target.read_text() == "new"
    with pytest.raises(RuntimeError), outputs.atomic_output(link) as tmp:
        tmp.write_text("half")
        raise RuntimeError("a crash mid-write")
    assert target.read_text() == "new" and sorted(os.listdir(tmp_path)) == ["link.txt",
                                                                           "real.txt"]
