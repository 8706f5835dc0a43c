"""Guettler diagrams (issue 18): (a, F) grids of attacks from rest at a fixed β.

Each cell starts the string at rest and the bow at speed a·t up to ``v_final`` (then held),
at constant F and β (`bowsim_core.gesture.script.attack_speed`), and classifies the transient
(`bowsim_core.analysis.guettler.classify_transient`) and, by §14, the last 0.4 of the run
after the slowest attack has reached ``v_final``. Execution and storage are
`bowsim_core.analysis.sweep`'s; the complete table is ``diagram.csv``. Wedge edges: per
acceleration column, the smallest and the largest force of a perfect attack; each edge is
fitted by a line through the origin, F = k·a, and by a free line F = k·a + c.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence

import numpy as np

from bowsim_core.analysis import classifier, guettler, sweep
from bowsim_core.analysis.schelleng import log_grid, preset_params
from bowsim_core.errors import ParameterError
from bowsim_core.model.params import ModelParams, check_beta
from bowsim_core.model.states import REGIME_CODE

FORMAT = "bowsim-guettler-1"
COLUMNS = ("i", "j", "a", "F", "reached", "time_s", "periods", "kind", "kind_code", "perfect",
           "n_slips", "first_slip_s", "regime", "code")
"""Per cell: grid indices, acceleration a [m/s²], force F [N], the transient (reached 0/1,
time [s] from the bow start, periods before Helmholtz motion, kind, perfect 0/1, slip count,
first slip [s]) and the §14 label of the settled run (module docstring)."""
TABLE = sweep.Table(COLUMNS, frozenset({"i", "j", "reached", "periods", "kind_code",
                                        "perfect", "n_slips", "code"}),
                    frozenset({"kind", "regime"}),
                    lambda row: "" if row["kind"] in guettler.KIND_CODE
                    and row["regime"] in REGIME_CODE else "unknown kind or regime")
SETTLE_S = 0.2
"""Default run length after the slowest attack reaches its final speed [s] [E]."""
ACCEPT_S = (0.05, 0.09)
"""Acceptance limits of a pre-Helmholtz transient [s]: prolonged periods, multiple slipping
(Guettler & Askenfelt 1997) [L]."""


@dataclasses.dataclass(frozen=True)
class GuettlerConfig:
    """One Guettler diagram: a model, β, an (a, F) grid and the attack.

    Attributes
    ----------
    params : ModelParams
    beta : float
        Bow position (fraction of L).
    accels, forces : tuple of float
        Accelerations [m/s²] and forces [N], increasing.
    v_final : float
        Bow speed after the attack [m/s]. The default 0.1 m/s [E] puts the steady-state
        F_max at β = 0.1 (about 1.7 N, hyperbolic §15.2) near the top of the force grid, so
        that the grid probes the transients rather than the steady-state limit.
    duration : float
        Seconds per run (long enough for the slowest attack to reach ``v_final``).
    preset : str
        Feature preset name (M1…M5, `bowsim_core.analysis.schelleng.PRESETS`) or "".
    """

    params: ModelParams
    beta: float
    accels: tuple[float, ...]
    forces: tuple[float, ...]
    v_final: float = 0.1
    duration: float = 0.0
    preset: str = ""
    FORMAT = FORMAT

    def __post_init__(self) -> None:
        """Check the grids, β, v_final and duration (default: slowest ramp plus ``SETTLE_S``)."""
        for name, lo in (("accels", 0.0), ("forces", 0.0)):
            vals = np.asarray(getattr(self, name), float)
            if vals.ndim != 1 or vals.size == 0 or not np.all(np.isfinite(vals)):
                raise ParameterError(name, getattr(self, name), "a non-empty list of numbers")
            if np.any(np.diff(vals) <= 0) or vals[0] <= lo:
                raise ParameterError(name, tuple(vals), "strictly increasing values > 0")
            object.__setattr__(self, name, tuple(float(v) for v in vals))
        check_beta(self.beta)
        if not (math.isfinite(self.v_final) and self.v_final > 0):
            raise ParameterError("v_final", self.v_final, "(0, inf) m/s")
        if self.duration == 0.0:
            object.__setattr__(self, "duration", self.v_final / self.accels[0] + SETTLE_S)
        ramp = self.v_final / self.accels[0]
        shortest = ramp + (classifier.min_window(self.params.numerics.fs,
                                                 self.params.string.f0) + 2) / (
            classifier.RUN_WINDOW_FRACTION * self.params.numerics.fs)
        if not (math.isfinite(self.duration) and self.duration >= shortest):
            raise ParameterError("duration", self.duration, f"[{shortest:.3g}, inf) s",
                                 "the slowest attack must reach v_final, and the last 0.4 of "
                                 "the run be long enough to classify")

    @classmethod
    def from_preset(cls, name: str, beta: float = 0.1, *, n_a: int = 20, a: tuple = (0.2, 6.0),
                    n_force: int = 20, force: tuple = (0.05, 2.0), v_final: float = 0.1,
                    duration: float = 0.0, forward_slip: bool = True,
                    base: ModelParams | None = None) -> GuettlerConfig:
        """Return the diagram for seed map ``name``'s features on log-spaced grids.

        Issue 18 defaults: a 0.2–6 m/s², F 0.05–2 N, 20 × 20.
        """
        return cls(preset_params(name, forward_slip, base), beta,
                   tuple(log_grid("n_a", n_a, *a)), tuple(log_grid("n_force", n_force, *force)),
                   v_final, duration, name)

    @property
    def cells(self) -> list[tuple[int, int]]:
        """All (i, j) grid indices, acceleration-major."""
        return [(i, j) for i in range(len(self.accels)) for j in range(len(self.forces))]

    def identity(self) -> dict:
        """Everything that determines the table (compared on resume)."""
        return {"preset": self.preset, "params": self.params.to_dict(), "beta": self.beta,
                "accels": list(self.accels), "forces": list(self.forces),
                "v_final": self.v_final, "duration": self.duration,
                "n_helmholtz": guettler.N_HELMHOLTZ}

    def matches(self, metadata: dict) -> bool:
        """Whether a stored sweep's ``metadata.json`` describes this configuration."""
        return sweep.matches(self, metadata)


def run_cells(cfg: GuettlerConfig, cells: Sequence[tuple[int, int]]) -> list[dict]:
    """Simulate and classify a batch of cells (the unit of work of every engine).

    One ``Simulator`` (one β, without the probe output) serves them all, reset to rest for
    each.
    """
    from bowsim_core.gesture.script import attack_speed
    from bowsim_core.model.simulator import Simulator

    p = cfg.params
    fs, f0, f_c = p.numerics.fs, p.string.f0, p.numerics.f_c
    sim = Simulator(p, cfg.beta, initial="rest", probe=False)
    t = np.arange(int(round(cfg.duration * fs))) / fs
    settled = int(math.ceil(cfg.v_final / cfg.accels[0] * fs))  # every attack at v_final
    rows = []
    for i, j in cells:
        a, F = cfg.accels[i], cfg.forces[j]
        sim.reset()
        blk = sim.step(t.size, v_b=attack_speed(t, a, cfg.v_final), F=F)
        tr = guettler.classify_transient(blk.state, fs, f0, cfg.beta, f_c)
        lab = classifier.classify_run(blk.bridge_force_x[settled:], blk.state[settled:], fs,
                                      f0, cfg.beta, cfg.v_final, f_c, Z0=p.string.Z0)
        rows.append({"i": i, "j": j, "a": a, "F": F, "reached": int(tr.reached),
                     "time_s": tr.time_s, "periods": tr.periods, "kind": tr.kind,
                     "kind_code": guettler.KIND_CODE[tr.kind], "perfect": int(tr.perfect),
                     "n_slips": tr.n_slips, "first_slip_s": tr.first_slip_s,
                     "regime": lab.regime, "code": lab.code})
    return rows


@dataclasses.dataclass(frozen=True)
class EdgeFit:
    """An edge F_edge(a) fitted by a line through the origin, a free line and a power law.

    ``k`` [N s²/m] of F = k·a through the origin and its RMS residual [N]; ``k_free`` and ``c`` [N]
    of the free line F = k_free·a + c; ``power`` p of the power law F = C·a^p (1 for a line through
    the origin); ``n`` points.
    """

    k: float
    rms: float
    k_free: float
    c: float
    power: float
    n: int


def fit_edge(a: np.ndarray, F: np.ndarray) -> EdgeFit:
    """Least-squares lines through (a, F) points: through the origin, and free (n >= 2)."""
    a, F = np.asarray(a, float), np.asarray(F, float)
    if a.size == 0:
        return EdgeFit(math.nan, math.nan, math.nan, math.nan, math.nan, 0)
    k = float(a @ F / (a @ a))
    rms = float(np.sqrt(np.mean((F - k * a) ** 2)))
    if np.unique(a).size < 2:
        return EdgeFit(k, rms, math.nan, math.nan, math.nan, int(a.size))
    k_free, c = np.polyfit(a, F, 1)
    power = np.polyfit(np.log(a), np.log(F), 1)[0]
    return EdgeFit(k, rms, float(k_free), float(c), float(power), int(a.size))


@dataclasses.dataclass
class GuettlerDiagram:
    """A (possibly incomplete) Guettler diagram: grid, rows (``COLUMNS``), metadata."""

    accels: np.ndarray
    forces: np.ndarray
    rows: list[dict]
    metadata: dict

    @property
    def complete(self) -> bool:
        """Whether every cell of the grid has a row."""
        return len(self.rows) == self.accels.size * self.forces.size

    def grid(self, column: str) -> np.ndarray:
        """One numeric column as an (n_a, n_F) array (missing cells NaN)."""
        g = np.full((self.accels.size, self.forces.size), math.nan)
        for r in self.rows:
            g[r["i"], r["j"]] = r[column]
        return g

    @property
    def perfect(self) -> np.ndarray:
        """(n_a, n_F) bools: perfect attacks."""
        return self.grid("perfect") == 1

    def _extremes(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the smallest and the largest force of ``cells`` (n_a, n_F) [N] per acceleration.

        NaN in a column without one.
        """
        F = np.where(cells, self.forces[None, :], np.nan)
        lo = np.array([np.nanmin(r) if np.any(np.isfinite(r)) else np.nan for r in F])
        hi = np.array([np.nanmax(r) if np.any(np.isfinite(r)) else np.nan for r in F])
        return lo, hi

    def _fit(self, edge: np.ndarray) -> EdgeFit:
        ok = np.isfinite(edge)
        return fit_edge(self.accels[ok], edge[ok])

    def wedge(self) -> dict[str, EdgeFit]:
        """Fits of the lower and upper edges of the perfect attacks (module docstring)."""
        lo, hi = self._extremes(self.perfect)
        return {"lower": self._fit(lo), "upper": self._fit(hi)}

    def prolonged_edge(self) -> EdgeFit:
        """Fit the smallest force per acceleration whose transient has prolonged periods.

        Those are transients of kind prolonged or both; the fit is Guettler's upper edge where no
        wedge of perfect attacks appears.
        """
        kind = self.grid("kind_code")
        cells = np.isin(kind, [guettler.KIND_CODE["prolonged"], guettler.KIND_CODE["both"]])
        return self._fit(self._extremes(cells)[0])

    def write_csv(self, path: str | os.PathLike) -> None:
        """Write the rows to ``path`` as the diagram's CSV table."""
        TABLE.write(path, self.rows)


def run_diagram(cfg: GuettlerConfig, out_dir: str | os.PathLike | None = None, *,
                resume: bool = False, **engine) -> GuettlerDiagram:
    """Run (or resume) a diagram.

    It runs `bowsim_core.analysis.sweep.run_sweep` with its ``engine`` keywords: workers, scheduler,
    dask_local, batch, max_cells, progress, on_row.
    """
    warm = dataclasses.replace(cfg, accels=(cfg.accels[-1],), duration=0.0)
    done, meta = sweep.run_sweep(
        cfg, run_cells, TABLE, out_dir, warm=lambda: run_cells(warm, [(0, 0)]),
        metadata={"transient": {"N_HELMHOLTZ": guettler.N_HELMHOLTZ,
                                "PERIOD_TOL": guettler.PERIOD_TOL}},
        desc=f"guettler {cfg.preset or 'diagram'} beta={cfg.beta:g}", resume=resume, **engine)
    diagram = GuettlerDiagram(np.asarray(cfg.accels), np.asarray(cfg.forces),
                              sorted(done.values(), key=lambda r: (r["i"], r["j"])), meta)
    if out_dir is not None and diagram.complete:
        diagram.write_csv(os.path.join(out_dir, "diagram.csv"))
    return diagram


def load_diagram(out_dir: str | os.PathLike) -> GuettlerDiagram:
    """Load a stored diagram (``diagram.csv`` if complete, else ``cells.csv``).

    :raises DataFileError: missing or malformed files.
    """
    rows, meta, accels, forces = sweep.load_stored(out_dir, TABLE, "diagram.csv",
                                                   "Guettler diagram", ("accels", "forces"))
    return GuettlerDiagram(np.asarray(accels, float), np.asarray(forces, float), rows, meta)
