"""A live run's model: the bow-placement rule, a per-β cache, decimation, the finite check.

`LiveModel` is what a streaming front end (the ROS simulator node) steps block by block. Each
block goes to the current simulator by the one placement rule (`Simulator.placement`, spec
§4.5): kept, slid along the string, or re-placed by a simulator built for the block's first β
(kept in a small per-β cache of the parameter set). The block is decimated to the output rate
(`bowsim_core.model.decimate.Decimator`) and checked for non-finite values. A failing block
never raises: its `LiveBlock` says why.
"""

from __future__ import annotations

import collections
import dataclasses
import time

from bowsim_core.model.base import SignalBlock, non_finite_fields
from bowsim_core.model.decimate import Decimator
from bowsim_core.model.initial import SAWTOOTH
from bowsim_core.model.moving import tables as moving_tables
from bowsim_core.model.params import Controls
from bowsim_core.model.simulator import REPLACE, SLIDE, Simulator
from bowsim_core.model.warmup import ensure_compiled

__all__ = ["LiveBlock", "LiveModel"]

CACHE_SIZE = 8
"""Simulators kept per parameter set, one per bow position re-placed to."""


@dataclasses.dataclass(frozen=True)
class LiveBlock:
    """One stepped block of a `LiveModel`.

    Attributes
    ----------
    out : SignalBlock or None
        The block at the output rate; None if it failed.
    error : str
        Why it failed ("" if it did not).
    ms : float
        Compute time [ms].
    placement : str
        How the bow followed the block: `KEEP`, `SLIDE` or `REPLACE`.
    replaced : bool
        A re-placement succeeded.
    refused : str
        Why a re-placement failed ("" if none did); the bow stayed where it was.
    """

    out: SignalBlock | None
    error: str
    ms: float
    placement: str
    replaced: bool = False
    refused: str = ""


class LiveModel:
    """The model of a live run (module docstring).

    :param params: `bowsim_core.model.params.ModelParams`.
    :param beta: the bow position to start at, in (0, 0.5).
    :param initial: every run's start, ``"sawtooth"`` or ``"rest"``.
    :param beta_tolerance: relative change of β that moves the bow (`Simulator.placement`).
    :param warm: (F [N], v_b [m/s]) of one step that compiles the kernels now, not at the
        first block.

    The moving bow's kernels and end-filter tables are prepared here too, so that a
    gesture's first slide does not stall the run.
    """

    def __init__(self, params, beta: float, *, initial: str = SAWTOOTH,
                 beta_tolerance: float = 1e-3, warm: tuple[float, float] = (0.0, 0.0)) -> None:
        self.params, self.initial = params, initial
        self.beta_tolerance = float(beta_tolerance)
        self.fs = float(params.numerics.fs)
        self._sims: collections.OrderedDict[float, Simulator] = collections.OrderedDict()
        ensure_compiled("moving")
        moving_tables(params)
        self.sim = self._simulator(beta)
        self.sim.step(1, v_b=warm[1], F=warm[0])
        self.reset()

    @property
    def beta(self) -> float:
        """The current bow position."""
        return self.sim.beta

    def reset(self) -> None:
        """Back to the run's start at sample 0 (the current bow position, a fresh decimator)."""
        self.sim.reset()
        self.decimator = Decimator(self.fs, self.params.numerics.output_rate)

    def _simulator(self, beta: float) -> Simulator:
        """Return a simulator at ``beta`` from the cache, reset, or a new one."""
        key = round(float(beta), 12)
        if key in self._sims:
            self._sims.move_to_end(key)
            self._sims[key].reset()
            return self._sims[key]
        sim = Simulator(self.params, beta=key, initial=self.initial)
        self._sims[key] = sim
        while len(self._sims) > CACHE_SIZE:
            self._sims.popitem(last=False)
        return sim

    def step(self, n0: int, controls: Controls, beta_range: tuple[float, float]) -> LiveBlock:
        """Step one block starting at internal sample ``n0``.

        :param controls: the controls per internal sample; :param beta_range: the (min, max)
            of their β.
        """
        beta = controls.beta
        t0 = time.perf_counter()
        how = self.sim.placement(*beta_range, self.beta_tolerance)
        replaced, refused = False, ""
        if how == REPLACE:  # a run's start, or outside the moving path's range
            try:
                self.sim = self._simulator(float(beta[0]))
                replaced = True
            except (ValueError, ArithmeticError) as exc:  # the old bow position stays
                refused = f"cannot re-place the bow at beta = {beta[0]:.6g}: {exc}"
        try:  # slide the bow (spec §4.5), or step at the (new) model's beta
            blk = self.sim.step(len(beta), v_b=controls.v_b, F=controls.F,
                                beta=beta if how == SLIDE else None)
            out = self.decimator(dataclasses.replace(blk, first_sample=n0))
        except Exception as exc:  # a live run must survive a failing step
            return LiveBlock(None, f"model step failed ({type(exc).__name__}: {exc})", 0.0,
                             how, replaced, refused)
        bad = non_finite_fields(out)
        if bad:
            return LiveBlock(None, f"non-finite {', '.join(bad)} at sample {out.first_sample}",
                             0.0, how, replaced, refused)
        return LiveBlock(out, "", (time.perf_counter() - t0) * 1e3, how, replaced, refused)

    @property
    def moving_range(self) -> tuple[float, float]:
        """[β_min, β_max) of the moving-bow path (`Simulator.moving_range`)."""
        return self.sim.moving_range
