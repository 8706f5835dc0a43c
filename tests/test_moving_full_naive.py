"""The moving bow (spec §4.5) with every core II feature (§7 Y string and transverse hair, §8
longitudinal hair, §9 stick modes, §6.2 modal_2d bridge) against the slow reference
`tests.naive.moving_naive`: across the string's bridge-side structure switches, per feature,
and through the take-over of a running fixed-beta model.

Tolerance 1e-11 (absolute; every compared signal peaks below 1 in SI units): the jitted sums
are reassociated (fastmath) where the reference uses numpy dot products, and the fixed-beta
part runs through the FFT convolver bank."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bowsim_core.model.base import CONTROL_SMOOTHING_S, SignalBlock
from bowsim_core.model.params import ModelParams
from bowsim_core.model.simulator import Simulator
from bowsim_core.model.states import STICK
from tests.naive import FULL_NAMES, kernel_full_naive, moving_naive

V_B = 0.05
ATOL = 1e-11
ALL_ON = dict(body="modal_2d", dual_polarization=True, hair_longitudinal=True,
              stick_modes=True)


def _params(body="modal_1d", probe=None, **feat):
    p = ModelParams()
    num = p.numerics if probe is None else dataclasses.replace(p.numerics,
                                                               probe_position=probe)
    return dataclasses.replace(p, numerics=num,
                               features=dataclasses.replace(p.features, body=body, **feat))


def _assert_close(blk: SignalBlock, ref: dict, atol: float = ATOL) -> dict:
    """States identical, every float field within atol; returns the max deviation per field."""
    np.testing.assert_array_equal(blk.state, ref["state"])
    dev = {}
    for name in FULL_NAMES:
        got, want = getattr(blk, name), ref[name]
        np.testing.assert_allclose(got, want, rtol=0, atol=atol, err_msg=name)
        dev[name] = float(np.max(np.abs(got - want)))
    return dev


def _moving_run(p, beta, F):
    """The jitted moving bow from the §11 start, and the reference, over the raw ``beta``."""
    n = beta.size
    v_b = np.full(n, V_B)
    sim = Simulator(p, float(beta[0]), moving_beta=True)
    blk = sim.step(n, v_b=v_b, F=F, beta=beta)
    ref = moving_naive(p, beta, v_b, F, smoothing_s=CONTROL_SMOOTHING_S)
    return sim, blk, ref


def test_every_feature_across_the_structure_switches():
    """(a) Every core II feature on, beta 0.11 -> 0.03 -> 0.11 within 6000 steps: the string's
    bridge side (X and Y) switches from the line to lumped and back (hysteresis), torsion's
    bridge-side read from the 8-tap kernel to the Lagrange interpolator and back; states
    identical and every output within 1e-11 (measured: at most 1.2e-12, sliding velocity)."""
    p = _params(**ALL_ON)
    n = 6000
    beta = np.interp(np.arange(n), [0, 300, 2700, 3300, 5700, n],
                     [0.11, 0.11, 0.03, 0.03, 0.11, 0.11])
    sim, blk, ref = _moving_run(p, beta, np.full(n, 0.5))
    assert sim.diagnostics["moving_beta"]["structure_switches"] == 2
    assert np.min(blk.beta) < 0.035  # torsion's round trip 2 D_TB < 5 samples: Lagrange
    assert np.any(blk.state != STICK) and np.any(blk.state == STICK)
    assert np.max(np.abs(blk.fluctuating_force)) > 1e-3  # the Y path and the hair are live
    assert np.ptp(blk.effective_bow_velocity) > 0.01
    assert np.max(np.abs(blk.bridge_force_y)) > 1e-3
    _assert_close(blk, ref)


@pytest.mark.parametrize("features", [
    dict(body="modal_1d", hair_longitudinal=True),
    dict(body="modal_2d", dual_polarization=True, probe=0.07),  # the probe on/off the line
    dict(body="rigid", hair_longitudinal=True, stick_modes=True),  # sigma_B = -1, lumped
], ids=["hair_l-modal_1d", "dual-modal_2d", "hair_l-stick-rigid"])
def test_one_feature_set_across_the_structure_switches(features):
    """(b) Shorter runs per feature set, beta 0.11 -> 0.05 -> 0.11 within 3600 steps (both
    switches of the string's bridge side, the torsional read on the 8-tap kernel throughout),
    force changed mid-run: states identical, every output within 1e-11. With dual + modal_2d
    the probe (x_p = 0.07 m) is read off the nut-side lines while the bow is below it (beta <
    0.071) and is v_tr / V_match while the bow is at or beyond it."""
    p = _params(**features)
    n = 3600
    beta = np.interp(np.arange(n), [0, 200, 1400, 1900, 3100, n],
                     [0.11, 0.11, 0.05, 0.05, 0.11, 0.11])
    F = np.where(np.arange(n) < 1700, 0.5, 0.4)
    sim, blk, ref = _moving_run(p, beta, F)
    assert sim.diagnostics["moving_beta"]["structure_switches"] == 2
    assert np.any(blk.state != STICK) and np.any(blk.state == STICK)
    if p.features.dual_polarization:
        assert np.max(np.abs(blk.fluctuating_force)) > 1e-4
        on = blk.probe_velocity_y != blk.match_velocity  # read off the line
        assert np.any(on) and not np.all(on)
    if p.features.hair_longitudinal:
        assert np.ptp(blk.effective_bow_velocity) > 0.01
    _assert_close(blk, ref)


def test_take_over_of_a_fixed_beta_run():
    """(c) A fixed-beta core II run (every feature, beta = 0.1) for 1500 steps (mid control
    period), then a ramp 0.1 -> 0.07 over 2000 steps: the simulator takes over on the
    moving path (lines laid from the fixed model's departures with the bridge passive; hair,
    tip, modes and carried state continued) and the string's bridge side then switches to
    lumped. The reference is `kernel_full_naive` for the fixed part and `moving_naive`
    continuing its state; states identical and every output within 1e-11 on both parts."""
    p = _params(**ALL_ON)
    k, n = 1500, 3500
    beta = np.r_[np.full(k, 0.1), np.linspace(0.0999, 0.07, n - k)]
    v_b, F = np.full(n, V_B), np.full(n, 0.5)
    sim = Simulator(p, 0.1)
    head = sim.step(k, v_b=v_b[:k], F=F[:k])
    assert not sim.moving
    tail = sim.step(n - k, v_b=v_b[k:], F=F[k:], beta=beta[k:])
    assert sim.moving and tail.first_sample == k
    assert sim.diagnostics["moving_beta"]["structure_switches"] == 1
    ref_head, state = kernel_full_naive(p, 0.1, v_b[:k], F[:k], smoothing_s=CONTROL_SMOOTHING_S,
                                        keep_state=True)
    ref_tail = moving_naive(p, beta, v_b, F, smoothing_s=CONTROL_SMOOTHING_S, fixed=state)
    _assert_close(head, ref_head)
    assert np.any(tail.state != STICK) and np.any(tail.state == STICK)
    _assert_close(tail, ref_tail)
