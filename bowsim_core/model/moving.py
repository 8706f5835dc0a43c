"""Time-varying bow position (spec §4.5, recommended method) for every feature set.

`MovingModel` runs a fixed-beta model's parameters on delay lines that span the string from
bridge to nut (X, torsion and, with dual polarisation, Y), with the bow junction at a
fractional position that follows the smoothed beta every step, and end filters (the segment
reflection functions less the delay the lines carry, §4.3.5) that follow it at control rate
through design tables (`EndTables`) and cross-fades. The hair lines and the stick tip lie
along the bow and stay in the convolver bank. Where and why this departs from §4.5 (the delay
split, the lumped bridge side at small beta, the one-period look-ahead, the range, the bridge
and probe timing, the tables) is written down once, in docs/moving_bow.md.
"""

from __future__ import annotations

import functools

import numpy as np

from bowsim_core.errors import ParameterError
from bowsim_core.model import config
from bowsim_core.model.fftconv import _block_updates, _min_block
from bowsim_core.model.initial import SAWTOOTH, start_departures
from bowsim_core.model.kernel import (
    CH_DB,
    CH_DBY,
    CH_DF,
    CH_DFY,
    CH_TB,
    CH_TF,
    F_DUAL,
    F_MODAL,
    F_TORSION,
    FULL_FIELDS,
    I_STATE,
    M_QI,
    M_QR,
    N_CS,
    N_IS,
    NO_PROBE,
    P_ALPHA,
    S_F,
    S_VB,
    Bank,
    Junctions,
    Lines,
    LoopInputs,
    Scalars,
    step_loop,
)
from bowsim_core.model.lines import (
    E_TN,
    E_XB,
    E_XN,
    G_BLINE,
    G_BMAX,
    G_BMIN,
    G_DONE_T,
    G_DONE_X,
    G_HTF,
    G_HXB_MIN,
    G_HXF,
    G_KAPPA,
    G_LT,
    G_LUMP,
    G_LX,
    G_PROBE,
    G_SWITCHES,
    N_ENDS,
    N_GP,
    N_LROWS,
    N_TABLES,
    N_TH,
    T_TN,
    T_XB,
    T_XN,
    T_XNL,
    _put,
    line_delays,
    preroll,
    smooth,
    table_cell,
    table_of,
)
from bowsim_core.model.params import _first_outside
from bowsim_core.model.reflection import _design
from bowsim_core.model.states import STICK

__all__ = ["frac_delay_table", "end_filter", "beta_range", "line_beta", "MovingModel"]


def frac_delay_table(taps: int = config.FRAC_DELAY_TAPS,
                     phases: int = config.FRAC_DELAY_PHASES,
                     kaiser: float = config.FRAC_DELAY_KAISER) -> np.ndarray:
    """Band-limited fractional-delay kernels, shape (phases + 1, taps).

    Row j holds the taps for the fractional position phi = j/phases: the value at step
    i + phi is sum_t tab[j, t] x[i - taps/2 + 1 + t]. Each row is a Kaiser-windowed sinc
    normalised to unit DC gain (so the kernel neither adds nor removes loss at low
    frequencies, where the string's loss per round trip is only pi/Q).
    """
    half = taps // 2
    phi = np.arange(phases + 1)[:, None] / phases
    x = np.arange(taps)[None, :] - (half - 1) - phi  # distance of each tap from the point
    win = np.i0(kaiser * np.sqrt(np.clip(1.0 - (x / half) ** 2, 0.0, None))) / np.i0(kaiser)
    tab = np.sinc(x) * win
    return np.ascontiguousarray(tab / tab.sum(axis=1, keepdims=True))


def _geometry(params, lumped: bool = False) -> np.ndarray:
    s, num = params.string, params.numerics
    gp = np.zeros(N_GP)
    gp[G_LX] = s.L * num.fs / s.c0
    gp[G_LT] = s.L * num.fs / s.c_t
    gp[G_HXF] = config.MOVING_HOLD_X_NUT * gp[G_LX]
    gp[G_KAPPA] = config.MOVING_KAPPA_X_BRIDGE
    gp[G_HXB_MIN] = config.MOVING_HOLD_X_BRIDGE_MIN
    gp[G_HTF] = config.MOVING_HOLD_T_NUT
    gp[G_LUMP] = float(lumped)
    gp[G_PROBE] = num.probe_position * num.fs / s.c0
    return gp


def line_beta(params) -> float:
    """Least beta at which the X bridge side runs as a delay line (its line delay >= 4)."""
    gp = _geometry(params)
    return (config.MOVING_MIN_LINE_DELAY + gp[G_HXB_MIN]) / (gp[G_KAPPA] * gp[G_LX])


def beta_range(params) -> tuple[float, float]:
    """Admissible [beta_min, beta_max) of the moving-bow path (module docstring)."""
    gp = _geometry(params)
    d = config.MOVING_MIN_LINE_DELAY
    lo = (d + 1.0) / (2.0 * gp[G_LX])  # the lumped X bridge side's direct read
    hi = 1.0 - (d + gp[G_HXF]) / gp[G_LX]
    if params.features.torsion:
        lo = max(lo, config.MOVING_MIN_SHORT_DELAY / (2.0 * gp[G_LT]))  # the short read
        hi = min(hi, 1.0 - (d + gp[G_HTF]) / gp[G_LT])
    return lo * (1.0 + 1e-9), min(hi, 0.5)


END_NAMES = ("string_bridge_end", "string_nut_end", "torsion_nut_end")
"""Names of the end filters, in slot order (``bowsim_core.model.lines.E_*``)."""


def end_filter(params, beta: float, slot: int, lumped: bool = False):
    """End filter ``slot`` of the moving-bow lines at ``beta`` (module docstring).

    The segment's reflection function (§4.3.1-4.3.2, same checks) with the delay the line
    carries removed: slot 0 the X bridge end (sigma = -1 rigid, +1 modal; none if
    ``lumped``), 1 the X nut end (with ``lumped``, the whole string's loss, Q' = Q l_F / L),
    2 the torsional nut end (whole-line loss, Q' = Q_t l_F / L).

    :raises ParameterError: if the design fails §4.3.2 at this beta.
    """
    s, num, feat = params.string, params.numerics, params.features
    fs, f_c, N = num.fs, num.f_c, config.MOVING_FFT_LENGTH
    dxb, dxf, _, dtf = line_delays(float(beta), _geometry(params, lumped))
    l_B, l_F = beta * s.L, (1.0 - beta) * s.L
    stiff = (s.T, s.B, s.m_s) if feat.bending_stiffness else None
    f_ref = s.c0 / (2.0 * s.L)
    name = END_NAMES[slot]
    if slot == E_XB:
        if lumped:
            raise ValueError("the lumped X bridge side has no end filter")
        sigma_B = -1.0 if feat.body == "rigid" else 1.0
        f = _design(name, 2.0 * l_B, s.c0, s.Q, sigma_B, fs, f_c, f_ref, stiff, N, None, l_B,
                    advance_s=2.0 * dxb / fs)
    elif slot == E_XN:
        Q, q_line = (s.Q * l_F / s.L, s.Q) if lumped else (s.Q, None)
        f = _design(name, 2.0 * l_F, s.c0, Q, -1.0, fs, f_c, f_ref, stiff, N, q_line, l_F,
                    advance_s=2.0 * dxf / fs)
    else:
        f = _design(name, 2.0 * l_F, s.c_t, s.Q_t * l_F / s.L, -1.0, fs, f_c,
                    s.c_t / (2.0 * s.L), None, N, s.Q_t, l_F, advance_s=2.0 * dtf / fs)
    if f.diagnostics.rejected:
        raise ParameterError("beta", float(beta), "the moving-bow range",
                             f"end filter {name}: {f.diagnostics.reason}")
    return f


class EndTables:
    """Design tables of the end filters over beta for one parameter set (`bowsim_core.model.lines`).

    Entries sit at ``config.MOVING_TABLE_STEP_*`` steps in beta over the moving path's range
    and are all designed (`end_filter`) when the tables are built, so no design runs while
    the bow moves; `tables` keeps them per parameter set for every model. An entry whose
    design fails §4.3.2 is kept as refused: a block that would use it raises (`check`).
    """

    def __init__(self, params) -> None:
        self.torsion = bool(params.features.torsion)
        lo, hi = beta_range(params)
        b_line = line_beta(params)
        top = b_line * (1.0 + config.MOVING_LINE_HYSTERESIS)
        doms = {T_XB: (b_line, hi), T_XN: (b_line, hi), T_XNL: (lo, top), T_TN: (lo, hi)}
        steps = {T_XB: config.MOVING_TABLE_STEP_BRIDGE, T_XN: config.MOVING_TABLE_STEP_NUT,
                 T_XNL: config.MOVING_TABLE_STEP_NUT, T_TN: config.MOVING_TABLE_STEP_NUT}
        self.domain = np.zeros((N_TABLES, 2))
        self.tgrid = np.zeros((N_TABLES, 3))
        for t in range(N_TABLES):
            step = steps[t]
            d_lo, d_hi = doms[t]
            d_lo -= 2.0 * step  # room for the quantised design betas around the edges
            d_hi += 2.0 * step
            b0 = np.floor(d_lo / step) * step
            self.domain[t] = (max(d_lo, lo), min(d_hi, hi))
            self.tgrid[t] = (b0, step, int(np.ceil((d_hi - b0) / step)) + 2)
        k_max = int(self.tgrid[:, 2].max())
        self.tk = np.zeros((N_TABLES, k_max, config.MOVING_FFT_LENGTH // 2))
        self.ti = np.zeros((N_TABLES, k_max, 2), np.int64)
        self.diagnostics: dict[tuple[int, int], object] = {}
        self.refused: dict[tuple[int, int], ParameterError] = {}
        for t in range(N_TABLES):
            if t == T_TN and not self.torsion:
                continue
            slot, lumped = {T_XB: (E_XB, False), T_XN: (E_XN, False), T_XNL: (E_XN, True),
                            T_TN: (E_TN, False)}[t]
            b0, step, n_entries = self.tgrid[t]
            d_lo, d_hi = self.domain[t]
            for j in range(int(n_entries)):
                try:
                    f = end_filter(params, min(max(b0 + j * step, d_lo), d_hi), slot, lumped)
                except ParameterError as exc:
                    self.refused[t, j] = exc
                    continue
                self.tk[t, j, :f.kernel.size] = f.kernel
                self.ti[t, j] = (f.offset, f.kernel.size)
                self.diagnostics[t, j] = f.diagnostics

    def check(self, b_lo: float, b_hi: float) -> None:
        """Raise the design failure of a refused entry needed for beta in [b_lo, b_hi].

        The entry is one that a design beta in [b_lo, b_hi] interpolates from (the usual
        parameter sets have none).
        """
        for t, j in self.refused:
            # the entries `bowsim_core.model.lines.table_cell` takes for any beta in the range (it
            # clamps to the grid; entries beyond the domain repeat its edge design)
            if table_cell(t, b_lo, self.tgrid)[0] <= j <= table_cell(t, b_hi, self.tgrid)[0] + 1:
                raise self.refused[t, j]

    def taps(self, slot: int, beta: float, lumped: bool) -> np.ndarray:
        """Return the dense taps r[0..] of end ``slot`` designed at ``beta``.

        The taps are as the loop installs them (the interpolation of
        `bowsim_core.model.lines._install`); for references and tests.
        """
        self.check(beta, beta)
        t = table_of(slot, lumped)
        j, w = table_cell(t, beta, self.tgrid)
        r = np.zeros(config.MOVING_FFT_LENGTH)
        for jj, ww in ((j, 1.0 - w), (j + 1, w)):
            o, ln = self.ti[t, jj]
            r[o:o + ln] += ww * self.tk[t, jj, :ln]
        return r


@functools.lru_cache(maxsize=4)
def tables(params) -> EndTables:
    """Return the shared `EndTables` of a parameter set.

    The tables hold about 480 designs at 88.2 kHz; their build time is
    ``moving_table_build_s_*`` in benchmarks/results.json.
    """
    return EndTables(params)


class MovingModel:
    """A model with a moving bow: line state, end filters and the control loop.

    :param base: the fixed-beta model of the same parameters (`bowsim_core.model.simulator._Model`
        or `bowsim_core.model.full.FullModel`). Its scalar parameters, flags and junction tables
        are shared; its bank's beta-independent convolvers (hair lines, stick tip: the first
        ``base.n_free``) and their state are used in place, so a take-over continues them.
    """

    def __init__(self, base) -> None:
        self.params, self.fs, self.f0 = base.params, base.fs, base.f0
        self.core2 = base.core2
        self.beta0 = base.beta
        self.flags = base.flags
        self.torsion = bool(self.flags[F_TORSION])
        self.modal = bool(self.flags[F_MODAL])
        self.dual = bool(self.flags[F_DUAL])
        self._base_bank = b = base.bank
        self.bank = Bank(np.ascontiguousarray(b.ci[:base.n_free]), b.head, b.parts, b.fdl,
                         b.outbuf, b.hsum, b.hist, b.nh)
        self._b_min = int(_min_block(self.bank.ci))  # block updates every _b_min steps (0: none)
        j = base.junc
        self.junc = Junctions(j.body.copy(), j.body_m, j.tip.copy(), j.tip_m)
        self.cs = np.zeros(N_CS)
        self.istate = np.zeros(N_IS, np.int64)
        self.scal = Scalars(base.roles, base.pv, self.flags, self.cs, self.istate)
        self.gp = _geometry(self.params)
        self.beta_min, self.beta_max = beta_range(self.params)
        self.beta_line = line_beta(self.params)
        self.gp[G_BMIN], self.gp[G_BMAX], self.gp[G_BLINE] = (self.beta_min, self.beta_max,
                                                              self.beta_line)
        self.tables = tables(self.params)
        reach = config.FRAC_DELAY_TAPS + 8
        ahead = config.MOVING_NUT_BLOCK  # the nut ends' outputs run up to a block ahead
        nr = 1 << int(np.ceil(np.log2(max(self.gp[G_LX], self.gp[G_LT]) + reach + ahead)))
        nt = 1 << int(np.ceil(np.log2(2.0 * 0.5 * self.gp[G_LT] + reach)))
        nu = config.MOVING_FFT_LENGTH  # every end filter ends before N/2
        tb = self.tables
        self.lines = Lines(rail=np.zeros(N_LROWS * nr), uh=np.zeros(N_LROWS * 2 * nu),
                           fo=np.zeros(N_LROWS * nr), thist=np.zeros(N_TH * nt),
                           fk=np.zeros(N_ENDS * 2 * (nu // 2)),
                           fi=np.zeros((N_ENDS, 2, 2), np.int64),
                           fade=np.zeros((N_ENDS, 3), np.int64), gp=self.gp,
                           tab=frac_delay_table(), tk=tb.tk, ti=tb.ti, tgrid=tb.tgrid,
                           dbeta=np.full(N_ENDS, np.nan),
                           acc=np.zeros(2 * config.MOVING_NUT_BLOCK))
        self.beta_s = self.beta0  # smoothed beta (carried)
        self.pending = np.full(config.MOVING_CONTROL_PERIOD, self.beta0)  # delayed beta
        self._alpha = float(base.pv[P_ALPHA])

    @property
    def lumped(self) -> bool:
        """Whether the string's bridge side is lumped (a §4.3.4 fractional pure delay)."""
        return bool(self.gp[G_LUMP])

    @property
    def switches(self) -> int:
        """The bridge side's structure changes (line <-> lumped) so far."""
        return int(self.gp[G_SWITCHES])

    def _start_lines(self, beta: float) -> None:
        ln = self.lines
        for a in (ln.rail, ln.fo, ln.thist, ln.uh, ln.fk):
            a[:] = 0.0
        ln.fade[:] = 0
        ln.dbeta[:] = np.nan
        self.gp[G_LUMP] = float(beta < self.beta_line)
        self.gp[G_SWITCHES] = 0.0
        self.gp[G_DONE_X] = self.gp[G_DONE_T] = -np.inf  # no nut-end outputs yet
        self.tables.check(beta - 1e-3, beta + 1e-3)
        for slot in range(1 if self.lumped else 0, N_ENDS if self.torsion else 2):
            _put(ln, slot, beta)
        self.beta_s = float(beta)
        self.pending[:] = beta

    def _lay(self, n0: int, beta: float, d: np.ndarray) -> None:
        """Lay departures ``d`` (rows d_B, d_F, d_B^Y, d_F^Y, t_B, t_F) into the lines."""
        preroll(n0, beta, np.ascontiguousarray(d), self.torsion, self.dual, self.modal,
                self.lines)

    # --- state ----------------------------------------------------------------------------
    def reset(self, F0: float, v_b0: float, initial: str = SAWTOOTH) -> None:
        """Start at beta0 (§11) from the X departures of ``initial``.

        The X departures of ``initial`` (sawtooth or rest) of steps < 0 are laid into the lines
        (modal bridge at rest, e = -d_B), everything else (Y, torsion, hair, modes) is zero, and
        the contact state is stick.
        """
        self._start_lines(self.beta0)
        p = self.lines.uh.size // (2 * N_LROWS) + self.lines.rail.size // N_LROWS
        d = np.zeros((6, p))
        d[0], d[1] = start_departures(initial, np.arange(-p, 0), self.fs, self.f0, v_b0,
                                      self.beta0)
        self._lay(-p, self.beta0, d)
        b = self._base_bank
        for a in (b.hist, b.fdl, b.outbuf, b.hsum):
            a[:] = 0.0
        self.cs[:] = 0.0
        self.cs[S_VB], self.cs[S_F] = v_b0, F0
        self.istate[I_STATE] = STICK
        for modes in (self.junc.body, self.junc.tip):
            modes[M_QR:M_QI + 1] = 0.0

    def take_over(self, fixed, n: int) -> None:
        """Continue a fixed-beta run at step n.

        The lines are rebuilt from the string and torsion departures of the last NH steps in the
        fixed model's rings (bridge passive while laying them), the hair lines and stick tip go
        on in place, and the controls, contact state and modes are copied. The body then sees
        the last bridge-side line delay of departures a second time, and the bridge signals'
        lead over physical time changes from tau_B/2 to the bridge-end filter's kept delay (6
        samples earlier at beta = 0.1; none with the bridge side lumped), so F_br jumps once at
        the switch; the contact states stay those of the fixed path (checked over 20 ms at
        beta = 0.1).
        """
        self._start_lines(fixed.beta)
        bank = fixed.bank
        nh = bank.nh
        idx = np.arange(n - nh, n) & (nh - 1)
        d = np.zeros((6, nh))
        for row, ch in enumerate((CH_DB, CH_DF, CH_DBY, CH_DFY, CH_TB, CH_TF)):
            if ch * 2 * nh < bank.hist.size and (self.dual or ch not in (CH_DBY, CH_DFY)):
                d[row] = bank.channel(ch)[idx]
        self._lay(n - nh, fixed.beta, d)
        self.cs[:] = fixed.cs
        self.istate[:] = fixed.istate
        for mine, theirs in zip(self.junc[::2], fixed.junc[::2], strict=True):
            mine[M_QR:M_QI + 1] = theirs[M_QR:M_QI + 1]

    # --- stepping -------------------------------------------------------------------------
    def check_beta(self, beta: np.ndarray) -> None:
        """Refuse raw bow positions outside `beta_range`.

        Then the smoothed ones, convex combinations of them and of the current one, stay inside
        too.
        """
        i = _first_outside(beta, self.beta_min, self.beta_max, False, True)
        if i >= 0:
            raise ParameterError(
                f"beta[{i}]", float(beta[i]), f"[{self.beta_min:.4g}, {self.beta_max:.4g})",
                "the moving-bow path (spec §4.5): the torsional bridge-side round trip must be "
                f">= {config.MOVING_MIN_SHORT_DELAY:g} samples, the X one >= "
                f"{config.MOVING_MIN_LINE_DELAY + 1:g} samples, and the nut-side line delays "
                f">= {config.MOVING_MIN_LINE_DELAY:g} samples")

    def run(self, n0: int, F, v_b, f_drive, beta) -> tuple:
        """Advance by len(v_b) steps from global step n0 with raw bow positions ``beta``.

        The positions are checked by `check_beta`.

        Returns (whether the outputs are finite, as the step loop found them; output rows
        ``FULL_FIELDS``, of which the base model fills the first ``len(BASE_FIELDS)``;
        states; the bow position used per step: smoothed and one control period late,
        module docstring).
        """
        n = v_b.size
        period = config.MOVING_CONTROL_PERIOD
        bs = np.empty(n + period)
        bs[:period] = self.pending
        beta_s = smooth(beta, self.beta_s, self._alpha, bs[period:])
        if n and self.tables.refused:  # before any state changes: a refused block leaves none
            self.tables.check(float(bs.min()) - 1e-3, float(bs.max()) + 1e-3)
        self.beta_s = beta_s
        self.pending = bs[n:].copy()
        out = np.empty((len(FULL_FIELDS), n))
        st = np.empty(n, np.uint8)
        loop, bank, b_min = step_loop(self.core2, True), self.bank, self._b_min
        ok = True
        a = 0
        while a < n:  # calls that end at the bank's block starts, each update before its step
            m = n0 + a
            b = n
            if b_min:
                if m & (b_min - 1) == 0:
                    _block_updates(bank.ci, bank.parts, bank.fdl, bank.outbuf, bank.hist,
                                   bank.nh, m)
                b = min(n, a + b_min - (m & (b_min - 1)))
            ok &= loop(m, LoopInputs(F[a:b], v_b[a:b], bs[a:b + period], f_drive[a:b]), bank,
                       self.lines, self.junc, self.scal, NO_PROBE, out, st, a)
            a = b
        return ok, out, st, bs[:n]

    def _probe_on_line(self) -> bool:
        """Whether the probe is read off the nut-side line at the next step's beta."""
        g = self.gp
        return (g[G_PROBE] - self.pending[0] * g[G_LX] >= config.MOVING_PROBE_MIN_GAP
                and g[G_LX] - g[G_HXF] - g[G_PROBE] >= config.MOVING_MIN_LINE_DELAY)

    def _filter_diagnostics(self) -> dict:
        """Design diagnostics of the table entry nearest each end's design beta."""
        out = {}
        for slot, beta in enumerate(self.lines.dbeta):
            if slot == E_TN and not self.torsion or not np.isfinite(beta):
                continue
            t = table_of(slot, self.lumped)
            j, w = table_cell(t, beta, self.tables.tgrid)
            d = self.tables.diagnostics[t, j + int(round(w))].as_dict()
            out[d["name"]] = d
        return out

    def diagnostics(self) -> dict:
        """End-filter design diagnostics at the current design beta, and the line layout."""
        return {"fs": self.fs, "f_c": float(self.params.numerics.f_c), "beta": self.beta_s,
                "body": self.params.features.body, "probe_delay_s": 0.0,
                "probe_on_line": bool(self._probe_on_line()),
                "moving_beta": {"design_beta": [None if not np.isfinite(b) else float(b)
                                                 for b in self.lines.dbeta[:N_ENDS if self.torsion
                                                                            else 2]],
                                "beta_min": self.beta_min,
                                "beta_max": self.beta_max,
                                "beta_line": self.beta_line,
                                "x_bridge_lumped": self.lumped,
                                "structure_switches": self.switches,
                                "beta_delay_steps": config.MOVING_CONTROL_PERIOD,
                                "control_period": config.MOVING_CONTROL_PERIOD,
                                "kernel_taps": config.FRAC_DELAY_TAPS,
                                "kernel_phases": config.FRAC_DELAY_PHASES,
                                "table_designs": len(self.tables.diagnostics)},
                "filters": self._filter_diagnostics()}
