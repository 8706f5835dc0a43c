"""Rerun views of bowsim runs: the one blueprint module (ros-integration.md §3).

Used by the live bridge node (``bowsim_nodes.rerun_bridge_node``) and by the offline
converter ``bowsim rrd RUN.mcap -o RUN.rrd``; both log through :class:`RunLogger`, so a live
session and a converted file look the same:

* string, bridge and contact time series; F_eff against F_nom and V_bEff against v_b;
  the gesture inputs; the regime labels as a state track; the string's X-Y orbit at the
  probe point;
* sample blocks go through ``send_columns`` on two timelines, ``sample`` (sequence: the exact
  output-rate sample index) and ``sim_time`` (duration, rounded to ns; §3.2).

:func:`read_rrd` reads an ``.rrd`` back (``rerun.chunk.RrdReader``, the 0.41 location, §3.6).
Rerun analytics stay off in project commands (:func:`ensure_analytics_disabled`, §3.8).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from bowsim_core.errors import DataFileError, ParameterError
from bowsim_core.mcap_io import BlockSeries, RunReader
from bowsim_core.outputs import InputPath, OutputPath, atomic_output

APPLICATION_ID = "bowsim"
SAMPLE, SIM_TIME = "sample", "sim_time"
STRING, BRIDGE, CONTACT = "/sim/string", "/sim/bridge", "/sim/contact"
CONTROLS, CONFIG, REGIME = "/gesture/controls", "/sim/config", "/classifier/regime"
ORBIT = "/string/orbit"
REGIME_ENTITY = "/classifier/regime"
REGIME_CHANGE = "/classifier/regime_change"
CHANGES_ENTITY = "/classifier/changes"
#: Sample rate assumed for the ``sample`` timeline of the gesture until a signal block is seen.
DEFAULT_OUTPUT_RATE = 44100.0


@dataclass(frozen=True)
class Series:
    """One Rerun entity: ``fields`` of ``topic`` as ``len(fields)`` scalar series."""

    entity: str
    topic: str
    fields: tuple[str, ...]
    names: tuple[str, ...]
    unit: str


SERIES: tuple[Series, ...] = (
    Series("/string/bow_point_velocity", STRING, ("bow_point_velocity", "torsion_velocity"),
           ("v_tr", "w"), "m/s"),
    Series("/string/probe_velocity", STRING, ("probe_velocity_x", "probe_velocity_y"),
           ("v_x", "v_y"), "m/s"),
    Series("/string/probe_displacement", STRING,
           ("probe_displacement_x", "probe_displacement_y"), ("x", "y"), "m"),
    Series("/bridge/force", BRIDGE, ("force_x", "force_y"), ("F_br,X", "F_br,Y"), "N"),
    Series("/bridge/velocity", BRIDGE, ("velocity_x", "velocity_y"), ("V_XB", "V_YB"), "m/s"),
    Series("/contact/velocity", CONTACT, ("sliding_velocity", "contact_velocity"), ("s", "v_c"),
           "m/s"),
    Series("/contact/friction_force", CONTACT, ("friction_force",), ("f",), "N"),
    Series("/contact/state", CONTACT, ("state",), ("state (0 stick, 1 slip-, 2 slip+, 3 free)",),
           "1"),
    Series("/contact/force", CONTACT, ("effective_force", "nominal_force"), ("F_eff", "F_nom"),
           "N"),
    Series("/contact/bow_velocity", CONTACT, ("effective_bow_velocity", "nominal_bow_velocity"),
           ("V_bEff", "v_b"), "m/s"),
    Series("/gesture/force", CONTROLS, ("force",), ("F_nom",), "N"),
    Series("/gesture/velocity", CONTROLS, ("velocity",), ("v_b",), "m/s"),
    Series("/gesture/beta", CONTROLS, ("beta",), ("beta",), "1"),
)
_COLORS = ([31, 119, 180], [255, 127, 14])


def blueprint() -> rrb.Blueprint:
    """The run layout: signals on the left, orbit, regime track and gesture on the right."""
    def ts(name: str, entities: Iterable[str]) -> rrb.TimeSeriesView:
        ents = list(entities)
        return rrb.TimeSeriesView(name=name, origin="/", contents=[f"+ {e}" for e in ents],
                                  plot_legend=rrb.PlotLegend(visible=True))

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                ts("String at the bow and probe", ["/string/bow_point_velocity",
                                                   "/string/probe_velocity"]),
                ts("Bridge force", ["/bridge/force"]),
                ts("Contact: sliding and contact velocity", ["/contact/velocity"]),
                ts("Contact state and friction", ["/contact/state",
                                                  "/contact/friction_force"]),
                ts("F_eff vs F_nom", ["/contact/force"]),
                ts("V_bEff vs v_b", ["/contact/bow_velocity"]),
            ),
            rrb.Vertical(
                rrb.Spatial2DView(name="X-Y orbit at the probe [mm]", origin=ORBIT),
                rrb.StateTimelineView(name="Regime", origin=REGIME_ENTITY),
                ts("Gesture", ["/gesture/force", "/gesture/velocity", "/gesture/beta"]),
                rrb.TextLogView(name="Regime changes", origin=CHANGES_ENTITY),
                row_shares=[3, 1, 2, 1],
            ),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
    )


def comparison_blueprint(components: list[str], labels: tuple[str, str]) -> rrb.Blueprint:
    """Simulation and video (or a second run): overlaid per component, and side by side."""
    ref, other = labels
    overlay = [rrb.TimeSeriesView(name=f"{c}: {ref} and {other} overlaid", origin="/compare",
                                  contents=[f"+ /compare/sim/{c}", f"+ /compare/video/{c}"],
                                  plot_legend=rrb.PlotLegend(visible=True)) for c in components]
    side = rrb.Horizontal(
        rrb.TimeSeriesView(name=ref, origin="/compare/sim"),
        rrb.TimeSeriesView(name=other, origin="/compare/video"), column_shares=[1, 1])
    right = [rrb.TextDocumentView(name="Metrics", origin="/compare/metrics")]
    if len(components) == 2:
        right.insert(0, rrb.Spatial2DView(name="X-Y orbits [mm]", origin="/compare/orbit"))
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*overlay, side), rrb.Vertical(*right),
                       column_shares=[3, 1]),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"))


def _time_columns(sample: np.ndarray, fs: float) -> list[rr.TimeColumn]:
    return [rr.TimeColumn(SAMPLE, sequence=sample),
            rr.TimeColumn(SIM_TIME, duration=sample / fs)]


class RunLogger:
    """Log bowsim messages (decoded to dicts by :class:`~bowsim_core.mcap_io.CdrDecoder`)
    or whole :class:`~bowsim_core.mcap_io.BlockSeries` to a Rerun recording.

    :param rec: the recording stream.
    :param decimate: keep every ``decimate``-th sample of the signal series (1 = all; the
        MCAP stays the complete archive, §3.4).
    """

    def __init__(self, rec: rr.RecordingStream, decimate: int = 1):
        if int(decimate) < 1:
            raise ParameterError("decimate", decimate, "[1, inf)")
        self.rec = rec
        self.decimate = int(decimate)
        self.output_rate = DEFAULT_OUTPUT_RATE
        self.samples_logged = 0
        self._by_topic: dict[str, list[Series]] = {}
        for s in SERIES:
            self._by_topic.setdefault(s.topic, []).append(s)
        for s in SERIES:
            colors = _COLORS[:len(s.fields)]
            rec.log(s.entity, rr.SeriesLines(names=[f"{n} [{s.unit}]" for n in s.names],
                                             colors=colors, widths=[1.0] * len(s.fields)),
                    static=True)

    def log_signals(self, topic: str, sample: np.ndarray, fs: float,
                    arrays: dict[str, np.ndarray]) -> None:
        """Send the series of ``topic`` for samples ``sample`` (int64) at rate ``fs`` [Hz].

        Decimation keeps the samples whose index is a multiple of ``decimate`` (the same
        samples live and offline); the control-rate gesture is never decimated.
        """
        sample = np.asarray(sample, dtype=np.int64)
        if topic == CONTROLS:  # control-rate samples on the output-rate sample timeline
            keep = slice(None)
            t = sample / fs
            index = np.rint(t * self.output_rate).astype(np.int64)
            cols = [rr.TimeColumn(SAMPLE, sequence=index), rr.TimeColumn(SIM_TIME, duration=t)]
        else:
            self.output_rate = fs
            keep = sample % self.decimate == 0
            cols = _time_columns(sample[keep], fs)
        for s in self._by_topic.get(topic, ()):
            block = np.column_stack([np.asarray(arrays[f], dtype=np.float64)[keep]
                                     for f in s.fields])
            self.rec.send_columns(s.entity, indexes=cols,
                                  columns=rr.Scalars.columns(scalars=block))
            self.samples_logged += block.size

    def _orbit(self, sample: np.ndarray, fs: float, arrays: dict[str, np.ndarray]) -> None:
        """One X-Y strip [mm] per block of ``/sim/string`` (logged at its first sample)."""
        keep = np.asarray(sample) % self.decimate == 0
        x = np.asarray(arrays["probe_displacement_x"])[keep] * 1e3
        y = np.asarray(arrays["probe_displacement_y"])[keep] * 1e3
        ok = np.isfinite(x) & np.isfinite(y)
        if not ok.any():
            return
        self.rec.set_time(SAMPLE, sequence=int(sample[0]))
        self.rec.set_time(SIM_TIME, duration=float(sample[0] / fs))
        self.rec.log(ORBIT, rr.LineStrips2D([np.column_stack([x[ok], y[ok]])],
                                            colors=[_COLORS[0]], radii=[0.002]))

    def log_message(self, topic: str, msg: dict[str, Any]) -> None:
        """Log one decoded message of any bowsim topic (unknown topics are ignored)."""
        if topic in (STRING, BRIDGE, CONTACT, CONTROLS):
            rate = msg.get("sample_rate", msg.get("control_rate"))
            n = len(msg[self._by_topic[topic][0].fields[0]])
            sample = int(msg["first_sample"]) + np.arange(n)
            self.log_signals(topic, sample, float(rate), msg)
            if topic == STRING:
                self._orbit(sample, float(rate), msg)
                self.rec.log("/string/probe_position",
                             rr.TextDocument(f"probe at {msg['probe_position']:.4f} m from the "
                                             "bridge"), static=True)
        elif topic == REGIME:
            self.log_regimes(np.array([msg["window_end_sample"]]), float(msg["sample_rate"]),
                             [msg["regime_name"]])
        elif topic == REGIME_CHANGE:
            end = int(msg["window_end_sample"])
            self.rec.set_time(SAMPLE, sequence=end)
            self.rec.set_time(SIM_TIME, duration=end / float(msg["sample_rate"]))
            self.rec.log(CHANGES_ENTITY, rr.TextLog(
                f"{msg['regime_name']} (q={msg['period_ratio']:.3f}, "
                f"k={msg['slips_per_period']:.2f}, d={msg['slip_duty']:.3f}, "
                f"confidence={msg['confidence']:.2f})"))
        elif topic == CONFIG:
            self.rec.log("/config", rr.TextDocument(_config_text(msg), media_type="text/markdown"),
                         static=True)

    def log_regimes(self, end_sample: np.ndarray, fs: float, names: list[str]) -> None:
        """Regime labels as a state track, stamped at each window's end sample."""
        end_sample = np.asarray(end_sample, dtype=np.int64)
        self.rec.send_columns(REGIME_ENTITY, indexes=_time_columns(end_sample, fs),
                              columns=rr.StateChange.columns(state=list(names)))

    def log_series(self, series: BlockSeries) -> None:
        """A whole block topic (concatenated by the reader); gap samples are left out."""
        idx = np.flatnonzero(series.valid)
        arrays = {k: v[idx] for k, v in series.signals.items()}
        sample = series.first_sample + idx
        self.log_signals(series.topic, sample, series.sample_rate, arrays)
        if series.topic == STRING:
            self._orbits(series)

    def _orbits(self, series: BlockSeries) -> None:
        bounds = series.block_first_samples - series.first_sample
        ends = np.append(bounds[1:], series.n_samples)
        for b, e in zip(bounds, ends, strict=True):
            if series.valid[b]:
                self._orbit(series.sample_index[b:e], series.sample_rate,
                            {k: series.signals[k][b:e] for k in
                             ("probe_displacement_x", "probe_displacement_y")})


def _config_text(cfg: dict[str, Any]) -> str:
    keys = ("run_id", "software_version", "git_revision", "body", "dual_polarization",
            "sample_rate", "output_sample_rate", "gesture_source")
    lines = [f"* **{k}**: {cfg[k]}" for k in keys if k in cfg]
    return "# Run configuration\n\n" + "\n".join(lines) + (
        "\n\n```yaml\n" + cfg.get("parameters_yaml", "") + "\n```\n")


# ---------------------------------------------------------------------------------------------
# Offline conversion MCAP -> RRD


@dataclass(frozen=True)
class RegimeSpan:
    """A run of equal regime labels: windows ending in ``[start_s, end_s]`` [s]."""

    regime: str
    start_s: float
    end_s: float
    windows: int


def regime_timeline(reader: RunReader, topic: str = REGIME) -> list[RegimeSpan]:
    """Consecutive equal labels of ``topic`` merged into spans (empty if no labels)."""
    if topic not in reader.topics:
        return []
    tab = reader.table(topic)
    if not tab:
        return []
    t = tab["window_end_sample"] / tab["sample_rate"]
    names = [str(n) for n in tab["regime_name"]]
    spans: list[RegimeSpan] = []
    for i, name in enumerate(names):
        if spans and spans[-1].regime == name:
            s = spans[-1]
            spans[-1] = RegimeSpan(name, s.start_s, float(t[i]), s.windows + 1)
        else:
            spans.append(RegimeSpan(name, float(t[i]), float(t[i]), 1))
    return spans


def format_regime_timeline(spans: list[RegimeSpan]) -> str:
    """Human-readable table of regime spans."""
    if not spans:
        return "regime timeline: no /classifier/regime labels in the run"
    rows = [f"  {s.start_s:8.3f} s - {s.end_s:8.3f} s  {s.regime:<16s} ({s.windows} windows)"
            for s in spans]
    return "regime timeline (window end times):\n" + "\n".join(rows)


@dataclass(frozen=True)
class ConversionReport:
    """What :func:`mcap_to_rrd` wrote."""

    rrd_path: Path
    recording_id: str
    samples: int           # scalar values logged (samples x series)
    labels: int
    orbits: int


def _run_id(reader: RunReader) -> str:
    prov = reader.metadata().get("bowsim", {})
    if prov.get("run_id"):
        return prov["run_id"]
    if CONFIG in reader.topics:
        msgs = reader.messages(CONFIG)
        if msgs:
            return str(msgs[-1]["run_id"])
    return Path(str(reader.path)).stem


def mcap_to_rrd(mcap_path: str | os.PathLike, rrd_path: str | os.PathLike, *,
                decimate: int = 1) -> ConversionReport:
    """Convert a recorded run to an ``.rrd`` with the bowsim blueprint.

    The recording id is the run id, so a video trace logged by ``bowsim compare`` with the
    same id merges with it in the viewer (§3.1). The file appears under ``rrd_path`` only
    once complete (:func:`~bowsim_core.outputs.atomic_output`).
    """
    rrd_path = Path(rrd_path)
    with RunReader(mcap_path) as reader, atomic_output(rrd_path) as tmp:
        run_id = _run_id(reader)
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=run_id)
        rec.save(tmp, default_blueprint=blueprint())
        log = RunLogger(rec, decimate=decimate)
        orbits = 0
        for topic in (STRING, BRIDGE, CONTACT, CONTROLS):  # signals first: output rate known
            if topic not in reader.topics or reader.message_count(topic) == 0:
                continue
            for seg in reader.segments(topic):
                log.log_series(seg)
                if topic == STRING:
                    orbits += int(seg.valid[seg.block_first_samples - seg.first_sample].sum())
        labels = 0
        if REGIME in reader.topics and reader.message_count(REGIME):
            tab = reader.table(REGIME)
            log.log_regimes(tab["window_end_sample"], float(tab["sample_rate"][0]),
                            [str(n) for n in tab["regime_name"]])
            labels = len(tab["regime_name"])
        for topic in (REGIME_CHANGE, CONFIG):
            if topic in reader.topics:
                for m in reader.messages(topic):
                    log.log_message(topic, m)
        rec.flush()
        rec.disconnect()
    return ConversionReport(rrd_path, run_id, log.samples_logged, labels, orbits)


# ---------------------------------------------------------------------------------------------
# Reading .rrd files back (the API moved three times; keep it in this one helper, §3.6)


@dataclass
class RrdEntity:
    """Rows logged to one entity of an ``.rrd`` (non-static chunks)."""

    rows: int
    timelines: dict[str, np.ndarray]
    components: set[str]
    scalars: np.ndarray | None = None   # (rows, k) for Scalars entities


def read_rrd(path: str | os.PathLike) -> tuple[list[str], dict[str, RrdEntity]]:
    """Recording ids and, per entity path, the rows, timelines [int64] and scalar values."""
    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.is_file():
        raise DataFileError(path, None, "no such .rrd file")
    try:
        rd = RrdReader(str(path))
        rec_ids = [str(getattr(r, "recording_id", r)) for r in rd.recordings()]
        chunks = list(rd.stream().to_chunks())
    except Exception as exc:  # noqa: BLE001 (rerun raises assorted types for bad files)
        raise DataFileError(path, None, f"not a readable .rrd file ({exc})") from exc
    out: dict[str, RrdEntity] = {}
    for c in chunks:
        if c.is_static:
            continue
        rb = c.to_record_batch()
        ent = out.setdefault(str(c.entity_path), RrdEntity(0, {}, set()))
        ent.rows += c.num_rows
        for name in c.timeline_names:
            col = rb.column(name).cast("int64").to_numpy()
            ent.timelines[name] = np.concatenate([ent.timelines.get(name, np.zeros(0, np.int64)),
                                                  col])
        for field in rb.schema.names:
            if ":" in field:
                ent.components.add(field)
            if field.endswith("Scalars:scalars"):
                vals = np.array(rb.column(field).to_pylist(), dtype=np.float64)
                vals = vals.reshape(len(vals), -1)
                ent.scalars = vals if ent.scalars is None else np.vstack([ent.scalars, vals])
    return rec_ids, out


# ---------------------------------------------------------------------------------------------
# Analytics, open command, CLI


def ensure_analytics_disabled() -> None:
    """Turn Rerun analytics off (``rerun analytics disable``) unless already off (§3.8)."""
    cfg_dir = Path(os.environ.get("XDG_CONFIG_HOME", Path.home() / ".config")) / "rerun"
    try:
        if json.loads((cfg_dir / "analytics.json").read_text()).get("analytics_enabled") is False:
            return
    except (OSError, ValueError):
        pass
    exe = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if exe:
        subprocess.run([exe, "analytics", "disable"], capture_output=True, timeout=30,
                       check=False)


def open_command(rrd_path: str | os.PathLike) -> str:
    """The shell command that opens ``rrd_path`` in the Rerun viewer of this environment."""
    venv_rerun = Path(sys.executable).parent / "rerun"
    exe = str(venv_rerun) if venv_rerun.is_file() else "rerun"
    return f"{exe} {Path(rrd_path).resolve()}"


def print_open_command(rrd_path: str | os.PathLike) -> str:
    """Print (and return) the command that opens the ``.rrd`` in Rerun."""
    cmd = open_command(rrd_path)
    print(f"open in Rerun:  {cmd}")
    print("                (no display here? add --web-viewer and open the printed URL)")
    return cmd


def build_parser(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``bowsim rrd``."""
    parser.add_argument("run", type=InputPath, help="recorded run (.mcap)")
    parser.add_argument("-o", "--output", type=OutputPath, required=True,
                        help=".rrd file to write")
    parser.add_argument("--decimate", type=int, default=1,
                        help="keep every N-th sample of the signal series (default 1: all)")


def report_run(mcap_path: str | os.PathLike, rrd_path: str | os.PathLike, *,
               decimate: int = 1) -> ConversionReport:
    """Convert a run to ``.rrd`` and print its regime timeline, the file paths and the command
    that opens it in Rerun (what ``bowsim rrd`` and ``make demo`` show)."""
    rep = mcap_to_rrd(mcap_path, rrd_path, decimate=decimate)
    with RunReader(mcap_path) as reader:
        print(format_regime_timeline(regime_timeline(reader)))
    print(f"run:    {Path(mcap_path).resolve()}")
    print(f"rerun:  {rep.rrd_path.resolve()} (recording {rep.recording_id}, {rep.samples} "
          f"scalar samples, {rep.labels} regime labels, {rep.orbits} orbit strips)")
    print_open_command(rep.rrd_path)
    return rep


def run(args: argparse.Namespace) -> int:
    """``bowsim rrd RUN.mcap -o RUN.rrd``."""
    ensure_analytics_disabled()
    report_run(args.run, args.output, decimate=args.decimate)
    return 0
