"""Linear string (spec §16 items 1-3): partial frequencies and Q's of the free X string and of
torsion, by one-pole fits to the zero-padded spectrum of the bridge force / torsion velocity.

Items 1-2 use the §16 protocol (rigid body, bow lifted F = 0, §11 sawtooth start, 8 s of
F_br,X). Item 3 drives torsion with f[0] = 1 N at the lifted bow and records w."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bowsim_core.model.params import ModelParams
from bowsim_core.model.simulator import simulate


def pole_fit(x, fs, f_guess, n_fft):
    """Fit one decaying pole near f_guess: 1/X(f) = p0 + p1 f over the half-power bins.

    Returns (f_n, Q) with f_n = -Re(p0/p1) and sigma_f = -Im(p0/p1) (Hz), Q = f_n/(2 sigma_f).
    """
    X = np.fft.rfft(x, n_fft)
    f = np.arange(X.size) * fs / n_fft
    lo, hi = np.searchsorted(f, [0.99 * f_guess, 1.01 * f_guess])
    k = lo + int(np.argmax(np.abs(X[lo:hi])))
    p2 = np.abs(X[k]) ** 2
    a = k
    while np.abs(X[a - 1]) ** 2 >= p2 / 2:
        a -= 1
    b = k
    while np.abs(X[b + 1]) ** 2 >= p2 / 2:
        b += 1
    ff = f[a:b + 1]
    A = np.stack([np.ones_like(ff), ff], axis=1).astype(complex)
    p0, p1 = np.linalg.lstsq(A, 1.0 / X[a:b + 1], rcond=None)[0]
    r = p0 / p1
    f_n, sig = -r.real, -r.imag
    return f_n, f_n / (2.0 * sig)


def _rigid():
    p = ModelParams()
    return dataclasses.replace(p, features=dataclasses.replace(p.features, body="rigid"))


@pytest.mark.parametrize("beta", [0.02, 0.05, 0.1, 0.2])
def test_string_partials_and_q(beta):  # items 1, 2
    p = _rigid()
    s = p.string
    fs = p.numerics.fs
    run = simulate(p, 8.0, v_b=0.05, F=0.0, beta=beta)
    x = run.internal.bridge_force_x
    assert np.all(run.internal.state == 3)  # free: the bow is lifted
    b = np.pi ** 2 * s.B / (s.T * s.L ** 2)
    q_tol = 0.2 if beta < 0.05 else 0.1
    checked = 0
    for n in range(1, 21):
        if abs(np.sin(n * np.pi * beta)) < 0.05:  # a node of the sawtooth excitation
            continue
        f_pred = n * s.f0 * np.sqrt(1 + b * n * n)
        f_n, Q = pole_fit(x, fs, f_pred, 1 << 22)
        assert abs(f_n / f_pred - 1) < 1e-3, (n, f_n, f_pred)
        if n <= 10:
            assert abs(Q / s.Q - 1) < q_tol, (n, Q)
        checked += 1
    assert checked >= 16  # at most the multiples of 1/beta are nodes


@pytest.mark.parametrize("beta", [0.02, 0.05, 0.1, 0.2])
def test_torsion_partials_and_q(beta):  # item 3
    p = _rigid()
    s = p.string
    fs = p.numerics.fs
    n_steps = int(0.5 * fs)
    f_drive = np.zeros(n_steps)
    f_drive[0] = 1.0
    run = simulate(p, 0.5, v_b=0.05, F=0.0, beta=beta, f_drive=f_drive)
    w = run.internal.torsion_velocity[400:]
    f_t = s.c_t / (2 * s.L)
    checked = 0
    for n in range(1, 6):
        if abs(np.sin(n * np.pi * beta)) < 0.05:
            continue
        f_n, Q = pole_fit(w, fs, n * f_t, 1 << 20)
        assert abs(f_n / (n * f_t) - 1) < 5e-3, (n, f_n)
        assert abs(Q / s.Q_t - 1) < 0.1, (n, Q)
        checked += 1
    assert checked >= 4
