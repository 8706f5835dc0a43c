"""Body model (spec §6.1-6.2, §6.5): Eq. (1'), the trapezoidal junction, §16 items 4, 5, 24."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bowsim_core.errors import ParameterError
from bowsim_core.io.data import load_body_table
from bowsim_core.model.body import ModalBody, admittance, body_step, impulse_response
from tests.naive import body_response_naive

FS = 88200.0
Z0 = 0.55
N_IR = 1 << 17  # 1.5 s: the slowest mode (CBR, sigma = 15 /s) has decayed by e^-22
TABLE = load_body_table()


@pytest.fixture(scope="module")
def responses():
    """Impulse responses: modal_1d X, modal_2d X and Y."""
    b1 = ModalBody.from_table(TABLE, FS, Z0, "modal_1d")
    b2 = ModalBody.from_table(TABLE, FS, Z0, "modal_2d")
    return {"1d_x": impulse_response(b1, N_IR, "x"), "2d_x": impulse_response(b2, N_IR, "x"),
            "2d_y": impulse_response(b2, N_IR, "y")}


def _dtft(v, f):
    n = np.arange(v.size)
    return np.array([np.dot(v, np.exp(-2j * np.pi * ff * n / FS)) for ff in f]) / FS


def _peaks(Y_abs, f):
    k = np.nonzero((Y_abs[1:-1] > Y_abs[:-2]) & (Y_abs[1:-1] > Y_abs[2:]))[0] + 1
    return f[k], k


def test_table_levels_match_the_spec():
    """§6.5 step 3: band maxima and Re Y_xx at the first three harmonics of 146.8 Hz."""
    for (lo, hi), y_max in {(50, 300): 0.13, (300, 1000): 0.072, (1000, 3000): 0.080,
                            (3000, 6000): 0.027}.items():
        f = np.arange(lo, hi, 0.05)
        assert np.abs(admittance(f, TABLE)[0]).max() == pytest.approx(y_max, rel=0.02)
    re = admittance(146.8 * np.arange(1, 4), TABLE)[0].real
    assert re == pytest.approx([0.023, 0.006, 0.010], abs=6e-4)


def test_admittance_is_passive_and_symmetric():
    f = np.arange(0.5, FS / 2, 0.5)
    Y_xx, Y_yy, Y_xy = admittance(f, TABLE, "modal_2d")
    assert Y_xx.real.min() >= 0 and Y_yy.real.min() >= 0
    # at resonance Re G_k = Q_k/(m_k omega_k) > 0 (the sign fix of §13.1)
    one = dataclasses.replace(TABLE, f_hz=TABLE.f_hz[:1], Q=TABLE.Q[:1], m_kg=TABLE.m_kg[:1],
                              theta_deg=np.zeros(1), names=TABLE.names[:1], index=TABLE.index[:1])
    G = admittance(TABLE.f_hz[0], one)[0]
    assert G.real == pytest.approx(TABLE.Q[0] / (TABLE.m_kg[0] * 2 * np.pi * TABLE.f_hz[0]))
    assert abs(G.imag) < 1e-12
    # modal_1d keeps Y_xx (X-projected masses) and drops Y
    y1 = admittance(f[:1000], TABLE, "modal_1d")
    np.testing.assert_allclose(y1[0], Y_xx[:1000], rtol=1e-12)
    assert not np.any(y1[1]) and not np.any(y1[2])


@pytest.mark.parametrize("key,idx", [("1d_x", 0), ("2d_x", 0), ("2d_y", 1)])
def test_item4_impulse_response_reproduces_eq1_at_every_peak(responses, key, idx):
    """§16 item 4 (and the issue's modal_2d check for Y_yy): | |Y_d|/|Y| - 1 | <= 2 %."""
    f = np.arange(20.0, 8000.0, 0.05)
    Y = admittance(f, TABLE, "modal_2d")[idx]
    f_pk, k = _peaks(np.abs(Y), f)
    if idx == 0:
        assert f_pk.size == 39  # the spec's count for the default table
    else:
        assert f_pk.size >= 30
    V = responses[key][idx]
    Y_d = _dtft(V, f_pk)
    assert np.max(np.abs(np.abs(Y_d) / np.abs(Y[k]) - 1)) <= 0.02


def test_item4_cross_admittance(responses):
    """modal_2d: the Y response to an X impulse reproduces Y_xy of Eq. (1') at its peaks."""
    f = np.arange(20.0, 8000.0, 0.05)
    Y_xy = admittance(f, TABLE, "modal_2d")[2]
    f_pk, k = _peaks(np.abs(Y_xy), f)
    Y_d = _dtft(responses["2d_x"][1], f_pk)
    assert np.max(np.abs(Y_d / Y_xy[k] - 1)) <= 0.02


def test_item5_passive_and_reciprocal(responses):
    """§16 item 5: Re Y_d >= 0 on 0..fs/2 for xx and yy; V_X(Y impulse) = V_Y(X impulse)."""
    for key, idx in (("1d_x", 0), ("2d_x", 0), ("2d_y", 1)):
        Y_d = np.fft.rfft(responses[key][idx]) / FS
        assert Y_d.real.min() >= 0.0, key
    vy_after_x = responses["2d_x"][1]
    vx_after_y = responses["2d_y"][0]
    assert np.max(np.abs(vx_after_y - vy_after_x)) <= 1e-12 * np.max(np.abs(vy_after_x))
    assert not np.any(responses["1d_x"][1])


def test_impulse_response_samples_the_exact_mode_response():
    """F[0] = 1/h gives V[0] = sum cos^2/(2 m) and V[n>=1] the exact sampled response (§6.2)."""
    b = ModalBody.from_table(TABLE, FS, Z0, "modal_2d")
    V_x, _ = impulse_response(b, 50, "x")
    c = np.cos(TABLE.theta_rad)
    wk = 2 * np.pi * TABLE.f_hz
    sig = wk / (2 * TABLE.Q)
    wd = wk * np.sqrt(1 - 1 / (4 * TABLE.Q ** 2))
    n = np.arange(1, 50)[:, None] / FS
    exact = (c * c / TABLE.m_kg * np.real((1 + 1j * sig / wd)
                                          * np.exp((-sig + 1j * wd) * n))).sum(axis=1)
    assert V_x[0] == pytest.approx(np.sum(c * c / (2 * TABLE.m_kg)), rel=1e-12)
    np.testing.assert_allclose(V_x[1:], exact, rtol=1e-9, atol=1e-15)


def _run(body, i_x, i_y):
    q = body.new_state()
    out = np.empty((i_x.size, 4))
    for n in range(i_x.size):
        out[n] = body_step(q, body.E, body.g, body.cos_t, body.sin_t, body.M, body.Gamma,
                           i_x[n], i_y[n])
    return out


@pytest.mark.parametrize("mode", ["modal_1d", "modal_2d"])
def test_body_step_matches_naive_reference(mode):
    rng = np.random.default_rng(3)
    i_x = rng.normal(size=400) * 0.1
    i_y = rng.normal(size=400) * 0.1 if mode == "modal_2d" else np.zeros(400)
    out = _run(ModalBody.from_table(TABLE, FS, Z0, mode), i_x, i_y)
    if mode == "modal_1d":
        c = np.cos(TABLE.theta_rad)
        ref = body_response_naive(TABLE.f_hz, TABLE.Q, TABLE.m_kg / c ** 2,
                                  np.zeros(len(TABLE)), FS, Z0, i_x, i_y)
    else:
        ref = body_response_naive(TABLE.f_hz, TABLE.Q, TABLE.m_kg, TABLE.theta_deg, FS, Z0,
                                  i_x, i_y)
    for j in range(4):
        np.testing.assert_allclose(out[:, j], ref[j], rtol=1e-10, atol=1e-13)
    # the junction relations: F = 2 Z0 (i - V_B)
    np.testing.assert_allclose(out[:, 0], 2 * Z0 * (i_x - out[:, 2]), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(out[:, 1], 2 * Z0 * (i_y - out[:, 3]), rtol=1e-12, atol=1e-15)


def test_item24_theta_plus_180_changes_nothing():
    rng = np.random.default_rng(5)
    i_x, i_y = rng.normal(size=300), rng.normal(size=300)
    flipped = dataclasses.replace(TABLE, theta_deg=TABLE.theta_deg + 180.0)
    for mode in ("modal_1d", "modal_2d"):
        a = _run(ModalBody.from_table(TABLE, FS, Z0, mode), i_x, i_y)
        b = _run(ModalBody.from_table(flipped, FS, Z0, mode), i_x, i_y)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)


def test_modal_2d_with_zero_angles_equals_modal_1d_in_x():
    """Junction-level form of §16 item 23: all theta = 0 decouples Y and reproduces modal_1d."""
    rng = np.random.default_rng(6)
    i_x, i_y = rng.normal(size=300), rng.normal(size=300)
    zero = dataclasses.replace(TABLE, theta_deg=np.zeros(len(TABLE)))
    projected = dataclasses.replace(zero, m_kg=TABLE.m_kg / np.cos(TABLE.theta_rad) ** 2)
    a = _run(ModalBody.from_table(TABLE, FS, Z0, "modal_1d"), i_x, np.zeros(300))
    b = _run(ModalBody.from_table(projected, FS, Z0, "modal_2d"), i_x, i_y)
    np.testing.assert_allclose(b[:, [0, 2]], a[:, [0, 2]], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(b[:, 1], 2 * Z0 * i_y, rtol=1e-15)  # rigid in Y: V_Y = 0
    assert not np.any(b[:, 3])


def test_gamma_and_junction_matrix():
    b = ModalBody.from_table(TABLE, FS, Z0, "modal_2d")
    assert 2 * Z0 * np.trace(b.Gamma) * 2 == pytest.approx(2 * Z0 / FS * np.sum(1 / TABLE.m_kg))
    assert 2 * Z0 * np.sum(1 / TABLE.m_kg) / FS == pytest.approx(5.6e-3, rel=0.01)  # §6.2
    np.testing.assert_allclose(b.M @ (np.eye(2) + 2 * Z0 * b.Gamma), 2 * Z0 * np.eye(2),
                               atol=1e-14)
    assert b.Gamma[0, 1] == b.Gamma[1, 0]
    assert b.E.dtype == np.complex128 and b.g.dtype == np.complex128


def test_invalid_inputs():
    with pytest.raises(ParameterError, match="mode"):
        ModalBody.from_table(TABLE, FS, Z0, "rigid")
    with pytest.raises(ParameterError, match="fs"):
        ModalBody.from_table(TABLE, 0.0, Z0)
    with pytest.raises(ParameterError, match="Z0"):
        ModalBody.from_table(TABLE, FS, float("nan"))
    with pytest.raises(ParameterError, match="axis"):
        impulse_response(ModalBody.from_table(TABLE, FS, Z0), 10, "z")
    with pytest.raises(ParameterError, match="mode"):
        admittance(100.0, TABLE, "modal_3d")


def test_stick_tip_junction():
    """§9.1 trapezoidal tip: F = (I + Z Gamma_b)^-1 Z (2 u_in - U_pred), U = U_pred + Gamma_b F."""
    from bowsim_core.io.data import load_stick_table

    st = load_stick_table()
    tip = ModalBody.from_stick_table(st, FS, 4.0, 0.68, Q=30.0)
    assert tip.mode == "stick" and tip.E.size == 14
    assert np.allclose(np.abs(tip.E), np.exp(-np.pi * st.f_hz / 30.0 / FS))
    ref = ModalBody.from_table(dataclasses.replace(st, Q=np.full(14, 30.0)), FS, Z0, "modal_2d")
    np.testing.assert_array_equal(tip.E, ref.E)
    np.testing.assert_array_equal(tip.Gamma, ref.Gamma)
    Z = np.diag([4.0, 0.68])
    np.testing.assert_allclose((np.eye(2) + Z @ tip.Gamma) @ tip.M, Z, atol=1e-15)
    rng = np.random.default_rng(8)
    u_in = rng.normal(size=(200, 2))
    out = _run(tip, 2 * u_in[:, 0], 2 * u_in[:, 1])
    q = tip.new_state()
    for n in range(200):  # the same update written out
        U_pred = np.array([np.sum(q.real * tip.cos_t), np.sum(q.real * tip.sin_t)])
        F = np.linalg.solve(np.eye(2) + Z @ tip.Gamma, Z @ (2 * u_in[n] - U_pred))
        U = U_pred + tip.Gamma @ F
        q = tip.E * (q + tip.g * (F[0] * tip.cos_t + F[1] * tip.sin_t))
        np.testing.assert_allclose(out[n], [*F, *U], rtol=1e-10, atol=1e-14)
    # a hair line that is off exerts no force (its Z term dropped)
    off = ModalBody.from_stick_table(st, FS, 4.0, 0.0)
    assert not np.any(_run(off, 2 * u_in[:, 0], 2 * u_in[:, 1])[:, 1])
    with pytest.raises(ParameterError, match="Z_bt0"):
        ModalBody.from_stick_table(st, FS, 4.0, -1.0)
