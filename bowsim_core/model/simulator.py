"""The two simulation APIs: offline `simulate` and streaming `Simulator` (one kernel).

Both drive `bowsim_core.model.kernel._kernel` with state kept in arrays, so the same inputs give
bit-identical outputs however a run is cut into blocks. Outputs are the §12 signals at the
internal rate f_s (`SignalBlock`), decimated to 44.1 kHz on request by a half-band FIR
(`Decimator`).

Conventions of the outputs (see also docs/architecture.md):

* Time: sample i of a block is at t = (first_sample + i) / sample_rate (s), t = 0 being the
  §11 sawtooth start.
* Bridge signals (``bridge_force_*``, ``bridge_velocity_*``) lead physical time by
  tau_B/2 = beta L / c0 (the bridge-side round trip is lumped on the return leg, spec §4.3.5).
* The probe point x_p = numerics.probe_position (m from the bridge): the probe velocity is the
  X velocity at x_p **delayed by D = |x_p - x_b|/c0** (``diagnostics["probe_delay_s"]``) and
  seen through one one-way propagation filter over D. It is computed outside the feedback loop
  as (departure toward x_p, passed through the one-way filter over 2D of ``design_one_way``:
  delay, one-way constant-Q loss, dispersion and the low-pass) + (the arrival at the bow from
  that side): the wave travelling away from the bow passed x_p D ago, and the wave travelling
  toward the bow passed x_p D before arriving now. The filter runs per block after the step
  loop (`bowsim_core.model.probe`), and the bridge lumping does not shift it. Within N_min/2 samples
  of the bow it reports v_tr. The
  displacement is its running integral (rectangle rule) from t = 0, i.e. relative to the
  string's position at the start.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, fields

import numba
import numpy as np
from numba import literal_unroll

from bowsim_core.errors import ParameterError
from bowsim_core.model import config
from bowsim_core.model.fftconv import _prime, build_bank
from bowsim_core.model.initial import SAWTOOTH, check_initial, start_departures
from bowsim_core.model.kernel import (
    BASE_FIELDS,
    CH_DB,
    CH_DF,
    CH_E,
    CH_TB,
    CH_TF,
    F_FORWARD_SLIP,
    F_MODAL,
    F_PROBE_FIR,
    F_PROBE_SIDE,
    F_TORSION,
    FULL_FIELDS,
    I_STATE,
    M_QI,
    M_QR,
    N_CH_BASE,
    N_CS,
    N_FLAGS,
    N_IS,
    N_PV,
    N_ROLES,
    NO_LINES,
    NO_PROBE,
    O_FNOM,
    O_PDX,
    O_PVX,
    O_VB,
    P_ALPHA,
    P_H,
    P_MU_D,
    P_MU_S,
    P_V0,
    P_Z0,
    P_ZC,
    P_ZEFF,
    P_ZT,
    R_TB,
    R_TF,
    R_XB,
    R_XF,
    S_F,
    S_PROBE_X,
    S_VB,
    Bank,
    Controls,
    Junctions,
    Scalars,
    modal_arrays,
    step_loop,
)
from bowsim_core.model.params import validate_controls
from bowsim_core.model.probe import ProbeStage
from bowsim_core.model.reflection import design_one_way, string_filters
from bowsim_core.model.states import STICK
from bowsim_core.model.warmup import ensure_compiled

__all__ = ["SignalBlock", "Run", "Simulator", "simulate", "Decimator", "non_finite_fields"]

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
def _stack_rows(rows, x):
    """x[r] = rows[r]: np.stack in one GIL-free call (numpy releases and re-takes the GIL
    for each row, which a busy executor thread makes slow for the fast-mode worker)."""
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


# ---------------------------------------------------------------------------------------------
# decimation
# ---------------------------------------------------------------------------------------------

HALFBAND_TAPS = 55
"""Half-band FIR length (4k+3): Kaiser-windowed sinc at f_s/4, Kaiser beta 7.86. At
88.2 -> 44.1 kHz: pass-band ripple 0.0014 dB to 18 kHz (-0.7 dB at 20 kHz), at least 76 dB
of rejection from 26.1 kHz up, so everything below 18 kHz is alias-free (the model's low-pass
ends at 1.4 f_c = 18.5 kHz)."""
HALFBAND_DELAY = (HALFBAND_TAPS - 1) // 2
"""Group delay of one stage in input samples (27)."""


def halfband_taps() -> np.ndarray:
    """Taps of the 2:1 decimation filter. Half-band: the taps at even offsets from the centre,
    except the centre, are zero (set exactly; the sinc gives them to rounding), so
    `_decimate2` skips them."""
    j = np.arange(HALFBAND_TAPS) - HALFBAND_DELAY
    h = 0.5 * np.sinc(0.5 * j) * np.kaiser(HALFBAND_TAPS, 7.86)
    h[(j % 2 == 0) & (j != 0)] = 0.0
    return h / h.sum()


# nogil: a per-block entry point, run on a worker thread by the fast-mode ROS node
@numba.njit(cache=True, fastmath=config.FASTMATH, nogil=True)
def _decimate2(x, st, tail, stail, n0, taps, delay, exact, y, sy):
    """One 2:1 stage for a block: y[m] = sum_j taps[j] x[2m' - j] at the even global steps.

    ``tail``/``stail`` hold the last taps.size-1 inputs of the previous block (zeros / STICK
    before t = 0) and are updated in place. ``sy`` takes the state of step 2m' - delay, the
    input sample aligned with the filter's group delay, and so do the rows r with
    ``exact[r]`` (the controls) instead of being filtered. Only the centre tap and the taps
    at odd offsets from it are used (`halfband_taps`).
    """
    nt = taps.size
    nf = x.shape[0]
    n = x.shape[1]
    h = nt - 1
    k0 = n0 + (n0 & 1)  # first even global step in the block
    i0 = k0 - n0
    n_out = (n - i0 + 1) // 2
    # polyphase, on the input extended by the tail (index j < h: tail[j], else x[j - h]):
    # output m's centre input sits at q0 + 2m; the inputs of the other non-zero taps,
    # q0 + 2m +- d (d odd), all have the other parity
    q0 = i0 + h - delay
    p0 = q0 & 1
    n_ph = (h + n) // 2 + 1
    cen = np.empty(n_ph)  # cen[j] = input[2j + p0]
    oth = np.empty(n_ph)  # oth[j] = input[2j + 1 - p0]
    for r in range(nf):
        if exact[r]:  # taken at the aligned step, like the state
            for m in range(n_out):
                ii = i0 + 2 * m - delay
                y[r, m] = x[r, ii] if ii >= 0 else tail[r, h + ii]
            continue
        if not (tail[r].any() or x[r].any()):  # an unused signal: zeros, exactly
            for m in range(n_out):
                y[r, m] = 0.0
            continue
        for j in range(h + n):
            v = tail[r, j] if j < h else x[r, j - h]
            if (j & 1) == p0:
                cen[j >> 1] = v
            else:
                oth[j >> 1] = v
        u0 = (q0 - p0) // 2
        for t0 in range(0, n_out, 256):  # output tiles that stay in L1 across the taps
            t1 = min(n_out, t0 + 256)
            for m in range(t0, t1):
                y[r, m] = taps[delay] * cen[u0 + m]
            for d in range(1, delay + 1, 2):
                a = (q0 + d - 1 + p0) // 2  # input[q0 + 2m + d] = oth[a + m]
                b = (q0 - d - 1 + p0) // 2  # input[q0 + 2m - d] = oth[b + m]
                tp, tm = taps[delay - d], taps[delay + d]
                for m in range(t0, t1):
                    y[r, m] += tp * oth[a + m] + tm * oth[b + m]
    for m in range(n_out):
        ii = i0 + 2 * m - delay
        sy[m] = st[ii] if ii >= 0 else stail[h + ii]
    for r in range(nf):  # the last h inputs
        for j in range(h):
            jj = n + j  # extended index
            tail[r, j] = tail[r, jj] if jj < h else x[r, jj - h]
    for j in range(h):  # the last h states; loops, not slice copies (no shape-check code)
        jj = n + j
        stail[j] = stail[jj] if jj < h else st[jj - h]
    return n_out


class Decimator:
    """Streaming decimation of SignalBlocks from f_s to f_s / 2**k (a cascade of half-bands).

    Every float field is filtered by the half-band FIR of `halfband_taps`, except the controls
    (`EXACT_FIELDS`); the state of output sample m, and the controls, are those of the input
    step aligned with the cascade's group delay (each stage takes its step 2m - 27), so output
    sample m describes physical time (2**k m - D) / f_s with D = 27 (2**k - 1) input steps.
    Inputs before t = 0 are taken as 0 (state stick), controls as their first value, so the
    controls are the model's exactly: no ringing, β stays in (0, 0.5). Blocks must be fed in
    order; any cut of a run gives the same output.

    :param fs: input rate (Hz); fs / out_rate must be a power of 2.
    :param out_rate: output rate (Hz), 44.1 kHz by default.
    :param fields: the float fields to decimate (`OUT_FIELDS` by default; each field is
        filtered on its own, so a subset gives those fields bit for bit). `__call__` needs
        them all; `decimate` takes any subset, the empty one too (the states only).
    """

    def __init__(self, fs: float, out_rate: float = config.OUTPUT_RATE_DEFAULT,
                 fields: tuple[str, ...] = OUT_FIELDS) -> None:
        ratio = fs / out_rate
        stages = int(round(np.log2(ratio))) if ratio >= 1 else -1
        if stages < 0 or abs(2.0 ** stages - ratio) > 1e-9 * ratio:
            raise ParameterError("numerics.fs", fs, f"{out_rate:g} Hz x 2**k",
                                 "decimation to the output rate needs a power-of-2 ratio")
        self.fs, self.out_rate, self.stages = float(fs), float(out_rate), stages
        self.taps = halfband_taps()
        self.fields = tuple(fields)
        self._exact = np.array([name in EXACT_FIELDS for name in self.fields], np.uint8)
        self.reset()

    def reset(self) -> None:
        """Forget the filter history (back to t = 0)."""
        nt, nf = self.taps.size, len(self.fields)
        self._tails = [np.zeros((nf, nt - 1)) for _ in range(self.stages)]
        self._stails = [np.full(nt - 1, STICK, np.uint8) for _ in range(self.stages)]
        self._next = [0] * (self.stages + 1)

    def __call__(self, block: SignalBlock) -> SignalBlock:
        """Decimate the next block of the run; returns the output-rate SignalBlock."""
        first, st, x = self.decimate(block)
        return SignalBlock(first_sample=first, sample_rate=self.out_rate,
                           state=np.ascontiguousarray(st),
                           **{name: np.ascontiguousarray(x[r])
                              for r, name in enumerate(OUT_FIELDS)})

    def decimate(self, block: SignalBlock) -> tuple[int, np.ndarray, np.ndarray]:
        """Decimate the next block of the run: (first output sample, states, rows of
        ``fields`` at the output rate)."""
        if block.first_sample != self._next[0]:
            raise ValueError(f"Decimator expects step {self._next[0]}, got block at "
                             f"{block.first_sample}")
        x = np.empty((len(self.fields), len(block)))
        if self.fields == OUT_FIELDS:  # one GIL-free copy (the fast-mode node's path)
            _stack_rows(tuple(getattr(block, name) for name in OUT_FIELDS), x)
        else:
            for r, name in enumerate(self.fields):
                x[r] = getattr(block, name)
        st = block.state
        first = block.first_sample
        for k in range(self.stages):
            n0 = self._next[k]
            if n0 == 0 and x.shape[1]:  # a control before t = 0 is its first value
                self._tails[k][self._exact == 1] = x[self._exact == 1, :1]
            y = np.empty((x.shape[0], (x.shape[1] + 1) // 2 + 1))
            sy = np.empty(y.shape[1], np.uint8)
            m = _decimate2(x, st, self._tails[k], self._stails[k], n0, self.taps,
                           HALFBAND_DELAY, self._exact, y, sy)
            self._next[k] = n0 + x.shape[1]
            x, st = y[:, :m], sy[:m]
            first = (n0 + 1) // 2
        self._next[0] = block.first_sample + len(block)
        return first, st, x


# ---------------------------------------------------------------------------------------------
# the model: filters, tables and state for one (params, beta)
# ---------------------------------------------------------------------------------------------


class _Model:
    """Everything the kernel needs for one parameter set and bow position."""

    def __init__(self, params, beta: float, block_override: int | None = None) -> None:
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
        self.probe = self._probe_filter()
        self.probe_finger = float(num.probe_position) > self.beta * s.L
        _shared_scalars(self, ((O_PVX, O_PDX, S_PROBE_X),))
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

    def _probe_filter(self):
        """The probe's one-way filter over 2|x_p - x_b| (module docstring), or None at the bow."""
        s, num, feat = self.params.string, self.params.numerics, self.params.features
        dist = abs(float(num.probe_position) - self.beta * s.L)
        self.probe_delay_s = dist / s.c0
        if 2.0 * dist / s.c0 * self.fs < config.N_MIN:
            self.probe_delay_s = 0.0
            return None  # too close to the bow for a filter: the probe reports v_tr
        stiff = (s.T, s.B, s.m_s) if feat.bending_stiffness else None
        return design_one_way(2.0 * dist, s.c0, s.Q, num.fs, num.f_c, s.c0 / (2.0 * s.L),
                              stiff, "probe")

    def diagnostics(self) -> dict:
        """Per-filter design diagnostics plus the convolver layout (spec §12)."""
        return _diagnostics(self, list(self.filters.values()))

    def reset(self, v_b0: float, F0: float, initial: str = SAWTOOTH) -> None:
        """§11 start for bow speed v_b0 (X histories of ``initial``), everything else zero,
        stick."""
        _start(self, v_b0, F0, initial)

    def run(self, n0: int, v_b, F, f_drive) -> SignalBlock:
        """Advance by len(v_b) steps from global step n0."""
        return run_fixed(self, n0, v_b, F, f_drive)


def _control_alpha(fs: float) -> float:
    """One-pole smoothing coefficient of the controls at the rate fs (`CONTROL_SMOOTHING_S`)."""
    tau = CONTROL_SMOOTHING_S
    return 1.0 - np.exp(-1.0 / (tau * fs)) if tau > 0 else 1.0


def bank_arrays(bank) -> Bank:
    """The `Bank` bundle of a `bowsim_core.model.fftconv.ConvBank` (the same arrays)."""
    return Bank(bank.ci, bank.head, bank.parts, bank.fdl, bank.outbuf, bank.hist, bank.nh)


def _shared_scalars(model, probe_rows) -> None:
    """Create ``model.pv``, ``model.flags``, ``model.probe_stage`` and the step loop's bundles
    of the bank and the probe (``bank_b``, ``probe_b``), and fill the slots every model
    shares: Z0, Z_t, the friction law, h, the smoothing alpha; torsion, modal bridge, forward
    slip, probe side and filter. ``probe_rows`` are the (velocity row, displacement row,
    carried slot) of the probes (`bowsim_core.model.probe.ProbeStage`) of ``model.probe`` (None:
    at the bow, no filter). The load-line impedances and the core II slots are the
    model's."""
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


def _diagnostics(model, filts, **extra) -> dict:
    """Per-filter design diagnostics plus the convolver layout (spec §12) of a model whose
    convolver c runs ``filts[c]``; a filter run by several convolvers is listed once (the
    first), and the probe filter last (`bowsim_core.model.probe`: all direct, after the step loop,
    so block 0).
    ``extra`` items follow the filters."""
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


def _start(model, v_b0: float, F0: float, initial: str) -> None:
    """§11 start of a model's convolver bank and carried state for bow speed v_b0: X
    histories of ``initial`` (d_B, d_F and e = -d_B: the sawtooth, or zero at rest), every
    other channel zero, smoothed controls at their first values, the contact sticking, every
    mode at rest."""
    b = model.bank
    b.hist[:] = 0.0
    b.fdl[:] = 0.0
    b.outbuf[:] = 0.0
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


def run_fixed(model, n0: int, v_b, F, f_drive) -> SignalBlock:
    """Advance a fixed-beta model (`_Model` or `bowsim_core.model.full.FullModel`) by len(v_b)
    steps from global step n0."""
    n = v_b.size
    out = np.empty((len(FULL_FIELDS) if model.core2 else len(BASE_FIELDS), n))
    st = np.empty(n, np.uint8)
    beta = np.full(n, model.beta)
    ok = step_loop(model.core2, False)(n0, Controls(v_b, F, f_drive, beta), model.bank_b,
                                       NO_LINES, model.junc, model.scal, model.probe_b, out,
                                       st, 0)
    return signal_block(ok, model.core2, n0, model.fs, out, st, v_b, F, beta,
                        f"beta = {model.beta}")


def signal_block(ok: bool, core2: bool, n0: int, fs: float, out, st, v_b, F, beta,
                 note: str) -> SignalBlock:
    """Wrap a step-loop block as a SignalBlock: ``ok`` as the loop returned it
    (`check_finite`); rows ``FULL_FIELDS`` (core II) or, for the base model, the first
    ``BASE_FIELDS`` with the other fields derived, ``beta`` the bow position used."""
    check_finite(ok, n0, fs, out[:len(FULL_FIELDS if core2 else BASE_FIELDS)], v_b, F, note)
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
    """A shared read-only array of n zeros: the base model's absent Y signals."""
    zeros = np.zeros(n)
    zeros.setflags(write=False)
    return zeros


def check_finite(ok: bool, n0: int, fs: float, out, v_b, F, note: str) -> None:
    """Unless ``ok`` (the step loop found the block finite), raise FloatingPointError naming
    the first step of the block from ``n0`` with a non-finite output, its time and controls;
    ``note`` describes the bow position."""
    if ok:
        return
    bad = int(np.argmin(np.isfinite(out).all(axis=0)))
    raise FloatingPointError(
        f"non-finite state at step {n0 + bad} (t = {(n0 + bad) / fs:.6f} s): the run "
        f"diverged; check the parameters ({note}, v_b = {v_b[bad]}, F = {F[bad]})")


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
        self.model = MovingModel(fixed)
        self.fs = fixed.fs
        self.target = fixed.beta  # the last commanded (raw) beta

    def reset(self, v_b0: float, F0: float, initial: str) -> None:
        self.model.reset(v_b0, F0, initial)

    def diagnostics(self) -> dict:
        return self.model.diagnostics()

    def run(self, n0: int, v_b, F, f_drive, beta=None) -> SignalBlock:
        if beta is None:
            beta = np.full(v_b.size, self.target)
        elif beta.size:
            self.target = float(beta[-1])
        ok, out, st, bs = self.model.run(n0, v_b, F, f_drive, beta)
        return signal_block(ok, self.model.core2, n0, self.fs, out, st, v_b, F, bs,
                            "moving beta")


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

    The start is laid down at the first `step` after construction or `reset`, for the bow
    speed and force of that step's first sample.
    """

    def __init__(self, params, beta: float, *, moving_beta: bool = False,
                 initial: str = SAWTOOTH, _block_override: int | None = None) -> None:
        from bowsim_core.model.full import FullModel, uses_full_model
        from bowsim_core.model.moving import beta_range

        full = uses_full_model(params.features)  # core II: §7-9
        ensure_compiled("full" if full else "base")  # kernels from numba's cache, bit-identical
        model = FullModel if full else _Model
        self._fixed = model(params, beta, _block_override)
        self.params = params
        self.fs = self._fixed.fs
        self.moving_range = beta_range(params)
        """[beta_min, beta_max) of the moving-bow path (`bowsim_core.model.moving.beta_range`)."""
        self._moving_always = bool(moving_beta)
        self.initial = check_initial(initial)
        self.reset()

    def reset(self) -> None:
        """Back to the start of ``initial`` (laid down at the next step) and step 0, on the
        fixed-beta path at the constructor's beta (unless ``moving_beta``)."""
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

    def step(self, n: int, v_b, F, beta=None, f_drive=None) -> SignalBlock:
        """Advance by n internal steps.

        :param n: number of steps at f_s (>= 0).
        :param v_b: bow speed (m/s), scalar or length-n array.
        :param F: nominal normal force (N), scalar or length-n array.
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
                return self._advance(n, v, Fa, fd)
            k = int(np.argmax(b != self.beta))  # the first sample with a new beta
            moving = _MovingRun(self._fixed)
            moving.model.check_beta(b)  # before anything advances
            head = self._advance(k, v[:k], Fa[:k], fd[:k]) if k else None
            self._model = moving
            if self._started:
                self._model.model.take_over(self._fixed, self.n)
            tail = self._advance(n - k, v[k:], Fa[k:], fd[k:], b[k:])
            return SignalBlock.concatenate([head, tail]) if head is not None else tail
        if b is not None:
            self._model.model.check_beta(b)
        return self._advance(n, v, Fa, fd, b)

    def _advance(self, n, v, Fa, fd, b=None) -> SignalBlock:
        args = (v, Fa, fd) if b is None else (v, Fa, fd, b)
        if n == 0:
            return self._model.run(self.n, *args)
        if not self._started:
            self._model.reset(float(v[0]), float(Fa[0]), self.initial)
            self._started = True
        blk = self._model.run(self.n, *args)
        self.n += n
        if self.moving:
            self.beta = self._model.target
        return blk


class _LazyOutput(SignalBlock):
    """A whole run decimated by `Decimator` (`Run.output`): the states at construction,
    each float field on its first access (bit for bit what decimating every field gives)."""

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
        """The run decimated to 44.1 kHz (`Decimator`; state by its group-delay rule), each
        float field decimated when first read."""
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


def simulate(params, duration: float, v_b, F, beta, *, f_drive=None,
             initial: str = SAWTOOTH) -> Run:
    """Offline run from the §11 sawtooth start, or from rest.

    :param params: `bowsim_core.model.params.ModelParams`.
    :param duration: run length (s); rounded to whole steps at f_s.
    :param v_b: bow speed (m/s), scalar or array at f_s of the run's length.
    :param F: nominal normal force (N), scalar or array at f_s.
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
    blk = sim.step(n, v_b, F, beta=beta, f_drive=f_drive)
    return Run(params=params, internal=blk, diagnostics=sim.diagnostics)
