"""Friction junction (spec §5) against a brute-force root finder, plus §16 item 10 residuals."""

from __future__ import annotations

import numpy as np
import pytest

from bowsim_core.model.friction import load_line_impedance, mu, solve_contact
from bowsim_core.model.states import FREE, SLIP_BACKWARD, SLIP_FORWARD, STICK
from tests.naive import solve_contact_naive

MU_S, MU_D, V0 = 0.8, 0.3, 0.1
Z_C = 0.55 * 1.8 / (0.55 + 1.8)  # Z_eff with torsion, 0.421 N s/m


def _random_cases(n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        mu_s = rng.uniform(0.4, 1.2)
        mu_d = rng.uniform(0.05, 0.95) * mu_s
        v0 = rng.uniform(0.01, 0.4)
        Z_c = rng.uniform(0.2, 1.0)
        F = rng.choice([0.0, rng.uniform(0.0, 3.0), rng.uniform(0.0, 0.3)], p=[0.05, 0.6, 0.35])
        # s_h: broad values plus values near the stick limit |f_st| = mu_s F
        if rng.random() < 0.3:
            s_h = rng.choice([-1, 1]) * mu_s * F / (2 * Z_c) * rng.uniform(0.9, 1.1)
        else:
            s_h = rng.uniform(-1.5, 1.5) * rng.choice([0.01, 0.1, 1.0])
        yield (float(s_h), float(Z_c), float(F), int(rng.integers(0, 4)), float(mu_s),
               float(mu_d), float(v0), bool(rng.random() < 0.8))


def test_mu_hyperbolic_limits():
    assert mu(0.0, MU_S, MU_D, V0) == pytest.approx(MU_S)
    assert mu(1e9, MU_S, MU_D, V0) == pytest.approx(MU_D, abs=1e-9)
    assert mu(V0, MU_S, MU_D, V0) == pytest.approx(0.5 * (MU_S + MU_D))
    assert mu(-0.05, MU_S, MU_D, V0) == mu(0.05, MU_S, MU_D, V0)


def test_solve_contact_matches_brute_force():
    n_checked = n_skipped = n_hysteresis = 0
    counts = np.zeros(4, int)
    for case in _random_cases(2500, seed=20261213):
        f, s, state = solve_contact(*case)
        f_n, s_n, state_n, gap = solve_contact_naive(*case)
        if gap < 1e-7:  # grid cannot decide a near-tangent intersection
            n_skipped += 1
            continue
        n_checked += 1
        assert state == state_n, case
        counts[state] += 1
        s_h, Z_c, F, prev = case[:4]
        if prev == state != STICK and abs(2 * Z_c * s_h) <= case[4] * F:
            n_hysteresis += 1  # stayed slipping although stick was feasible
        assert f == pytest.approx(f_n, abs=1e-9 * max(F, 1e-3)), case
        assert s == pytest.approx(s_n, abs=1e-9), case
    assert n_skipped < 0.01 * n_checked
    # every state must have been exercised, including the hysteresis region
    assert np.all(counts > 50), counts
    assert n_hysteresis > 5


@pytest.mark.parametrize("forward_slip", [True, False])
def test_residuals_item10(forward_slip):
    """§16 item 10 on random inputs: stick bound, slip residual, never the middle root."""
    for s_h, Z_c, F, prev, mu_s, mu_d, v0, _ in _random_cases(3000, seed=7):
        f, s, state = solve_contact(s_h, Z_c, F, prev, mu_s, mu_d, v0, forward_slip)
        if state == FREE:
            assert F == 0.0 and f == 0.0
            continue
        s_line = s_h + f / (2 * Z_c)
        if state == STICK:
            assert s == 0.0
            if forward_slip or f >= -mu_s * F:
                assert abs(f) <= mu_s * F * (1 + 1e-15)
            assert abs(s_line) < 1e-12  # contact velocity equals the hair velocity
        else:
            assert state in (SLIP_BACKWARD, SLIP_FORWARD)
            assert np.sign(s_line) == (-1 if state == SLIP_BACKWARD else 1)
            assert abs(f + np.sign(s_line) * F * mu(s_line, mu_s, mu_d, v0)) < 1e-12 * F
            # outer root: load line at least as steep as the friction curve
            assert F * (mu_s - mu_d) * v0 / (v0 + abs(s_line)) ** 2 <= 2 * Z_c * (1 + 1e-12)
            if not forward_slip:
                assert state != SLIP_FORWARD


def test_hysteresis_rule_in_the_three_intersection_region():
    """F Δμ/v0 > 2 Z_c: both stick and slip- exist; the previous state decides."""
    F = 1.0
    assert F * (MU_S - MU_D) / V0 > 2 * Z_C
    s_h = -0.95 * MU_S * F / (2 * Z_C)  # f_st = +0.95 mu_s F: stick feasible
    f1, s1, st1 = solve_contact(s_h, Z_C, F, STICK, MU_S, MU_D, V0, True)
    f2, s2, st2 = solve_contact(s_h, Z_C, F, SLIP_BACKWARD, MU_S, MU_D, V0, True)
    f3, s3, st3 = solve_contact(s_h, Z_C, F, FREE, MU_S, MU_D, V0, True)
    assert st1 == STICK and st3 == STICK and f1 == f3
    assert st2 == SLIP_BACKWARD and s2 < 0 and f2 > 0


def test_release_and_capture_thresholds():
    F = 0.5
    lim = MU_S * F / (2 * Z_C)
    # release: f_st just above mu_s F from stick -> slip-, just below -> stays stuck
    assert solve_contact(-lim * (1 + 1e-9), Z_C, F, STICK, MU_S, MU_D, V0, True)[2] == SLIP_BACKWARD
    assert solve_contact(-lim * (1 - 1e-9), Z_C, F, STICK, MU_S, MU_D, V0, True)[2] == STICK
    # forward release is mirrored
    assert solve_contact(lim * (1 + 1e-9), Z_C, F, STICK, MU_S, MU_D, V0, True)[2] == SLIP_FORWARD
    # capture: slip- persists for small positive s_h only while the discriminant is >= 0
    st = [solve_contact(x, Z_C, F, SLIP_BACKWARD, MU_S, MU_D, V0, True)[2]
          for x in np.linspace(-0.5, 0.5, 201)]
    assert st[0] == SLIP_BACKWARD and st[-1] != SLIP_BACKWARD


def test_forward_slip_off_holds_stick():
    F = 0.4
    s_h = 2.0 * MU_S * F / (2 * Z_C)  # f_st = -2 mu_s F
    f, s, state = solve_contact(s_h, Z_C, F, STICK, MU_S, MU_D, V0, False)
    assert state == STICK and s == 0.0 and f == pytest.approx(-2 * Z_C * s_h)
    f, s, state = solve_contact(s_h, Z_C, F, STICK, MU_S, MU_D, V0, True)
    assert state == SLIP_FORWARD and s > 0 and f < 0


def test_zero_force_is_free_and_free_counts_as_stick():
    f, s, state = solve_contact(0.3, Z_C, 0.0, STICK, MU_S, MU_D, V0, True)
    assert (f, s, state) == (0.0, 0.3, FREE)
    a = solve_contact(0.01, Z_C, 0.5, FREE, MU_S, MU_D, V0, True)
    b = solve_contact(0.01, Z_C, 0.5, STICK, MU_S, MU_D, V0, True)
    assert a == b


def test_load_line_impedance_defaults():
    """§5.2: Z_c = 0.421 N s/m with torsion, 0.381 with torsion and longitudinal hair."""
    assert load_line_impedance(0.55) == 0.55
    assert load_line_impedance(0.55, 1.8) == pytest.approx(Z_C) and Z_C == pytest.approx(0.421,
                                                                                       abs=5e-4)
    assert load_line_impedance(0.55, 1.8, 4.0) == pytest.approx(0.381, abs=5e-4)
