"""The two simulation APIs: offline `simulate` and streaming `Simulator` (one kernel).

Both drive the step loops of `bowsim_core.model.kernel` with state kept in arrays, so the
same inputs give bit-identical outputs however a run is cut into blocks. Outputs are the §12
signals at the internal rate f_s (`bowsim_core.model.base.SignalBlock`), decimated to
44.1 kHz on request (`bowsim_core.model.decimate.Decimator`). The base model (`_Model`)
lives here; the full model in `bowsim_core.model.full`, the moving bow (§4.5) in
`bowsim_core.model.moving`. Output conventions: docs/architecture.md.
"""


from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from bowsim_core.errors import ParameterError
from bowsim_core.model.base import (
    OUT_FIELDS,
    SignalBlock,
    model_diagnostics,
    one_blas_thread,
    probe_filter,
    run_fixed,
    shared_scalars,
    signal_block,
    start,
)
from bowsim_core.model.decimate import Decimator
from bowsim_core.model.fftconv import build_bank
from bowsim_core.model.initial import SAWTOOTH, check_initial
from bowsim_core.model.kernel import (
    CH_DB,
    CH_DF,
    CH_E,
    CH_TB,
    CH_TF,
    N_CH_BASE,
    N_CS,
    N_IS,
    N_ROLES,
    O_PDX,
    O_PVX,
    P_ZC,
    P_ZEFF,
    R_TB,
    R_TF,
    R_XB,
    R_XF,
    S_PROBE_X,
    Junctions,
    Scalars,
    modal_arrays,
)
from bowsim_core.model.params import validate_controls
from bowsim_core.model.reflection import string_filters
from bowsim_core.model.warmup import ensure_compiled

__all__ = ["Run", "Simulator", "simulate"]



class _Model:
    """Everything the kernel needs for one parameter set and bow position."""

    def __init__(self, params, beta: float, block_override: int | None = None,
                 probe: bool = True) -> None:
        validate_controls(beta=beta)
        self.params, self.beta = params, float(beta)
        s, num, feat = params.string, params.numerics, params.features
        self.fs = float(num.fs)
        self.f0 = float(s.f0)
        self.modal = feat.body != "rigid"  # core II features use full.FullModel
        self.core2 = False
        self.n_free = 0  # no beta-independent convolvers (`bowsim_core.model.moving`)
        self.filters = string_filters(params, beta)
        specs = [(CH_E if self.modal else CH_DB, self.filters["string_bridge"]),
                 (CH_DF, self.filters["string_finger"])]
        roles = np.full(N_ROLES, -1, np.int64)
        roles[R_XB], roles[R_XF] = 0, 1
        if feat.torsion:
            specs += [(CH_TB, self.filters["torsion_bridge"]),
                      (CH_TF, self.filters["torsion_finger"])]
            roles[R_TB], roles[R_TF] = 2, 3
        self.roles = roles
        self.bank = build_bank([(ch, f.offset, f.kernel) for ch, f in specs], N_CH_BASE,
                               block_override)
        self.probe = probe_filter(self, probe)
        self.probe_finger = float(num.probe_position) > self.beta * s.L
        shared_scalars(self, ((O_PVX, O_PDX, S_PROBE_X),))
        Z0, Zt = float(s.Z0), float(s.Z_t)
        Zeff = 1.0 / (1.0 / Z0 + 1.0 / Zt) if feat.torsion else Z0  # (T1)
        self.pv[P_ZEFF] = self.pv[P_ZC] = Zeff  # (L1) without the longitudinal hair
        body = None
        if self.modal:
            from bowsim_core.io.data import load_body_table
            from bowsim_core.model.body import ModalBody

            body = ModalBody.from_table(load_body_table(params.body.table), self.fs, Z0,
                                        feat.body)
        self.junc = Junctions(*modal_arrays(body), *modal_arrays(None))
        self.cs = np.zeros(N_CS)
        self.istate = np.zeros(N_IS, np.int64)
        self.scal = Scalars(self.roles, self.pv, self.flags, self.cs, self.istate)

    def diagnostics(self) -> dict:
        """Per-filter design diagnostics plus the convolver layout (spec §12)."""
        return model_diagnostics(self, list(self.filters.values()))

    def reset(self, F0: float, v_b0: float, initial: str = SAWTOOTH) -> None:
        """Start for bow speed v_b0 (§11): X histories of ``initial``, everything else zero.

        The contact state is stick.
        """
        start(self, F0, v_b0, initial)

    def run(self, n0: int, F, v_b, f_drive) -> SignalBlock:
        """Advance by len(v_b) steps from global step n0."""
        return run_fixed(self, n0, F, v_b, f_drive)



def _control(value, n: int, name: str) -> np.ndarray:
    """Broadcast a scalar or length-n control to a float64 array."""
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 0:
        return np.full(n, float(a))
    if a.shape != (n,):
        raise ParameterError(name, f"array of shape {a.shape}", f"a scalar or shape ({n},)")
    return np.ascontiguousarray(a)


def _beta_control(beta, n: int) -> np.ndarray | None:
    """Validate an optional bow position (scalar or length-n array) and broadcast it."""
    if beta is None:
        return None
    b = np.asarray(beta, dtype=np.float64)
    if b.ndim and b.shape != (n,):
        raise ParameterError("beta", f"array of shape {b.shape}", f"a scalar or shape ({n},)")
    validate_controls(beta=b)
    return np.full(n, float(b)) if b.ndim == 0 else np.ascontiguousarray(b)


class _MovingRun:
    """Adapter giving `bowsim_core.model.moving.MovingModel` the `_Model` interface."""

    def __init__(self, fixed) -> None:
        from bowsim_core.model.full import uses_full_model
        from bowsim_core.model.moving import MovingModel

        if not uses_full_model(fixed.params.features):  # the "full" group has its moving bow
            ensure_compiled("moving")
        with one_blas_thread():
            self.model = MovingModel(fixed)
        self.fs = fixed.fs
        self.probe = fixed.probe_on
        self.target = fixed.beta  # the last commanded (raw) beta

    def reset(self, F0: float, v_b0: float, initial: str) -> None:
        self.model.reset(F0, v_b0, initial)

    def diagnostics(self) -> dict:
        return self.model.diagnostics()

    def run(self, n0: int, F, v_b, f_drive, beta=None) -> SignalBlock:
        if beta is None:
            beta = np.full(v_b.size, self.target)
        elif beta.size:
            self.target = float(beta[-1])
        ok, out, st, bs = self.model.run(n0, F, v_b, f_drive, beta)
        return signal_block(ok, self.model.core2, n0, self.fs, out, st, F, v_b, bs,
                            "moving beta", self.probe)


# ---------------------------------------------------------------------------------------------
# public APIs
# ---------------------------------------------------------------------------------------------


KEEP, SLIDE, REPLACE = "keep", "slide", "replace"
"""How the bow follows a block's bow positions (`Simulator.placement`)."""


class Simulator:
    """Streaming simulator: advances block by block, keeping the state between calls.

    :param params: `bowsim_core.model.params.ModelParams`.
    :param beta: initial bow position x_b/L in (0, 0.5).
    :param moving_beta: use the moving-bow path (spec §4.5) from the start even while beta
        is constant (comparisons and tests); by default the simulator runs the fixed-beta
        reflection-function path and switches to the moving-bow path, for good, at the first
        sample whose beta differs from the current one (every feature set). The switch
        rebuilds the delay lines from the departure histories
        (`bowsim_core.model.moving.MovingModel.take_over`). The switch happens at the same sample
        however a run is cut into blocks, so streaming equals offline.
    :param initial: ``"sawtooth"`` (the §11 start) or ``"rest"`` (string, torsion, body,
        hair and stick all at rest: an attack, `bowsim_core.analysis.guettler`).
    :param probe: False leaves out the probe output (feed-forward, so every other field is
        the same bit for bit): its filter is not built or run, and the probe fields are NaN.
        Map cells, which classify the bridge force, run without it.

    The start is laid down at the first `step` after construction or `reset`, for the bow
    speed and force of that step's first sample.
    """

    def __init__(self, params, beta: float, *, moving_beta: bool = False,
                 initial: str = SAWTOOTH, probe: bool = True,
                 _block_override: int | None = None) -> None:
        from bowsim_core.model.full import FullModel, uses_full_model
        from bowsim_core.model.moving import beta_range

        full = uses_full_model(params.features)  # core II: §7-9
        ensure_compiled("full" if full else "base")  # kernels from numba's cache, bit-identical
        model = FullModel if full else _Model
        with one_blas_thread():
            self._fixed = model(params, beta, _block_override, probe)
        self.params = params
        self.fs = self._fixed.fs
        self.moving_range = beta_range(params)
        """[beta_min, beta_max) of the moving-bow path (`bowsim_core.model.moving.beta_range`)."""
        self._moving_always = bool(moving_beta)
        self.initial = check_initial(initial)
        self.reset()

    def reset(self) -> None:
        """Go back to the start of ``initial`` (laid down at the next step) and step 0.

        The run restarts on the fixed-beta path at the constructor's beta (unless
        ``moving_beta``).
        """
        self.n = 0
        self._started = False
        self._model = _MovingRun(self._fixed) if self._moving_always else self._fixed
        self.beta = self._fixed.beta

    @property
    def moving(self) -> bool:
        """Whether the simulator runs the moving-bow path (spec §4.5)."""
        return isinstance(self._model, _MovingRun)

    @property
    def diagnostics(self) -> dict:
        """Filter design diagnostics and convolver layout (spec §12)."""
        return self._model.diagnostics()

    def placement(self, beta_lo: float, beta_hi: float, tolerance: float = 0.0) -> str:
        """How the bow follows a block whose bow positions span [beta_lo, beta_hi].

        The one bow-placement rule (spec §4.5), used by `step` and by the ROS simulator node:

        * `KEEP`: on the fixed-beta path, every position within ``tolerance`` (relative) of
          the current beta: step with the current one;
        * `SLIDE`: the bow moves along the string (the moving-bow path, every feature set),
          for any move during a run while every position is inside `moving_range`;
        * `REPLACE`: at a run's start (before its first step), or where a position leaves
          `moving_range`: a new model at the block's first beta, from the §11 start.
        """
        moved = max(beta_hi - self.beta, self.beta - beta_lo) > tolerance * self.beta
        if not self.moving and not moved:
            return KEEP
        if not self._started and not self.moving:
            return REPLACE
        lo, hi = self.moving_range
        return SLIDE if lo <= beta_lo and beta_hi < hi else REPLACE

    def step(self, n: int, *, F, v_b, beta=None, f_drive=None) -> SignalBlock:
        """Advance by n internal steps.

        :param n: number of steps at f_s (>= 0).
        :param F: nominal normal force (N), scalar or length-n array.
        :param v_b: bow speed (m/s), scalar or length-n array.
        :param beta: optional bow position in (0, 0.5), scalar or length-n array (per
            sample, smoothed by the same one-pole as v_b and F); None keeps the last one.
            A beta that differs from the current one during a run slides the bow
            (`placement`); one outside `moving_range` raises ParameterError.
        :param f_drive: optional force on the string at the bow (N, scalar or array), applied
            only while the bow is lifted (F = 0): impulse responses for linear tests.
        :returns: the `SignalBlock` of the n steps at f_s.
        """
        n = int(n)
        if n < 0:
            raise ParameterError("n", n, "[0, inf)")
        validate_controls(v_b=v_b, F=F)  # before broadcasting, so scalars are named as given
        v = _control(v_b, n, "v_b")
        Fa = _control(F, n, "F")
        if f_drive is None:
            fd = np.zeros(n)
        else:
            fd = _control(f_drive, n, "f_drive")
            if not np.all(np.isfinite(fd)):
                raise ParameterError("f_drive", "non-finite value", "finite forces")
        b = _beta_control(beta, n)
        if not self.moving:
            if b is None or not np.any(b != self.beta):
                return self._advance(n, Fa, v, fd)
            k = int(np.argmax(b != self.beta))  # the first sample with a new beta
            moving = _MovingRun(self._fixed)
            moving.model.check_beta(b)  # before anything advances
            head = self._advance(k, Fa[:k], v[:k], fd[:k]) if k else None
            self._model = moving
            if self._started:
                self._model.model.take_over(self._fixed, self.n)
            tail = self._advance(n - k, Fa[k:], v[k:], fd[k:], b[k:])
            return SignalBlock.concatenate([head, tail]) if head is not None else tail
        if b is not None:
            self._model.model.check_beta(b)
        return self._advance(n, Fa, v, fd, b)

    def _advance(self, n, Fa, v, fd, b=None) -> SignalBlock:
        args = (Fa, v, fd) if b is None else (Fa, v, fd, b)
        if n == 0:
            return self._model.run(self.n, *args)
        if not self._started:
            self._model.reset(float(Fa[0]), float(v[0]), self.initial)
            self._started = True
        blk = self._model.run(self.n, *args)
        self.n += n
        if self.moving:
            self.beta = self._model.target
        return blk


class _LazyOutput(SignalBlock):
    """A whole run decimated by `Decimator` (`Run.output`).

    The states are decimated at construction, each float field on its first access (bit for
    bit what decimating every field gives).
    """

    def __init__(self, internal: SignalBlock, out_rate: float) -> None:
        self._internal, self._out_rate = internal, out_rate
        first, st, _ = self._decimator(()).decimate(internal)
        self.first_sample, self.sample_rate, self.state = first, out_rate, st

    def _decimator(self, fields) -> Decimator:
        return Decimator(self._internal.sample_rate, self._out_rate, fields)

    def __getattr__(self, name: str):  # only for attributes not set yet
        if name not in OUT_FIELDS:
            raise AttributeError(name)
        _, _, x = self._decimator((name,)).decimate(self._internal)
        setattr(self, name, x[0])
        return x[0]


@dataclass(eq=False)
class Run:
    """Result of `simulate`: signals at f_s and at the output rate, plus diagnostics."""

    params: object
    internal: SignalBlock
    diagnostics: dict

    @functools.cached_property
    def output(self) -> SignalBlock:
        """The run decimated to 44.1 kHz (`Decimator`; state by its group-delay rule).

        Each float field is decimated when first read.
        """
        return _LazyOutput(self.internal, float(self.params.numerics.output_rate))

    def write_wav(self, path, normalize: bool = True) -> float:
        """Write the X bridge force at 44.1 kHz as a 32-bit float WAV.

        :param path: output file.
        :param normalize: scale to a peak of 0.99 (else the samples are in N).
        :returns: the scale factor applied (samples = scale x F_br,X in N).
        """
        from scipy.io import wavfile

        x = self.output.bridge_force_x
        peak = float(np.max(np.abs(x))) if x.size else 0.0
        scale = 0.99 / peak if normalize and peak > 0 else 1.0
        wavfile.write(str(path), int(round(self.output.sample_rate)),
                      (scale * x).astype(np.float32))
        return scale


def simulate(params, duration: float, *, F, v_b, beta, f_drive=None,
             initial: str = SAWTOOTH) -> Run:
    """Offline run from the §11 sawtooth start, or from rest.

    :param params: `bowsim_core.model.params.ModelParams`.
    :param duration: run length (s); rounded to whole steps at f_s.
    :param F: nominal normal force (N), scalar or array at f_s.
    :param v_b: bow speed (m/s), scalar or array at f_s of the run's length.
    :param beta: bow position x_b/L in (0, 0.5): a scalar, or an array at f_s (a varying one
        runs the moving-bow path of spec §4.5 from its first differing sample).
    :param f_drive: optional force at the bow while F = 0 (see `Simulator.step`).
    :param initial: ``"sawtooth"`` or ``"rest"`` (see `Simulator`).
    :returns: a `Run`.
    """
    if not np.isfinite(duration) or duration < 0:
        raise ParameterError("duration", duration, "[0, inf) s")
    b = np.asarray(beta, dtype=np.float64)
    validate_controls(beta=b)
    beta0 = float(b.flat[0])
    sim = Simulator(params, beta0, initial=initial)
    n = int(round(duration * sim.fs))
    blk = sim.step(n, v_b=v_b, F=F, beta=beta, f_drive=f_drive)
    return Run(params=params, internal=blk, diagnostics=sim.diagnostics)
