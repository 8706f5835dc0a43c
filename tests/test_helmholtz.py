"""Helmholtz motion (spec §16 items 8-14): beta in {0.05, 0.07, 0.1}, F = 0.4 F_max,hyp(Z_eff),
rigid and modal_1d bodies, 1 s runs from the §11 sawtooth start, metrics over the last whole
periods of the classifier window (the last 0.4 s)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bowsim_core.analysis.classifier import classify_run
from bowsim_core.model.friction import mu
from bowsim_core.model.params import ModelParams
from bowsim_core.model.simulator import simulate
from bowsim_core.model.states import SLIP_BACKWARD, SLIP_FORWARD, STICK

V_B = 0.05


def _run(body, beta):
    p = ModelParams()
    p = dataclasses.replace(p, features=dataclasses.replace(p.features, body=body))
    s, fr = p.string, p.friction
    F_max = 2 * s.Z_eff / (fr.mu_s - fr.mu_d) * (V_B / beta + fr.v0)  # §15.2
    F = 0.4 * F_max
    return p, F, simulate(p, 1.0, v_b=V_B, F=F, beta=beta)


@pytest.fixture(scope="module", params=[(b, beta) for b in ("rigid", "modal_1d")
                                        for beta in (0.05, 0.07, 0.1)],
                ids=lambda x: f"{x[0]}-beta{x[1]}")
def case(request):
    body, beta = request.param
    p, F, run = _run(body, beta)
    blk = run.internal
    fs, f0 = p.numerics.fs, p.string.f0
    lab = classify_run(blk.bridge_force_x, blk.state, fs, f0, beta, V_B, p.numerics.f_c)
    tau = lab.q * fs / f0  # tau* (samples)
    n_per = int((lab.window_end - lab.window_start) // tau)
    n_win = int(round(n_per * tau))
    sl = slice(blk.state.size - n_win, blk.state.size)  # the last whole periods of W
    return dict(p=p, F=F, beta=beta, blk=blk, lab=lab, tau=tau, sl=sl, n_per=n_per)


def test_one_slip_per_period_helmholtz(case):  # item 8
    lab = case["lab"]
    assert lab.regime == "helmholtz", lab
    assert abs(lab.k - 1.0) < 0.05, lab.k


def test_fundamental_frequency(case):  # item 9
    f1 = case["p"].numerics.fs / case["tau"]
    assert abs(f1 / case["p"].string.f0 - 1.0) < 0.01, f1


def test_friction_residuals(case):  # item 10
    p, blk, sl = case["p"], case["blk"], case["sl"]
    fr, s = p.friction, p.string
    Zc = s.Z_eff
    f, st, Fe = blk.friction_force[sl], blk.state[sl], blk.effective_force[sl]
    v_c, vbe = blk.contact_velocity[sl], blk.effective_bow_velocity[sl]
    stick = st == STICK
    slip = (st == SLIP_BACKWARD) | (st == SLIP_FORWARD)
    assert stick.any() and slip.any() and np.all(stick | slip)
    assert np.all(np.abs(f[stick]) <= fr.mu_s * Fe[stick] * (1 + 1e-12))
    assert np.max(np.abs(v_c[stick] - vbe[stick])) < 1e-12
    # s from the load line: s = s_h + f/(2 Z_c), s_h = v_h - v_b, v_h = v_c - f/(2 Z_eff)
    s_h = v_c - f / (2 * s.Z_eff) - vbe
    sl_v = (s_h + f / (2 * Zc))[slip]
    np.testing.assert_allclose(sl_v, blk.sliding_velocity[sl][slip], rtol=0, atol=1e-14)
    resid = f[slip] + np.sign(sl_v) * Fe[slip] * mu(sl_v, fr.mu_s, fr.mu_d, fr.v0)
    assert np.max(np.abs(resid) / Fe[slip]) < 1e-12
    slope = Fe[slip] * (fr.mu_s - fr.mu_d) * fr.v0 / (fr.v0 + np.abs(sl_v)) ** 2
    assert np.all(slope <= 2 * Zc * (1 + 1e-12))  # never the middle root


def test_slip_duty_and_mean_slip_velocity(case):  # items 11, 12
    blk, sl, beta = case["blk"], case["sl"], case["beta"]
    st = blk.state[sl]
    d = np.mean(st != STICK)
    assert 0.8 * beta <= d <= 1.5 * beta, d / beta
    v_slip = np.mean(blk.contact_velocity[sl][st != STICK])
    ideal = -V_B * (1 - d) / d
    assert abs(v_slip / ideal - 1) < 0.03, v_slip / ideal


def test_mean_contact_velocity(case):  # item 13
    v_c = case["blk"].contact_velocity[case["sl"]]
    assert abs(np.mean(v_c)) < 0.03 * V_B


def test_bridge_force_fundamental_amplitude(case):  # item 14
    blk, sl, tau, beta = case["blk"], case["sl"], case["tau"], case["beta"]
    x = blk.bridge_force_x[sl]
    n = np.arange(x.size)
    a1 = 2.0 * abs(np.sum(x * np.exp(-2j * np.pi * n / tau))) / x.size
    ideal = 2 * case["p"].string.Z0 * V_B / (np.pi * beta)
    assert abs(a1 / ideal - 1) < 0.08, a1 / ideal


def test_probe_sees_the_helmholtz_corner(case):
    """At x_p the ideal Helmholtz velocity is v_b x_p/(beta L) for a fraction 1 - x_p/L of the
    period and -v_b (L - x_p)/(beta L) for the rest [L: Euphonics §9.3.1]; the displacement
    (the running integral of the velocity) swings by the plateau velocity times its duration.
    """
    p, blk, sl, beta = case["p"], case["blk"], case["sl"], case["beta"]
    x_p, L = p.numerics.probe_position, p.string.L
    v = blk.probe_velocity_x[sl]
    up = v > 0
    assert abs(up.mean() - (1 - x_p / L)) < 0.03
    v_up = V_B * x_p / (beta * L)
    assert abs(np.median(v[up]) / v_up - 1) < 0.1
    assert abs(np.median(v[~up]) / (-V_B * (L - x_p) / (beta * L)) - 1) < 0.1
    n_tau = int(round(case["tau"]))
    swing = np.ptp(blk.probe_displacement_x[-n_tau:])  # over the last period
    tau = case["tau"] / p.numerics.fs  # the simulated period (s)
    assert abs(swing / (np.mean(v[up]) * up.mean() * tau) - 1) < 0.05


@pytest.mark.parametrize("F,release", [(0.3, 270), (0.4, 272), (0.45, 274), (0.5, 278)])
def test_first_release_after_sawtooth_start(F, release):
    """§11: the first slip starts near (1 - beta) P0 / 2 = 270.4 samples (rigid, beta = 0.1),
    later as mu_s F approaches the corner jump 2 Z_c v_b / beta; an independent
    implementation released at samples 270, 272, 274 and 278 [P]."""
    p = ModelParams()
    p = dataclasses.replace(p, features=dataclasses.replace(p.features, body="rigid"))
    st = simulate(p, 400 / p.numerics.fs, v_b=V_B, F=F, beta=0.1).internal.state
    assert np.all(st[:260] == STICK)
    assert abs(int(np.argmax(st != STICK)) - release) <= 2
