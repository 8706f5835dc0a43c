"""What every fixed-β model shares (spec §4, §11, §12): signals, start, scalars, checks.

`SignalBlock` (the §12 outputs at f_s, field names those of bowsim_msgs), the §11 start of a
model's convolver bank and state (`start`, sawtooth or rest), the scalar slots and bundles
every model fills (`shared_scalars`), the design diagnostics (`model_diagnostics`), the probe
filter (`probe_filter`), one fixed-β block through the step loop (`run_fixed`) and the
non-finite checks (`check_finite`, `non_finite_fields`). The base model
(`bowsim_core.model.simulator`), the full model (`bowsim_core.model.full`), the moving bow
and the decimator (`bowsim_core.model.decimate`) build on it. Output conventions (time
origin, bridge lead, the probe's delay): docs/architecture.md.
"""


from __future__ import annotations

import functools
from dataclasses import dataclass, fields

import numba
import numpy as np
from numba import literal_unroll
from threadpoolctl import threadpool_limits

from bowsim_core import jit_cache
from bowsim_core.model import config
from bowsim_core.model.fftconv import _prime
from bowsim_core.model.initial import start_departures
from bowsim_core.model.kernel import (
    BASE_FIELDS,
    CH_DB,
    CH_DF,
    CH_E,
    F_FORWARD_SLIP,
    F_MODAL,
    F_PROBE_FIR,
    F_PROBE_SIDE,
    F_TORSION,
    FULL_FIELDS,
    I_STATE,
    M_QI,
    M_QR,
    N_FLAGS,
    N_PV,
    NO_LINES,
    NO_PROBE,
    O_FNOM,
    O_PDX,
    O_PDY,
    O_PVX,
    O_PVY,
    O_VB,
    P_ALPHA,
    P_H,
    P_MU_D,
    P_MU_S,
    P_V0,
    P_Z0,
    P_ZT,
    S_F,
    S_VB,
    Bank,
    LoopInputs,
    step_loop,
)
from bowsim_core.model.probe import ProbeStage
from bowsim_core.model.reflection import design_one_way
from bowsim_core.model.states import STICK

jit_cache.configure()  # before the first cached kernel

__all__ = ["SignalBlock", "non_finite_fields", "check_finite", "one_blas_thread", "run_fixed",
           "start"]


OUT_FIELDS = FULL_FIELDS
"""The float fields of `SignalBlock`, in the order of the step loop's output rows."""
EXACT_FIELDS = ("nominal_force", "nominal_bow_velocity", "beta")
"""The controls: `Decimator` takes them at the output sample's physical time, unfiltered."""

CONTROL_SMOOTHING_S = 2e-3
"""Time constant (s) of the one-pole smoothing of v_b and F (spec §4.5: 1-5 ms). Constant
controls pass unchanged (the smoother starts at the first control value)."""


@dataclass
class SignalBlock:
    """A block of equal-length signals; field names equal the bowsim_msgs message fields.

    All float fields are float64 arrays in SI units (m/s, N, m); ``state`` is uint8
    (``bowsim_core.model.states``). Sample i is at time (first_sample + i) / sample_rate (s).
    """

    first_sample: int
    sample_rate: float
    bow_point_velocity: np.ndarray  # v_tr (m/s)
    torsion_velocity: np.ndarray  # w, surface velocity (m/s)
    probe_displacement_x: np.ndarray  # (m)
    probe_displacement_y: np.ndarray  # (m), zero without dual polarisation
    probe_velocity_x: np.ndarray  # (m/s)
    probe_velocity_y: np.ndarray  # (m/s)
    bridge_force_x: np.ndarray  # F_br,X (N)
    bridge_force_y: np.ndarray  # F_br,Y (N)
    bridge_velocity_x: np.ndarray  # V_B,X (m/s)
    bridge_velocity_y: np.ndarray  # V_B,Y (m/s)
    friction_force: np.ndarray  # f, on the string along X (N)
    sliding_velocity: np.ndarray  # s (m/s)
    contact_velocity: np.ndarray  # v_c (m/s)
    effective_force: np.ndarray  # F_eff (N)
    effective_bow_velocity: np.ndarray  # V_bEff (m/s)
    fluctuating_force: np.ndarray  # F_fluc (N)
    match_velocity: np.ndarray  # V_match (m/s)
    nominal_force: np.ndarray  # F_nom after smoothing (N)
    nominal_bow_velocity: np.ndarray  # v_b after smoothing (m/s)
    beta: np.ndarray  # bow position (fraction of L)
    state: np.ndarray  # contact state (uint8)

    def __len__(self) -> int:
        """Return the number of samples in the block."""
        return int(self.state.size)

    @classmethod
    def concatenate(cls, blocks: list[SignalBlock]) -> SignalBlock:
        """Join consecutive blocks (first_sample of each must follow the previous one)."""
        if not blocks:
            raise ValueError("SignalBlock.concatenate needs at least one block")
        for a, b in zip(blocks, blocks[1:], strict=False):
            if b.first_sample != a.first_sample + len(a):
                raise ValueError(f"blocks are not consecutive: {a.first_sample}+{len(a)} "
                                 f"!= {b.first_sample}")
        kw = {f.name: np.concatenate([getattr(b, f.name) for b in blocks])
              for f in fields(cls) if f.name not in ("first_sample", "sample_rate")}
        return cls(first_sample=blocks[0].first_sample, sample_rate=blocks[0].sample_rate,
                   **kw)


def non_finite_fields(block: SignalBlock) -> list[str]:
    """Names of the float fields of ``block`` that hold a NaN or an infinity.

    One GIL-free pass over all fields (`_all_finite`) when they are finite, the usual case:
    the fast-mode ROS node checks every block on its worker thread.
    """
    rows = tuple(getattr(block, name) for name in OUT_FIELDS)
    if _all_finite(rows):
        return []
    return [name for name, x in zip(OUT_FIELDS, rows, strict=True) if not np.isfinite(x).all()]


@numba.njit(cache=True, nogil=True)
def stack_rows(rows, x):
    """Set x[r] = rows[r] for every r: np.stack in one GIL-free call.

    numpy releases and re-takes the GIL for each row, which a busy executor thread makes slow
    for the fast-mode worker.
    """
    r = 0
    for row in literal_unroll(rows):  # 1-D arrays, read-only ones too
        for j in range(row.size):  # not a slice copy: no shape-check message to compile
            x[r, j] = row[j]
        r += 1


@numba.njit(cache=True, nogil=True)
def _all_finite(rows):
    """Whether every value of the 1-D arrays in the tuple ``rows`` is finite."""
    for x in literal_unroll(rows):  # 1-D arrays, read-only ones too
        for j in range(x.size):
            if not np.isfinite(x[j]):
                return False
    return True




def one_blas_thread():
    """Return a context in which BLAS runs on one thread: around a model's build.

    A build's linear algebra is small (2 x 2 solves, products over 51 modes or a few hundred
    taps): more threads only add overhead, and OpenBLAS's idle threads then spin on another
    core for about 0.1 s after each build, taking it from a map's other worker or another
    node (docs/modules.md, `bowsim_core/model/base.py`). Every BLAS library loaded is limited
    (found anew at each build, about 1 ms).
    """
    return threadpool_limits(limits=1, user_api="blas")


def probe_filter(model, wanted: bool = True):
    """Return the probe's one-way filter over 2|x_p - x_b| of a fixed-beta model, or None.

    The filter is that of docs/architecture.md, or None within N_MIN of the bow or when not
    ``wanted`` (the probe's fields are then NaN, `signal_block`); sets ``model.probe_delay_s``
    and ``model.probe_on``.
    """
    s, num, feat = model.params.string, model.params.numerics, model.params.features
    dist = abs(float(num.probe_position) - model.beta * s.L)
    model.probe_delay_s = dist / s.c0
    model.probe_on = bool(wanted)
    if not wanted:
        return None
    if 2.0 * dist / s.c0 * model.fs < config.N_MIN:
        model.probe_delay_s = 0.0
        return None  # too close to the bow for a filter: the probe reports v_tr
    stiff = (s.T, s.B, s.m_s) if feat.bending_stiffness else None
    return design_one_way(2.0 * dist, s.c0, s.Q, num.fs, num.f_c, s.c0 / (2.0 * s.L),
                          stiff, "probe")



def _control_alpha(fs: float) -> float:
    """One-pole smoothing coefficient of the controls at the rate fs (`CONTROL_SMOOTHING_S`)."""
    tau = CONTROL_SMOOTHING_S
    return 1.0 - np.exp(-1.0 / (tau * fs)) if tau > 0 else 1.0


def bank_arrays(bank) -> Bank:
    """Return the `Bank` bundle of a `bowsim_core.model.fftconv.ConvBank` (the same arrays)."""
    return Bank(bank.ci, bank.head, bank.parts, bank.fdl, bank.outbuf, bank.hsum, bank.hist,
                bank.nh)


def shared_scalars(model, probe_rows) -> None:
    """Create the scalar slots and bundles of ``model`` and fill the slots every model shares.

    Creates ``model.pv``, ``model.flags``, ``model.probe_stage`` and the step loop's bundles of
    the bank and the probe (``bank_b``, ``probe_b``), and fills the slots every model shares:
    Z0, Z_t, the friction law, h, the smoothing alpha; torsion, modal bridge, forward slip, probe
    side and filter. ``probe_rows`` are the (velocity row, displacement row, carried slot) of the
    probes (`bowsim_core.model.probe.ProbeStage`) of ``model.probe`` (None: at the bow, no
    filter). The load-line impedances and the core II slots are the model's.
    """
    s, fr, feat = model.params.string, model.params.friction, model.params.features
    model.pv = np.zeros(N_PV)
    model.pv[P_Z0], model.pv[P_ZT] = float(s.Z0), float(s.Z_t)
    model.pv[P_MU_S], model.pv[P_MU_D], model.pv[P_V0] = fr.mu_s, fr.mu_d, fr.v0
    model.pv[P_H] = 1.0 / model.fs
    model.pv[P_ALPHA] = _control_alpha(model.fs)
    model.flags = np.zeros(N_FLAGS, np.int64)
    model.flags[F_TORSION] = int(bool(feat.torsion))
    model.flags[F_MODAL] = int(model.modal)
    model.flags[F_FORWARD_SLIP] = int(bool(feat.forward_slip))
    model.flags[F_PROBE_SIDE] = int(model.probe_finger)
    model.flags[F_PROBE_FIR] = int(model.probe is not None)
    model.probe_stage = (None if model.probe is None else
                         ProbeStage(model.probe.offset, model.probe.kernel, probe_rows))
    model.probe_b = NO_PROBE if model.probe is None else model.probe_stage.bundle
    model.bank_b = bank_arrays(model.bank)  # the same arrays: a reset writes them in place


def model_diagnostics(model, filts, **extra) -> dict:
    """Return the per-filter design diagnostics plus the convolver layout (spec §12) of a model.

    The model's convolver c runs ``filts[c]``; a filter run by several convolvers is listed once
    (the first), and the probe filter last (`bowsim_core.model.probe`: all direct, after the step
    loop, so block 0). ``extra`` items follow the filters.
    """
    from bowsim_core.model.fftconv import C_BLOCK, C_HEAD_LEN, C_N_PART

    out = {"fs": model.fs, "f_c": float(model.params.numerics.f_c), "beta": model.beta,
           "body": model.params.features.body, "probe_delay_s": model.probe_delay_s,
           "filters": {}, **extra}
    for c, filt in enumerate(filts):
        name = filt.diagnostics.name
        if name in out["filters"]:
            continue
        d = filt.diagnostics.as_dict()
        d.update(block=int(model.bank.ci[c, C_BLOCK]),
                 direct_taps=int(model.bank.ci[c, C_HEAD_LEN]),
                 fft_partitions=int(model.bank.ci[c, C_N_PART]))
        out["filters"][name] = d
    if model.probe is not None:
        d = model.probe.diagnostics.as_dict()
        d.update(block=0, direct_taps=int(model.probe.kernel.size), fft_partitions=0)
        out["filters"][model.probe.diagnostics.name] = d
    return out


def start(model, F0: float, v_b0: float, initial: str) -> None:
    """Start a model's convolver bank and carried state (§11) for bow speed v_b0.

    X histories of ``initial`` (d_B, d_F and e = -d_B: the sawtooth, or zero at rest), every
    other channel zero, smoothed controls at their first values, the contact sticking, every
    mode at rest.
    """
    b = model.bank
    b.hist[:] = 0.0
    b.fdl[:] = 0.0
    b.outbuf[:] = 0.0
    b.hsum[:] = 0.0
    nh = b.nh
    n = np.arange(-nh, 0)
    d_B, d_F = start_departures(initial, n, model.fs, model.f0, v_b0, model.beta)
    idx = n & (nh - 1)
    for ch, val in ((CH_DB, d_B), (CH_DF, d_F), (CH_E, -d_B)):
        ring = b.channel(ch)
        ring[idx] = val
        ring[idx + nh] = val
    _prime(b.ci, b.fdl, b.hist, nh)
    if model.probe_stage is not None:  # X departures toward x_p; Y at rest
        n = np.arange(-model.probe_stage.history, 0)
        d_B, d_F = start_departures(initial, n, model.fs, model.f0, v_b0, model.beta)
        x = d_F if model.probe_finger else d_B
        model.probe_stage.reset([x] + [np.zeros(n.size)] * (len(model.probe_stage.rows) - 1))
    model.cs[:] = 0.0
    model.cs[S_VB], model.cs[S_F] = v_b0, F0
    model.istate[I_STATE] = STICK
    for modes in (model.junc.body, model.junc.tip):
        modes[M_QR:M_QI + 1] = 0.0  # q = 0: the body and the stick start at rest


def run_fixed(model, n0: int, F, v_b, f_drive) -> SignalBlock:
    """Advance a fixed-beta model by len(v_b) steps from global step n0.

    The model is a `_Model` or a `bowsim_core.model.full.FullModel`.
    """
    n = v_b.size
    out = np.empty((len(FULL_FIELDS) if model.core2 else len(BASE_FIELDS), n))
    st = np.empty(n, np.uint8)
    beta = np.full(n, model.beta)
    ok = step_loop(model.core2, False)(n0, LoopInputs(F, v_b, beta, f_drive), model.bank_b,
                                       NO_LINES, model.junc, model.scal, model.probe_b, out,
                                       st, 0)
    return signal_block(ok, model.core2, n0, model.fs, out, st, F, v_b, beta,
                        f"beta = {model.beta}", model.probe_on)


def signal_block(ok: bool, core2: bool, n0: int, fs: float, out, st, F, v_b, beta,
                 note: str, probe: bool) -> SignalBlock:
    """Wrap a step-loop block as a SignalBlock.

    ``ok`` is as the loop returned it (`check_finite`); rows ``FULL_FIELDS`` (core II) or, for the
    base model, the first ``BASE_FIELDS`` with the other fields derived; ``beta`` is the bow
    position used. Without the ``probe``, its displacement and velocity (X, and Y in core II)
    are NaN.
    """
    check_finite(ok, n0, fs, out[:len(FULL_FIELDS if core2 else BASE_FIELDS)], F, v_b, note)
    if not probe:
        out[[O_PDX, O_PVX, O_PDY, O_PVY] if core2 else [O_PDX, O_PVX]] = np.nan
    if core2:
        return SignalBlock(first_sample=n0, sample_rate=fs, state=st,
                           **{name: out[r] for r, name in enumerate(FULL_FIELDS)})
    fields_ = {name: out[r] for r, name in enumerate(BASE_FIELDS)}
    zeros = _zeros(v_b.size)
    fields_.update(
        probe_displacement_y=zeros, probe_velocity_y=zeros, bridge_force_y=zeros,
        bridge_velocity_y=zeros, fluctuating_force=zeros, match_velocity=zeros,
        effective_force=np.maximum(out[O_FNOM], 0.0),  # F_eff = max(0, F_nom), §5.1
        effective_bow_velocity=out[O_VB],  # V_bEff = v_b without the hair (§8)
        beta=beta)
    return SignalBlock(first_sample=n0, sample_rate=fs, state=st, **fields_)


@functools.lru_cache(maxsize=4)
def _zeros(n: int) -> np.ndarray:
    """Return a shared read-only array of n zeros: the base model's absent Y signals."""
    zeros = np.zeros(n)
    zeros.setflags(write=False)
    return zeros


def check_finite(ok: bool, n0: int, fs: float, out, F, v_b, note: str) -> None:
    """Raise FloatingPointError unless ``ok`` (the step loop found the block finite).

    The error names the first step of the block from ``n0`` with a non-finite output, its time
    and controls; ``note`` describes the bow position.
    """
    if ok:
        return
    bad = int(np.argmin(np.isfinite(out).all(axis=0)))
    raise FloatingPointError(
        f"non-finite state at step {n0 + bad} (t = {(n0 + bad) / fs:.6f} s): the run "
        f"diverged; check the parameters ({note}, v_b = {v_b[bad]}, F = {F[bad]})")


