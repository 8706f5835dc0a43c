"""The jitted kernel (partitioned FFT + direct heads) against the per-sample naive reference."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bowsim_core.model.base import CONTROL_SMOOTHING_S
from bowsim_core.model.params import ModelParams
from bowsim_core.model.simulator import Simulator
from bowsim_core.model.states import SLIP_BACKWARD, SLIP_FORWARD, STICK
from tests.naive import kernel_naive

FIELDS = ("bow_point_velocity", "torsion_velocity", "probe_velocity_x", "probe_displacement_x",
          "bridge_force_x", "bridge_velocity_x", "friction_force", "sliding_velocity",
          "contact_velocity", "effective_force")


def _params(body, torsion=True, probe=0.138):
    p = ModelParams()
    return dataclasses.replace(
        p, features=dataclasses.replace(p.features, body=body, torsion=torsion),
        numerics=dataclasses.replace(p.numerics, probe_position=probe))


def _compare(params, beta, v_b, F, block_override=None, f_drive=None):
    sim = Simulator(params, beta, _block_override=block_override)
    blk = sim.step(v_b.size, v_b=v_b, F=F, f_drive=f_drive)
    ref = kernel_naive(params, beta, v_b, F, f_drive=f_drive, smoothing_s=CONTROL_SMOOTHING_S)
    np.testing.assert_array_equal(blk.state, ref["state"])
    for name in FIELDS:
        got, want = getattr(blk, name), ref[name]
        scale = max(1.0, float(np.max(np.abs(want))))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * scale, err_msg=name)
    return blk


CASES = [  # (body, beta, F): stick-slip Helmholtz starts at several beta, both bodies
    ("rigid", 0.1, 0.4),
    ("modal_1d", 0.1, 0.4),
    ("modal_1d", 0.05, 0.8),
    ("rigid", 0.2, 0.3),
    ("modal_1d", 0.03, 1.5),
]


@pytest.mark.parametrize("body,beta,F", CASES)
def test_kernel_matches_naive(body, beta, F):
    n = 900  # past the first release (about (1 - beta) P0 / 2 = 270-290 samples)
    blk = _compare(_params(body), beta, np.full(n, 0.05), np.full(n, F))
    assert np.any(blk.state == STICK) and np.any(blk.state == SLIP_BACKWARD)


def test_kernel_matches_naive_forward_slip_and_varying_controls():
    # low force at small beta: the dispersive precursor triggers early slips, some forward
    n = 1400
    t = np.arange(n) / 88200.0
    v_b = 0.05 + 0.02 * np.sin(2 * np.pi * 40 * t)
    F = 0.08 + 0.04 * np.sin(2 * np.pi * 25 * t) ** 2
    blk = _compare(_params("modal_1d"), 0.02, v_b, F)
    assert np.any(blk.state == SLIP_FORWARD)


@pytest.mark.parametrize("block", [0, 16, 128])
def test_block_layouts_agree_with_naive(block):
    """All-direct (0) and forced FFT block sizes give the same run as the reference."""
    n = 700
    _compare(_params("rigid", probe=0.03), 0.1, np.full(n, 0.05), np.full(n, 0.4),
             block_override=block)


def test_free_string_impulse_matches_naive():
    """Bow lifted (F = 0), torsion off, an impulse driven at the bow: linear path only."""
    n = 800
    f_drive = np.zeros(n)
    f_drive[3] = 1.0
    _compare(_params("modal_1d", torsion=False), 0.13, np.full(n, 0.05), np.zeros(n),
             f_drive=f_drive)


def test_split_modal_1d_junction_equals_body_step():
    """The kernel's split real/imaginary modal_1d update is body.body_step (cos 1, sin 0)."""
    from bowsim_core.io.data import load_body_table
    from bowsim_core.model.body import ModalBody, body_step
    from bowsim_core.model.kernel import M_QI, M_QR, _body_1d, modal_arrays

    body = ModalBody.from_table(load_body_table(), 88200.0, 0.55, "modal_1d")
    q = np.zeros(body.E.size, np.complex128)
    modes, mats = modal_arrays(body)
    qr, qi = modes[M_QR], modes[M_QI]
    v_pred = 0.0  # the §11 start: body at rest
    rng = np.random.default_rng(3)
    for i_x in rng.standard_normal(3000) * 0.1:
        F, _, V, _ = body_step(q, body.E, body.g, body.cos_t, body.sin_t, body.M, body.Gamma,
                               i_x, 0.0)
        F1, V1, v_pred = _body_1d(modes, mats, i_x, v_pred)
        assert abs(F1 - F) <= 1e-13 * max(1.0, abs(F)) and abs(V1 - V) <= 1e-13
    np.testing.assert_allclose(qr + 1j * qi, q, rtol=0, atol=1e-13)
