"""The live run's model (bowsim_core.model.live.LiveModel): its blocks are the streaming
simulator's, decimated, bit for bit; the bow is kept, slid or re-placed by the one rule; a
re-placed bow reuses its simulator; a failing block says why and raises nothing."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from bowsim_core.model.decimate import Decimator
from bowsim_core.model.live import LiveModel
from bowsim_core.model.params import Controls, ModelParams
from bowsim_core.model.simulator import KEEP, REPLACE, SLIDE, Simulator

PARAMS = dataclasses.replace(ModelParams(), features=dataclasses.replace(
    ModelParams().features, body="rigid"))
N = 882  # internal samples per block (10 ms at 88.2 kHz)


def _controls(k: int, beta):
    b = np.broadcast_to(np.asarray(beta, float), (N,)).copy()
    return k * N, Controls(np.full(N, 0.4), np.full(N, 0.05), b), (float(b.min()), float(b.max()))


def test_blocks_are_the_simulators_decimated():
    live = LiveModel(PARAMS, 0.1, warm=(0.4, 0.05))
    ref, dec = Simulator(PARAMS, 0.1), Decimator(PARAMS.numerics.fs)
    betas = [0.1, 0.1, np.linspace(0.1, 0.102, N), 0.102]
    kinds = []
    for k, beta in enumerate(betas):
        n0, c, rng = _controls(k, beta)
        got = live.step(n0, c, rng)
        kinds.append(got.placement)
        want = dec(ref.step(N, v_b=c.v_b, F=c.F, beta=c.beta if k else None))
        assert got.error == "" and got.out.first_sample == want.first_sample
        for name in ("bridge_force_x", "contact_velocity", "beta", "state"):
            np.testing.assert_array_equal(getattr(got.out, name), getattr(want, name))
    assert kinds == [KEEP, KEEP, SLIDE, SLIDE]  # the bow where the model was built
    assert live.beta == pytest.approx(0.102)


def test_a_replaced_bow_reuses_its_simulator_and_a_failing_block_raises_nothing():
    live = LiveModel(PARAMS, 0.1)
    live.step(*_controls(0, 0.1))
    first = live.sim
    lo = live.moving_range[0]
    got = live.step(*_controls(1, lo / 2))  # below the moving path: re-placed
    assert got.placement == REPLACE and got.replaced and live.beta == pytest.approx(lo / 2)
    live.reset()
    assert live.step(*_controls(0, 0.1)).placement == REPLACE and live.sim is first
    n0, c, rng = _controls(1, 0.1)
    c.F[100] = math.nan
    bad = live.step(n0, c, rng)
    assert bad.out is None and bad.error.startswith("model step failed (ParameterError: F")
