"""The moving bow with the seed's features (spec §4.5 with §7-9): the Y string's lines, the
2-D bridge, the hair lines and the stick tip on the moving path, as physics.

Fixed against moving path at constant beta for each feature group, and a slow sweep with every
feature on. The jitted loop against the slow reference is in tests/test_moving_full_naive.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from bowsim_core.analysis.classifier import classify_window
from bowsim_core.model.simulator import Simulator, simulate
from bowsim_core.model.states import STICK
from tests.test_moving_beta import FS, V_B, _force, _metrics, _params

GROUPS = {
    "dual+modal_2d": {"body": "modal_2d", "dual_polarization": True},
    "hair_longitudinal": {"hair_longitudinal": True},
    "stick_modes": {"hair_longitudinal": True, "stick_modes": True},
    "all": {"body": "modal_2d", "dual_polarization": True, "hair_longitudinal": True,
            "stick_modes": True},
}


def _group(name):
    feat = dict(GROUPS[name])
    return _params(feat.pop("body", "modal_1d"), **feat)


def _per_period(stat, x, state):
    """``stat`` of x over each whole period between consecutive slip starts."""
    starts = np.flatnonzero((state[1:] != STICK) & (state[:-1] == STICK)) + 1
    return np.array([stat(x[a:b]) for a, b in zip(starts[:-1], starts[1:], strict=True)])


def _rms(x):
    return np.sqrt(np.mean(x ** 2))


@pytest.mark.parametrize("group", list(GROUPS))
def test_constant_beta_moving_equals_fixed_per_feature_group(group):
    """0.6 s at beta = 0.1, F = 0.4 F_max: same regime, f1 within 0.05 %, slip duty within
    5 %, and over the last 0.3 s the RMS of F_fluc (dual) and the range of V_bEff (hair: its
    swing in each period, the median over the periods) within 5 % of the fixed-beta path's.
    The per-period swing agrees within 0.4 % in every group; the extremes over the whole 0.3 s
    are set by single outlier periods (5.3 % apart with the longitudinal hair alone)."""
    p = _group(group)
    beta = 0.1
    F = _force(p, beta)
    n = int(0.6 * FS)
    fixed_blk = simulate(p, n / FS, v_b=V_B, F=F, beta=beta).internal
    sim = Simulator(p, beta, moving_beta=True)
    moving_blk = sim.step(n, v_b=V_B, F=F)
    assert sim.moving
    fixed, moving = _metrics(p, fixed_blk, beta), _metrics(p, moving_blk, beta)
    assert fixed[0] == moving[0] == "helmholtz", (fixed, moving)
    assert abs(moving[1] / fixed[1] - 1) < 5e-4, (fixed, moving)
    assert abs(moving[2] / fixed[2] - 1) < 0.05, (fixed, moving)
    tail = slice(n - int(0.3 * FS), n)
    if p.features.dual_polarization:
        rms = [_rms(b.fluctuating_force[tail]) for b in (fixed_blk, moving_blk)]
        assert rms[0] > 0 and abs(rms[1] / rms[0] - 1) < 0.05, rms
    if p.features.hair_longitudinal:
        rng = [np.median(_per_period(np.ptp, b.effective_bow_velocity[tail], b.state[tail]))
               for b in (fixed_blk, moving_blk)]
        assert rng[0] > 0 and abs(rng[1] / rng[0] - 1) < 0.05, rng




def test_slow_sweep_with_every_feature_is_helmholtz_throughout():
    """beta 0.06 -> 0.12 over 2 s with every seed feature on, at a force inside the wedge
    over the whole sweep: Helmholtz in every 0.1 s window after 0.2 s, one moving run with no
    restart (the bridge side switches from lumped to the line once, near beta = 0.087), and
    the per-period RMS of F_br,X changes by at most 2 % between neighbouring periods."""
    p = _group("all")
    n = int(2.0 * FS)
    beta = np.linspace(0.06, 0.12, n)
    F = _force(p, 0.12)
    sim = Simulator(p, 0.06)
    blk = sim.step(n, v_b=V_B, F=F, beta=beta)
    assert sim.moving and sim.diagnostics["moving_beta"]["structure_switches"] == 1
    f0, f_c = p.string.f0, p.numerics.f_c
    w = int(0.1 * FS)
    for a in range(int(0.2 * FS), n - w + 1, w):
        seg = slice(a, a + w)
        lab = classify_window(blk.bridge_force_x[seg], blk.state[seg], FS, f0,
                              float(np.mean(blk.beta[seg])), V_B, f_c)
        assert lab.regime == "helmholtz", (a / FS, lab)
    rms = _per_period(_rms, blk.bridge_force_x, blk.state)[int(0.2 * f0):]
    jumps = np.abs(np.diff(rms)) / rms[:-1]
    assert jumps.max() <= 0.02, (jumps.max(), int(np.argmax(jumps)))
