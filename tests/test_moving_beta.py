"""Time-varying bow position (spec §4.5 recommended method, `bowsim_core.model.moving`).

The moving-bow path (delay lines, fractional bow junction, control-rate end filters) against
the fixed-beta reflection-function path, a slow sweep, the linear string, the naive
reference, streaming, fast changes and bad input."""

from __future__ import annotations

import dataclasses
import importlib.util

import numpy as np
import pytest

from bowsim_core.analysis.classifier import classify_run, classify_window
from bowsim_core.errors import ParameterError
from bowsim_core.model import config
from bowsim_core.model.base import CONTROL_SMOOTHING_S, SignalBlock
from bowsim_core.model.moving import beta_range, frac_delay_table, line_beta
from bowsim_core.model.params import ModelParams
from bowsim_core.model.simulator import Simulator, simulate
from bowsim_core.model.states import FREE, STICK
from tests.naive import moving_naive
from tests.test_linear_string import pole_fit

V_B = 0.05
FS = 88200.0
FS_OUT = 44100.0


def _params(body="modal_1d", **feat):
    p = ModelParams()
    return dataclasses.replace(p, features=dataclasses.replace(p.features, body=body, **feat))


def _force(p, beta, frac=0.4):
    s, fr = p.string, p.friction
    return frac * 2 * s.Z_eff / (fr.mu_s - fr.mu_d) * (V_B / beta + fr.v0)  # §15.2 F_max


def _metrics(p, blk, beta):
    """(regime, f1 (Hz), slip duty, |bridge-force fundamental| (N)) over the last whole
    periods of the classifier window, as in tests/test_helmholtz.py."""
    fs, f0 = p.numerics.fs, p.string.f0
    lab = classify_run(blk.bridge_force_x, blk.state, fs, f0, beta, V_B, p.numerics.f_c)
    tau = lab.q * fs / f0
    n_win = int(round(int((lab.window_end - lab.window_start) // tau) * tau))
    sl = slice(blk.state.size - n_win, blk.state.size)
    x = blk.bridge_force_x[sl]
    a1 = 2.0 * abs(np.sum(x * np.exp(-2j * np.pi * np.arange(x.size) / tau))) / x.size
    return lab.regime, fs / tau, float(np.mean(blk.state[sl] != STICK)), a1


@pytest.mark.parametrize("body,beta", [("modal_1d", 0.1), ("rigid", 0.07), ("modal_1d", 0.03)])
def test_constant_beta_reproduces_the_fixed_path(body, beta):
    """(1) Same regime, f1 within 0.2 %, slip duty within 5 %, |F_br fundamental| within 3 %
    of the fixed-beta path, 0.6 s runs at F = 0.4 F_max (measured, in parameter order: f1
    -0.007 / -0.012 / +0.013 %, duty +0.04 / -3.7 / +3.6 %, amplitude +0.12 / +0.11 /
    +0.07 %). Not bit-identical: the moving path splits each round trip into fractional line
    delays and end filters. At beta = 0.07 and 0.03 the X bridge side is lumped (§4.3.4
    pure delay), and at 0.03 the torsional one (3.4 samples) is read by the Lagrange
    interpolator."""
    p = _params(body)
    F = _force(p, beta)
    n = int(0.6 * FS)
    fixed = _metrics(p, simulate(p, n / FS, v_b=V_B, F=F, beta=beta).internal, beta)
    sim = Simulator(p, beta, moving_beta=True)
    moving = _metrics(p, sim.step(n, v_b=V_B, F=F), beta)
    assert sim.moving
    assert sim.diagnostics["moving_beta"]["x_bridge_lumped"] == (beta < line_beta(p))
    assert fixed[0] == moving[0] == "helmholtz"
    assert abs(moving[1] / fixed[1] - 1) < 2e-3, (fixed, moving)
    assert abs(moving[2] / fixed[2] - 1) < 0.05, (fixed, moving)
    assert abs(moving[3] / fixed[3] - 1) < 0.03, (fixed, moving)


def test_slow_sweep_stays_helmholtz_and_duty_tracks_beta():
    """(2) beta 0.08 -> 0.12 over 1 s at F = 0.4 F_max(0.1): one slip per period throughout;
    in every 0.1 s window the period stays within 0.5 % of the mean f1 of fixed-beta runs at
    0.08 ... 0.12 (which themselves span 0.45 %), the slip duty matches those runs
    (interpolated at the window's beta) within 10 %, and the duty grows with beta. At this
    force the fixed-beta duty / beta itself goes from 1.23 to 1.07 and f1 moves by 0.4 %, so
    the comparison is with the fixed path, not with duty = beta; the fixed path's own 0.1 s
    windows at constant beta = 0.09 scatter by 7 % in duty."""
    p = _params()
    F = _force(p, 0.1)
    n = int(1.2 * FS)
    beta = np.full(n, 0.08)
    a0 = int(0.2 * FS)
    beta[a0:] = np.linspace(0.08, 0.12, n - a0)
    blk = simulate(p, n / FS, v_b=V_B, F=F, beta=beta).internal
    grid = np.array([0.08, 0.09, 0.1, 0.11, 0.12])
    ref = np.array([_metrics(p, simulate(p, 0.6, v_b=V_B, F=F, beta=b).internal, b)[1:3]
                    for b in grid])
    st = blk.state
    w = int(0.1 * FS)
    duties = []
    for a in range(a0, n - w + 1, w):
        seg = slice(a, a + w)
        starts = np.flatnonzero((st[seg][1:] != STICK) & (st[seg][:-1] == STICK))
        periods = np.diff(starts)
        b_mid = float(np.mean(blk.beta[seg]))
        f_ref, d_ref = np.interp(b_mid, grid, ref[:, 0]), np.interp(b_mid, grid, ref[:, 1])
        assert np.all(np.abs(periods * f_ref / FS - 1) < 0.02), (a, periods)  # one slip each
        assert abs(FS / np.mean(periods) / np.mean(ref[:, 0]) - 1) < 5e-3, (a, b_mid)
        duties.append(np.mean(st[seg] != STICK))
        assert abs(duties[-1] / d_ref - 1) < 0.1, (a, b_mid, duties[-1], d_ref)
    assert duties[-1] > 1.15 * duties[0]
    # the one-pole smoother lags a ramp of slope 0.04/s by its time constant, and the kernel
    # uses the smoothed beta one control period late (bowsim_core.model.moving)
    lag = CONTROL_SMOOTHING_S + config.MOVING_CONTROL_PERIOD / FS
    assert blk.beta[-1] == pytest.approx(0.12 - 0.04 * lag, abs=1e-6)


@pytest.mark.parametrize("beta", [0.09, 0.03])
def test_linear_string_with_the_moving_machinery(beta):
    """(3) Rigid bridge, bow lifted, f_drive impulse on the moving path (beta = 0.09: X line;
    0.03: X bridge side lumped, short torsional read): partials n <= 10 within 0.1 % of
    n f0 sqrt(1 + b n^2), Q within 5 % of 500 (measured at 0.09: -0.004 ... +0.011 %,
    Q = 479-501, where the fixed-beta path gives 481-506; at 0.03: -0.013 ... -0.003 %,
    Q = 489-496)."""
    p = _params("rigid")
    s = p.string
    n = int(4.0 * FS)
    fd = np.zeros(n)
    fd[0] = 1.0
    sim = Simulator(p, beta, moving_beta=True)
    blk = sim.step(n, v_b=0.0, F=0.0, f_drive=fd)
    assert np.all(blk.state == FREE)
    b = np.pi ** 2 * s.B / (s.T * s.L ** 2)
    for k in range(1, 11):
        f_pred = k * s.f0 * np.sqrt(1 + b * k * k)
        f_k, Q = pole_fit(blk.bridge_force_x, FS, f_pred, 1 << 21)
        assert abs(f_k / f_pred - 1) < 1e-3, (k, f_k, f_pred)
        assert abs(Q / s.Q - 1) < 0.05, (k, Q)


@pytest.mark.parametrize("body", ["modal_1d", "rigid"])
def test_jitted_equals_naive(body):
    """(4) A 2000-step run with beta moving 0.1 -> 0.13 (redesigns and cross-fades every
    control period) and a force change, against tests.naive.moving_naive to 1e-12."""
    p = _params(body)
    n = 2000
    beta = np.linspace(0.1, 0.13, n)
    F = np.where(np.arange(n) < 900, 0.5, 0.3)
    v_b = np.full(n, V_B)
    ref = moving_naive(p, beta, v_b, F, smoothing_s=CONTROL_SMOOTHING_S)
    blk = Simulator(p, 0.1, moving_beta=True).step(n, v_b=v_b, F=F, beta=beta)
    assert np.any(blk.state != STICK) and np.any(blk.state == STICK)
    np.testing.assert_array_equal(blk.state, ref["state"])
    for name in ("bow_point_velocity", "torsion_velocity", "probe_displacement_x",
                 "probe_velocity_x", "bridge_force_x", "bridge_velocity_x", "friction_force",
                 "sliding_velocity", "contact_velocity", "beta"):
        np.testing.assert_allclose(getattr(blk, name), ref[name], rtol=0, atol=1e-12,
                                   err_msg=name)


def test_probe_on_the_moving_path():
    """The probe (x_p = 0.2 L) on the moving path is the velocity at x_p in physical time: at
    constant beta = 0.1 it matches the fixed path's probe, which lags by |x_p - x_b| / c0
    (30.0 samples; the runs' periods differ by 0.01 %, so the best lag within 8 samples of
    that is taken), with correlation > 0.995 and RMS within 2 % over the last 0.1 s of a
    0.4 s Helmholtz run; in Helmholtz motion the velocity at x_p is opposite to the bow for
    the fraction x_p / L = 0.2 of each period. With the bow at the probe (beta = 0.2) it is
    the bow-point velocity."""
    p = _params()
    beta = 0.1
    F = _force(p, beta)
    n = int(0.4 * FS)
    fixed = simulate(p, n / FS, v_b=V_B, F=F, beta=beta)
    sim = Simulator(p, beta, moving_beta=True)
    moving = sim.step(n, v_b=V_B, F=F)
    assert sim.diagnostics["probe_on_line"] and sim.diagnostics["probe_delay_s"] == 0.0
    lag = fixed.diagnostics["probe_delay_s"] * FS
    assert lag == pytest.approx((p.numerics.probe_position - beta * p.string.L) / p.string.c0
                                * FS)
    w = int(0.1 * FS)
    a = fixed.internal.probe_velocity_x[n - w:]

    def shifted(k):
        return moving.probe_velocity_x[n - w - k:n - k]

    k = max(range(int(round(lag)) - 8, int(round(lag)) + 9),
            key=lambda j: np.corrcoef(a, shifted(j))[0, 1])
    b = shifted(k)
    assert np.corrcoef(a, b)[0, 1] > 0.995, k
    assert abs(np.std(b) / np.std(a) - 1) < 0.02
    x_p = p.numerics.probe_position / p.string.L
    assert abs(np.mean(b < 0) - x_p) < 0.02
    assert not np.allclose(b, moving.bow_point_velocity[n - w - k:n - k], atol=0.05)
    sim = Simulator(p, 0.2, moving_beta=True)
    blk = sim.step(2000, v_b=V_B, F=0.4)
    assert not sim.diagnostics["probe_on_line"]
    np.testing.assert_array_equal(blk.probe_velocity_x, blk.bow_point_velocity)


def test_jitted_equals_naive_across_the_structure_switches():
    """(4b) beta 0.11 -> 0.03 -> 0.11 within 6000 steps: the X bridge side switches from the
    line to lumped and back (hysteresis) and the torsional read from the 8-tap kernel to the
    Lagrange interpolator and back; against tests.naive.moving_naive to 1e-11 (rounding: the
    jitted sums are reassociated (fastmath) where the reference uses numpy dot products; the
    differences reach 1.6e-12 N, 2e-12 of the peak, by step 560, before the first switch)."""
    p = _params()
    n = 6000
    beta = np.interp(np.arange(n), [0, 300, 2700, 3300, 5700, n], [0.11, 0.11, 0.03, 0.03,
                                                                   0.11, 0.11])
    F = np.full(n, 0.5)
    v_b = np.full(n, V_B)
    ref = moving_naive(p, beta, v_b, F, smoothing_s=CONTROL_SMOOTHING_S)
    sim = Simulator(p, 0.11, moving_beta=True)
    blk = sim.step(n, v_b=v_b, F=F, beta=beta)
    assert sim.diagnostics["moving_beta"]["structure_switches"] == 2
    np.testing.assert_array_equal(blk.state, ref["state"])
    for name in ("bow_point_velocity", "torsion_velocity", "probe_velocity_x",
                 "bridge_force_x", "bridge_velocity_x", "friction_force", "beta"):
        np.testing.assert_allclose(getattr(blk, name), ref[name], rtol=0, atol=1e-11,
                                   err_msg=name)


def test_sweep_across_the_line_switch_stays_helmholtz():
    """(2b) beta 0.06 -> 0.11 -> 0.06 at F = 0.45 N (Helmholtz over the whole range): the X
    bridge side switches to the line on the way up and back to lumped on the way down. Every
    0.1 s window after the start transient is helmholtz, every period after 0.2 s is within
    1 % of the nominal 600.8 samples, and over the 6 periods after each switch the RMS of
    F_br and of v per period changes by < 2.5 % from one period to the next (measured: at
    most 1.9 %; without laying the last departures into the line again at the switch back,
    v drops by 3.5 %)."""
    p = _params()
    n = int(2.0 * FS)
    t = np.arange(n) / FS
    beta = np.interp(t, [0, 0.3, 0.9, 1.5, 2.0], [0.06, 0.06, 0.11, 0.06, 0.06])
    sim = Simulator(p, 0.06)
    blk = sim.step(n, v_b=V_B, F=0.45, beta=beta)
    assert sim.diagnostics["moving_beta"]["structure_switches"] == 2
    w = int(0.1 * FS)
    for a in range(int(0.2 * FS), n - w + 1, w):
        lab = classify_window(blk.bridge_force_x[a:a + w], blk.state[a:a + w], FS,
                              p.string.f0, float(blk.beta[a + w // 2]), V_B, p.numerics.f_c)
        assert lab.regime == "helmholtz", (a, lab)
    st = blk.state
    starts = np.flatnonzero((st[1:] != STICK) & (st[:-1] == STICK))
    periods = np.diff(starts)[starts[1:] > int(0.2 * FS)]
    assert np.all(np.abs(periods * p.string.f0 / FS - 1) < 0.01), periods
    M = config.MOVING_CONTROL_PERIOD
    ticks = np.arange(0, n, M)
    low = np.array([blk.beta[k:k + M].min() for k in ticks])
    b_line = line_beta(p)
    up = ticks[np.argmax(low >= b_line * (1 + config.MOVING_LINE_HYSTERESIS))]
    down = ticks[(ticks > up) & (low < b_line)][0]
    P = int(round(FS / p.string.f0))
    for sw in (up, down):
        for x in (blk.bridge_force_x, blk.bow_point_velocity):
            rms = np.array([np.std(x[a:a + P]) for a in range(sw - P, sw + 6 * P, P)])
            assert np.all(np.abs(rms[1:] / rms[:-1] - 1) < 0.025), (sw, rms)


def _assert_same(a: SignalBlock, b: SignalBlock):
    for f in dataclasses.fields(SignalBlock):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y), f.name
        else:
            assert x == y, f.name


@pytest.mark.parametrize("start", [0, 1500])
def test_streaming_equals_offline(start):
    """(5) Bit-identical for any cut into blocks, whether beta moves from the first sample or
    the simulator switches from the fixed path mid-run (start = 1500)."""
    p = _params()
    n = 12000
    t = np.arange(n) / FS
    beta = np.full(n, 0.1)
    beta[start:] = 0.1 + 0.02 * np.sin(2 * np.pi * 8 * t[start:])
    F = 0.5 + 0.1 * np.sin(2 * np.pi * 5 * t)
    run = simulate(p, n / FS, v_b=V_B, F=F, beta=beta)
    sim = Simulator(p, beta=0.1)
    sizes = [1, 7, 0, 64, 333, 1000, 2, 4096, 127]
    blocks, pos, i = [], 0, 0
    while pos < n:
        k = min(sizes[i % len(sizes)], n - pos)
        blk = sim.step(k, v_b=V_B, F=F[pos:pos + k], beta=beta[pos:pos + k])
        if k:
            blocks.append(blk)
        pos += k
        i += 1
    assert sim.moving
    _assert_same(SignalBlock.concatenate(blocks), run.internal)
    assert np.ptp(run.internal.beta) > 0.03
    again = simulate(p, n / FS, v_b=V_B, F=F, beta=beta)  # deterministic
    _assert_same(again.internal, run.internal)


def test_fast_beta_change_stays_bounded():
    """(6) beta 0.065 -> 0.2 in 50 ms with the bow on: finite, bounded, and after the change
    the bow-point velocity and bridge force stay at the fixed-beta-0.2 level."""
    p = _params()
    n = int(0.3 * FS)
    beta = np.full(n, 0.065)
    a, b = int(0.05 * FS), int(0.1 * FS)
    beta[a:b] = np.linspace(0.065, 0.2, b - a)
    beta[b:] = 0.2
    F = 0.6
    blk = simulate(p, n / FS, v_b=V_B, F=F, beta=beta).internal
    ref = simulate(p, n / FS, v_b=V_B, F=F, beta=0.2).internal
    for name in ("bow_point_velocity", "bridge_force_x"):
        x, r = getattr(blk, name), getattr(ref, name)
        assert np.all(np.isfinite(x))
        tail = slice(n - int(0.1 * FS), n)
        assert np.max(np.abs(x)) < 3 * np.max(np.abs(r)), name
        assert np.std(x[tail]) < 1.5 * np.std(r[tail]), name
    # bow lifted during and after the change: the free string only decays
    blk = simulate(p, n / FS, v_b=V_B, F=np.where(np.arange(n) < a, F, 0.0), beta=beta).internal
    e = np.convolve(blk.bow_point_velocity ** 2, np.ones(2000) / 2000, "valid")
    assert np.all(np.isfinite(e)) and e[-1] < e[b]


@pytest.mark.parametrize("beta,match", [
    (lambda n: np.r_[np.full(n - 1, 0.1), 0.6], "beta\\[2"),
    (lambda n: np.r_[0.1, np.nan, np.full(n - 2, 0.1)], "beta\\[1\\]"),
    (lambda n: np.r_[0.1, 0.0, np.full(n - 2, 0.1)], "beta\\[1\\]"),
    (lambda n: np.full(n + 1, 0.1), "shape"),
    (lambda n: np.linspace(0.1, 0.015, n), "moving-bow path"),  # beta_min = 0.0174
])
def test_bad_beta_arrays_are_refused(beta, match):
    """(7) Out of (0, 0.5), NaN, wrong length, or below the moving path's beta_min: clear
    ParameterErrors naming beta; the refused step does not advance the simulator."""
    n = 3000
    sim = Simulator(_params(), 0.1)
    with pytest.raises(ParameterError, match=match) as exc:
        sim.step(n, v_b=V_B, F=0.5, beta=beta(n))
    assert exc.value.field.startswith("beta")
    assert sim.n == 0 and not sim.moving


def test_beta_range():
    """The range: torsion's short read sets beta_min = 2 c_t / (2 L f_s) = 0.0174, the
    lumped X bridge side's 8-tap read alone 5 c0 / (2 L f_s) = 0.0083; the X line needs
    beta >= 0.0865."""
    lo, hi = beta_range(_params())
    s = _params().string
    assert lo == pytest.approx(s.c_t / (s.L * FS), rel=1e-6) and hi == 0.5
    assert beta_range(_params(torsion=False))[0] == pytest.approx(5 * s.c0 / (2 * s.L * FS),
                                                                  rel=1e-6)
    assert 0.08 < line_beta(_params()) < 0.09
    tab = frac_delay_table()
    assert tab.shape == (257, 8)
    np.testing.assert_allclose(tab.sum(axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(tab[0], np.eye(8)[3], atol=1e-15)  # phase 0: the sample itself
    np.testing.assert_allclose(tab[-1], np.eye(8)[4], atol=1e-15)


def test_design_tables_are_built_before_the_run_and_refused_entries_raise(monkeypatch):
    """The end-filter design tables are built whole with the first moving model, so no
    design runs while the bow moves; an entry whose design fails is kept as refused, and
    only a block whose bow positions would use it raises, naming beta."""
    import bowsim_core.model.moving as mv

    p0 = _params()
    p = dataclasses.replace(p0, numerics=dataclasses.replace(
        p0.numerics, probe_position=1.01 * p0.numerics.probe_position))  # tables of its own
    calls = []
    design = mv.end_filter

    def refusing(params, beta, slot, lumped=False):
        calls.append(beta)
        if slot == mv.E_XB and abs(beta - 0.15) < 1e-3:
            raise ParameterError("beta", beta, "the moving-bow range", "end filter: test")
        return design(params, beta, slot, lumped)

    monkeypatch.setattr(mv, "end_filter", refusing)
    try:
        sim = Simulator(p, 0.1)
        sim.step(1000, v_b=V_B, F=0.5)
        sim.step(3000, v_b=V_B, F=0.5, beta=np.linspace(0.1, 0.13, 3000))  # the tables are built
        tb = mv.tables(p)
        assert len(tb.refused) == 1 and len(tb.diagnostics) + 1 == len(calls)
        n_designs = len(calls)
        sim.step(3000, v_b=V_B, F=0.5, beta=np.linspace(0.13, 0.12, 3000))
        assert len(calls) == n_designs  # nothing designed while the bow moves
        n_before = sim.n
        with pytest.raises(ParameterError, match="end filter: test") as exc:
            sim.step(3000, v_b=V_B, F=0.5, beta=np.linspace(0.12, 0.16, 3000))
        assert exc.value.field == "beta" and sim.n == n_before
        blk = sim.step(3000, v_b=V_B, F=0.5, beta=np.full(3000, 0.12))  # and the run goes on
        assert np.all(np.isfinite(blk.bridge_force_x))
    finally:
        mv.tables.cache_clear()


@pytest.mark.parametrize("features", [{}, {"body": "modal_2d", "dual_polarization": True,
                                           "hair_longitudinal": True, "stick_modes": True}])
def test_placement_rule(features):
    """One rule for every feature set: keep within tolerance, re-place at a run's start,
    slide during a run inside the moving range, re-place outside it; `step` slides or raises
    with the same range."""
    from bowsim_core.model.simulator import KEEP, REPLACE, SLIDE

    body = features.pop("body", "modal_1d")
    sim = Simulator(_params(body, **features), 0.1)
    lo = sim.moving_range[0]
    assert sim.placement(0.1, 0.1) == KEEP
    assert sim.placement(0.1, 0.1001, tolerance=0.01) == KEEP
    assert sim.placement(0.1, 0.12) == REPLACE  # a run's start
    sim.step(100, v_b=V_B, F=0.5)
    assert sim.placement(0.1, 0.12) == SLIDE
    assert sim.placement(0.9 * lo, 0.1) == REPLACE
    with pytest.raises(ParameterError, match=r"beta\[\d+\]"):
        sim.step(10, v_b=V_B, F=0.5, beta=np.linspace(0.1, 0.9 * lo, 10))
    sim.step(100, v_b=V_B, F=0.5, beta=np.linspace(0.1, 0.11, 100))
    assert sim.moving and sim.placement(0.11, 0.11) == SLIDE


@pytest.mark.ros
@pytest.mark.skipif(importlib.util.find_spec("rclpy") is None, reason="needs rclpy")
def test_simulator_node_slides_the_bow(executor, ros_context, spin, tmp_path):
    """The ROS simulator node passes the gesture's beta per sample: a ramp 0.1 -> 0.12 moves
    the bow on the moving path (no restart, nothing refused) and the motion stays Helmholtz."""
    from bowsim_nodes import messages
    from tests.test_nodes_graph import graph, run_until, steady_labels

    script = tmp_path / "slide.yaml"
    script.write_text("start: {force: 0.4, velocity: 0.05, beta: 0.1}\nsegments:\n"
                      "  - hold: {duration: 0.1}\n  - ramp: {duration: 0.4, beta: 0.12}\n")
    n = graph(executor, ros_context, sim={"duration_s": 0.6},
              gesture={"script": str(script), "use_sim_time": True})
    sim = n["simulator"]
    run_until(executor, spin, sim, 0.6)
    spin(executor, lambda: len(n["probe"].labels) >= 50, 5.0)
    beta = np.concatenate([messages.view(m.beta) for m in n["probe"].contact])
    assert beta[0] == 0.1 and abs(beta[-1] - 0.12) < 1e-4 and np.all(np.diff(beta) >= 0)
    assert sim.live.sim.moving and sim.counters["beta_changes"] > 0
    assert sim.counters["beta_replaced"] == sim.counters["beta_refused"] == 0
    assert sim.counters["non_finite_resets"] == 0
    assert [k for k in sim.counters if k.startswith("restarts.")] == ["restarts.start"]
    counts = steady_labels(n["probe"].labels)
    assert counts["helmholtz"] >= 0.9 * sum(counts.values()), counts


@pytest.mark.ros
@pytest.mark.skipif(importlib.util.find_spec("rclpy") is None, reason="needs rclpy")
def test_simulator_node_re_places_the_bow_where_it_cannot_slide(executor, ros_context, spin,
                                                                 tmp_path):
    """At the run's start (gesture beta 0.015 != default_beta 0.1) and below the moving path's
    beta_min (0.0174) the node re-places the bow (fixed-beta model from the sawtooth); above
    it, the bow slides."""
    from bowsim_nodes import messages
    from tests.test_nodes_graph import graph, run_until

    script = tmp_path / "steps.yaml"
    script.write_text("start: {force: 0.3, velocity: 0.05, beta: 0.015}\nsegments:\n"
                      "  - hold: {duration: 0.1}\n  - constant: {duration: 0.1, beta: 0.017}\n"
                      "  - ramp: {duration: 0.1, beta: 0.04}\n")
    n = graph(executor, ros_context, classifier=False, sim={"duration_s": 0.35},
              gesture={"script": str(script), "use_sim_time": True})
    sim = n["simulator"]
    run_until(executor, spin, sim, 0.35)
    spin(executor, lambda: len(n["probe"].contact) >= 35, 5.0)
    beta = np.concatenate([messages.view(m.beta) for m in n["probe"].contact])
    assert beta[0] == 0.015 and beta[int(0.15 * FS_OUT)] == 0.017 and abs(beta[-1] - 0.04) < 1e-9
    assert sim.counters["beta_replaced"] >= 2 and sim.counters["beta_refused"] == 0
    assert sim.live.sim.moving and sim.counters["non_finite_resets"] == 0


@pytest.mark.ros
@pytest.mark.skipif(importlib.util.find_spec("rclpy") is None, reason="needs rclpy")
def test_beta_sweep_with_every_feature_slides_the_bow(executor, ros_context, spin):
    """The shipped beta_sweep.yaml (F = 0.5 N, beta 0.02 -> 0.2 log-spaced over 4 s) with
    every seed feature on: the bow slides from the first block on (only the run's start
    re-places it), and every 0.1 s window whose bow positions lie in 0.08 ... 0.125 is
    Helmholtz. (The map M5 has this force inside the wedge from beta = 0.045; coming from
    multiple slip below F_min the string stays in double slip up to beta = 0.076, where an
    offline sweep started from the sawtooth at 0.045 is Helmholtz at once; above about 0.13
    F_max of this body dips below 0.5 N, as in M5.)"""
    from bowsim_nodes import messages
    from tests.test_nodes_graph import graph, run_until

    features = {"features.body": "modal_2d", "features.dual_polarization": True,
                "features.hair_longitudinal": True, "features.stick_modes": True}
    n = graph(executor, ros_context, sim={"duration_s": 4.6, **features},
              gesture={"script": "beta_sweep.yaml", "use_sim_time": True})
    sim = n["simulator"]
    run_until(executor, spin, sim, 4.6, timeout=300.0)
    labels = n["probe"].labels
    last = int(4.5 * FS_OUT)  # the start of the run's last 0.1 s window
    assert spin(executor, lambda: labels and labels[-1].window_start_sample >= last, 20.0)
    assert len(labels) == int((4.6 - 0.1) * 100) + 1  # every window at the 10 ms hop
    assert sim.live.sim.moving and sim.counters["beta_changes"] > 40
    assert sim.counters["beta_replaced"] == 1 and sim.counters["beta_refused"] == 0
    assert [k for k in sim.counters if k.startswith("restarts.")] == ["restarts.start"]
    assert sim.counters["non_finite_resets"] == 0
    beta = np.concatenate([messages.view(m.beta) for m in n["probe"].contact])
    inside = 0
    for m in n["probe"].labels:
        b = beta[m.window_start_sample:m.window_start_sample + int(0.1 * FS_OUT)]
        if b.size and 0.08 <= b.min() and b.max() <= 0.125:
            inside += 1
            assert m.regime_name == "helmholtz", (m.window_start_sample / FS_OUT, b.mean())
    assert inside >= 60  # 0.78 s of the sweep: 67 windows at the 10 ms hop
