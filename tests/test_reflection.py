"""Reflection-function design (spec §4.3): checks, short-segment rule, delays and loop modes."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest

from bowsim_core.errors import ParameterError
from bowsim_core.model import config
from bowsim_core.model.params import Features, ModelParams
from bowsim_core.model.reflection import (
    ReflectionFilter,
    design_line,
    design_one_way,
    design_segment,
    fft_length,
    hair_filters,
    lowpass,
    string_filters,
    wavenumber,
)

BETAS = (0.02, 0.037, 0.05, 0.0698, 0.1, 0.2)
P = ModelParams()
FS = P.numerics.fs
F_C = P.numerics.f_c


def _rigid(params=P):
    return dataclasses.replace(params, features=dataclasses.replace(params.features,
                                                                    body="rigid"))


@pytest.fixture(scope="module")
def designs():
    """string_filters for every beta, modal (default) and rigid bridge."""
    return {(beta, body): string_filters(P if body == "modal" else _rigid(), beta)
            for beta in BETAS for body in ("modal", "rigid")}


def _phase(filters, f):
    """Unwrapped phase of the product of the filters' DTFTs on an increasing grid f."""
    H = np.ones(f.size, complex)
    for r in filters:
        H *= r.response(f, FS)
    return np.unwrap(np.angle(H)), np.abs(H)


def _loop_modes(filters, n_max, f_guess):
    """Frequencies (phase = -2 pi n) and Q's of the modes of a closed loop of filters.

    Q from the loop gain g and group delay tau_g at the mode: the amplitude falls by g per
    circulation, sigma = -ln g / tau_g, Q = omega_n / (2 sigma).
    """

    def H(f):
        out = np.ones(np.size(f), complex)
        for r in filters:
            out *= r.response(np.atleast_1d(f), FS)
        return out

    f = np.linspace(0.0, f_guess * (n_max + 0.5), 64 * (n_max + 1))
    ph = np.unwrap(np.angle(H(f)))
    freqs, qs = [], []
    for n in range(1, n_max + 1):
        k = np.nonzero(ph <= -2 * np.pi * n)[0][0]
        lo, hi, ph_lo, h_lo = f[k - 1], f[k], ph[k - 1], H(f[k - 1])[0]
        for _ in range(45):  # bisection; phase continued from the bracket's lower end
            mid = 0.5 * (lo + hi)
            pm = ph_lo + np.angle(H(mid)[0] / h_lo)
            lo, hi = (mid, hi) if pm > -2 * np.pi * n else (lo, mid)
        fn = 0.5 * (lo + hi)
        d = 1e-3 * f_guess
        h3 = H(np.array([fn - d, fn, fn + d]))
        tau_g = -np.angle(h3[2] / h3[0]) / (2 * np.pi * 2 * d)
        sigma = -math.log(abs(h3[1])) / tau_g
        freqs.append(fn)
        qs.append(2 * np.pi * fn / (2 * sigma))
    return np.array(freqs), np.array(qs)


def test_fft_length_rule():
    assert fft_length(600.8) == 32768
    assert fft_length(2100.0) == 65536  # 16 x 2100 = 33600 > 32768
    assert fft_length(2048.0) == 32768
    # low-Q tail extension: hair transverse tip at 176.4 kHz (tau = 1792, Q = 20)
    assert fft_length(896.3, 20.0) == 32768 and fft_length(1792.5, 20.0) == 65536
    assert fft_length(600.8, 500.0) == 32768


@pytest.mark.parametrize("fs", [44100.0, 176400.0])
def test_designs_at_other_sample_rates_with_f_c_fixed(fs):
    """§16 item 26 setting: f_s and 2 f_s with f_c fixed in Hz; every design passes §4.3.2
    (the short-segment rule replaces the ones that do not) and no kernel reaches N/2."""
    feat = Features(dual_polarization=True, hair_longitudinal=True, body="modal_2d")
    p = dataclasses.replace(P, features=feat, numerics=dataclasses.replace(
        P.numerics, fs=fs, lowpass_cutoff_hz=min(F_C, 0.3 * fs / 2)))
    filters = dict(hair_filters(p))
    filters.update(hair_filters(dataclasses.replace(p, features=dataclasses.replace(
        feat, stick_modes=True))))
    for beta in (0.02, 0.1, 0.2):
        filters.update({f"{k}@{beta}": v for k, v in string_filters(p, beta).items()})
    for name, r in filters.items():
        d = r.diagnostics
        assert not d.rejected and d.E_nc <= config.E_NC_MAX and d.max_abs_R <= 1.0 + 1e-12, name
        if not d.short_segment:
            assert r.end < fft_length(d.tau_samples, d.Q) // 2 - 1, name
    if fs == 44100.0:  # longitudinal frog (7.7 samples) is short; the tip legs are its partner
        h = P.hair
        frog, out, back = (filters[f"hair_l_{k}"] for k in ("frog", "tip_out", "tip_back"))
        assert frog.diagnostics.short_segment and "N_min" in frog.diagnostics.reason
        tau_fr, tau_tip = 2 * h.bow_beta * h.L_h / h.c_L, 2 * (1 - h.bow_beta) * h.L_h / h.c_L
        legs = 2 * out.diagnostics.length_m / h.c_L
        assert legs + frog.offset / fs == pytest.approx(tau_fr + tau_tip, rel=1e-12)
        assert legs / out.diagnostics.Q == pytest.approx((tau_fr + tau_tip) / h.Q_L, rel=1e-12)
        assert "sqrt(H_LP)" in back.diagnostics.reason


def test_lowpass_shape():
    f = np.array([0.0, 0.6, 1.0, 1.4, 2.0]) * 1000.0
    assert lowpass(f, 1000.0) == pytest.approx([1.0, 1.0, 0.5, 0.0, 0.0])
    assert np.all(lowpass(f, None) == 1.0)


def test_stiff_wavenumber_gives_inharmonic_partials():
    s = P.string
    n = np.arange(1, 21)
    f_n = n * s.f0 * np.sqrt(1 + s.b * n ** 2)
    k = wavenumber(2 * np.pi * f_n, s.c0, (s.T, s.B, s.m_s))
    assert k * s.L == pytest.approx(n * np.pi, rel=1e-5)  # pinned-pinned: k L = n pi
    assert wavenumber(-3.0, s.c0, (s.T, s.B, s.m_s)) == -wavenumber(3.0, s.c0, (s.T, s.B, s.m_s))
    assert wavenumber(1e3, s.c0, (s.T, 0.0, s.m_s)) == pytest.approx(1e3 / s.c0, rel=1e-15)


@pytest.mark.parametrize("beta", BETAS)
def test_default_designs_pass_causality_and_passivity(designs, beta):
    """§16 item 26 on the designs: E_nc <= 1e-3, max|R| <= 1, no rejected design used."""
    for body in ("modal", "rigid"):
        for name, r in designs[(beta, body)].items():
            d = r.diagnostics
            assert d.name == name
            assert d.E_nc <= config.E_NC_MAX, (name, d)
            assert d.max_abs_R <= 1.0 + 1e-12, (name, d)
            assert not d.rejected
            assert r.offset >= 1 and d.offset == r.offset and d.length == r.kernel.size
            # passivity also holds between the design-grid bins (4x finer grid)
            H = np.abs(np.fft.rfft(r.taps(), 4 * fft_length(d.tau_samples)))
            assert H.max() <= 1.0 + 1e-5, name
            assert d.dc_gain == pytest.approx(r.kernel.sum())


def test_modal_bridge_side_is_rigid_with_opposite_sign(designs):
    for beta in BETAS:
        m, r = designs[(beta, "modal")]["string_bridge"], designs[(beta, "rigid")]["string_bridge"]
        assert m.offset == r.offset
        np.testing.assert_allclose(m.kernel, -r.kernel, rtol=0, atol=1e-15)
        assert m.diagnostics.dc_gain > 0 > r.diagnostics.dc_gain


def test_kernel_lengths_match_the_spec_figures(designs):
    """§4.3.2 step 2 [P]: finger ~1,100 taps, bridge 120-320, torsion finger ~600, bridge <= 210."""
    for beta in BETAS:
        d = designs[(beta, "modal")]
        assert 900 <= d["string_finger"].kernel.size <= 1200
        assert 110 <= d["string_bridge"].kernel.size <= 330
        assert 450 <= d["torsion_finger"].kernel.size <= 650
        assert d["torsion_bridge"].kernel.size <= 210
    # the prototype's E_nc of the bridge side at beta = 0.02 was 5.0-5.2e-4
    assert designs[(0.02, "modal")]["string_bridge"].diagnostics.E_nc == pytest.approx(5.2e-4,
                                                                                       rel=0.1)


@pytest.mark.parametrize("beta", BETAS)
def test_short_segment_rule_for_torsion_and_partner_identities(designs, beta):
    """§4.3.4: fires for the torsion bridge side at beta <= 0.070; total delay and loss kept."""
    s = P.string
    tb, tf = designs[(beta, "modal")]["torsion_bridge"], designs[(beta, "modal")]["torsion_finger"]
    assert tb.diagnostics.short_segment == (beta <= 0.070)
    assert not tf.diagnostics.short_segment
    assert not any(r.diagnostics.short_segment for k, r in designs[(beta, "modal")].items()
                   if k.startswith("string"))
    tau_j = 2 * beta * s.L / s.c_t
    tau_p = 2 * (1 - beta) * s.L / s.c_t
    if not tb.diagnostics.short_segment:
        assert tf.diagnostics.Q == s.Q_t and tf.diagnostics.length_m == (1 - beta) * s.L
        return
    D = tb.offset
    assert D == max(1, round(tau_j * FS)) and tb.kernel.tolist() == [-1.0]
    assert "N_min" in tb.diagnostics.reason or "passivity" in tb.diagnostics.reason
    tau_p2 = 2 * tf.diagnostics.length_m / s.c_t
    Q_p2 = tf.diagnostics.Q
    assert tau_p2 + D / FS == pytest.approx(tau_p + tau_j, rel=1e-12)  # total delay
    assert tau_p2 / Q_p2 == pytest.approx((tau_p + tau_j) / s.Q_t, rel=1e-12)  # total loss
    # the designed filters realise it: loop phase delay and |R_B R_F| at f_ref = 768 Hz.
    # (The group delay near DC is not a useful check at Q = 45: the truncated Lorentzian
    # tails of constant-Q damping shift it by ~0.5 sample.)
    f_ref = s.c_t / (2 * s.L)
    ph, _ = _phase([tb, tf], np.linspace(0, f_ref, 801))
    delay = -ph[-1] / (2 * np.pi * f_ref) * FS
    assert delay == pytest.approx((tau_p + tau_j) * FS, abs=0.05)
    if beta < 0.06:  # here rounding tau_j alone would have moved the delay by >= 0.2 sample
        assert abs(D - tau_j * FS) > 0.2
    loop_gain = abs(tb.response(f_ref, FS) * tf.response(f_ref, FS))
    assert loop_gain == pytest.approx(math.exp(-math.pi * f_ref * (tau_p + tau_j) / s.Q_t),
                                      rel=1e-9)


def test_short_segment_rule_is_a_debug_note(caplog):
    """The §4.3.4 rule goes to the module logger at debug level only (it fires in every run
    at beta <= 0.070): nothing at warning level or above."""
    with caplog.at_level("DEBUG", logger="bowsim_core.model.reflection"):
        string_filters(P, 0.05)
    notes = [r for r in caplog.records if r.name == "bowsim_core.model.reflection"]
    assert any("torsion_bridge" in r.message and "short-segment" in r.message for r in notes)
    assert {r.levelname for r in notes} == {"DEBUG"}


def test_short_segment_rule_prints_nothing_by_default():
    """Without a logging configuration (a script, a ROS node) the design notes print nothing
    on stdout or stderr (Python's last-resort handler shows warnings and above)."""
    code = ("from bowsim_core.model.params import ModelParams\n"
            "from bowsim_core.model.reflection import string_filters\n"
            "from bowsim_core.model.simulator import simulate\n"
            "f = string_filters(ModelParams(), 0.05)\n"
            "assert f['torsion_bridge'].diagnostics.short_segment\n"
            "simulate(ModelParams(), 0.01, v_b=0.05, F=0.5, beta=0.05)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr
    assert done.stdout == "" and done.stderr == ""


@pytest.mark.parametrize("tau_samples", [20.37, 33.5, 60.1, 120.81, 300.3, 580.4])
def test_fractional_delay_group_delay(tau_samples):
    """§4.3.3: any tau is represented without rounding; low-frequency group delay = tau to
    < 0.01 sample. Checked on a lossless, nondispersive segment, which isolates the delay:
    constant-Q damping (truncated Lorentzian tails) and the dropped dispersive precursor shift
    the low-frequency group delay by up to ~0.02 and ~0.2 sample on their own, and for
    tau < 20 the cut at n = 1 of the band-limited pulse does (0.02 sample at tau = 12)."""
    s = P.string
    r = design_segment(tau_samples * s.c0 / (2 * FS), s.c0, 1e12, -1.0, FS, F_C, s.f0)
    ph = np.unwrap(np.angle(-r.response(np.array([0.0, 50.0, 100.0]), FS)))
    tau_g = -(ph[2] - ph[1]) / (2 * np.pi * 50.0) * FS
    assert tau_g == pytest.approx(tau_samples, abs=0.01)


@pytest.mark.parametrize("beta", BETAS)
def test_string_loop_resonances_and_q(designs, beta):
    """R_B R_F (rigid ends) has modes at n f0 sqrt(1 + b n^2) within 0.1 % (n <= 20) and
    Q within ±10 % of 500 (±20 % at beta = 0.02) for n <= 10 (§16 items 1-2, frequency domain)."""
    s = P.string
    d = designs[(beta, "rigid")]
    freqs, qs = _loop_modes([d["string_bridge"], d["string_finger"]], 20, s.f0)
    n = np.arange(1, 21)
    target = n * s.f0 * np.sqrt(1 + s.b * n ** 2)
    assert np.max(np.abs(freqs / target - 1)) < 1e-3
    tol = 0.2 if beta < 0.05 else 0.1
    assert np.max(np.abs(qs[:10] / s.Q - 1)) <= tol, qs[:10]


@pytest.mark.parametrize("beta", [0.02, 0.05, 0.1, 0.2])
def test_torsion_loop_resonances_and_q(designs, beta):
    """§16 item 3 on the filters: f_n within 0.5 % of n c_t/(2L), Q_t = 45 ± 10 % (n <= 5)."""
    s = P.string
    d = designs[(beta, "modal")]
    freqs, qs = _loop_modes([d["torsion_bridge"], d["torsion_finger"]], 5, s.f_torsion)
    n = np.arange(1, 6)
    assert np.max(np.abs(freqs / (n * s.f_torsion) - 1)) < 5e-3
    assert np.max(np.abs(qs / s.Q_t - 1)) <= 0.1, qs


def test_hair_lines_rigid_and_with_stick_modes():
    """Hair fundamentals (§16 items 6-7 on the filters) and the one-way tip filters (§4.3.5)."""
    h = P.hair
    feat = Features(dual_polarization=True, hair_longitudinal=True, body="modal_2d")
    rigid = hair_filters(dataclasses.replace(P, features=feat))
    assert set(rigid) == {"hair_t_frog", "hair_t_tip", "hair_l_frog", "hair_l_tip"}
    for prefix, c, Q in (("hair_t", h.c_h, h.Q_t), ("hair_l", h.c_L, h.Q_L)):
        f1, q1 = _loop_modes([rigid[f"{prefix}_frog"], rigid[f"{prefix}_tip"]], 1, c / (2 * h.L_h))
        assert f1[0] == pytest.approx(c / (2 * h.L_h), rel=0.01)
        assert q1[0] == pytest.approx(Q, rel=0.1)
        for r in rigid.values():
            assert r.diagnostics.E_nc <= config.E_NC_MAX and r.diagnostics.max_abs_R <= 1.0
    assert rigid["hair_t_frog"].diagnostics.tau_samples == pytest.approx(403, abs=1)
    sm = hair_filters(dataclasses.replace(P, features=dataclasses.replace(feat, stick_modes=True)))
    assert set(sm) == {"hair_t_frog", "hair_t_tip_out", "hair_t_tip_back",
                       "hair_l_frog", "hair_l_tip_out", "hair_l_tip_back"}
    for prefix, c, Q in (("hair_t", h.c_h, h.Q_t), ("hair_l", h.c_L, h.Q_L)):
        out, back = sm[f"{prefix}_tip_out"], sm[f"{prefix}_tip_back"]
        tau1 = (1 - h.bow_beta) * h.L_h / c  # one-way delay
        f_ref = c / (2 * h.L_h)
        # phase delay at the line fundamental (at Q = 10-20 the near-DC group delay is moved
        # by the truncated Lorentzian tails of the damping, so it is not the check here)
        ph = np.unwrap(np.angle(out.response(np.linspace(0.0, f_ref, 401), FS)))
        assert -ph[-1] / (2 * np.pi * f_ref) * FS == pytest.approx(tau1 * FS, abs=0.05)
        g = abs(out.response(f_ref, FS) * back.response(f_ref, FS))
        assert g == pytest.approx(math.exp(-2 * math.pi * f_ref * 2 * tau1 / (2 * Q)), rel=1e-9)
        if prefix == "hair_l":  # the low-pass sits on the return leg only (H_LP(f_c) = 1/2;
            # on the transverse line the damping alone is 3e-5 at f_c, too small to resolve)
            ratio = abs(back.response(F_C, FS) / out.response(F_C, FS))
            assert ratio == pytest.approx(0.5, rel=0.02)
    no_hair = hair_filters(P)
    assert no_hair == {}


@pytest.mark.parametrize("distance", [0.05, 0.1, 0.3, 0.6])
def test_design_one_way_probe_delay(distance):
    """One-way propagation over d: phase delay d/c0 at f0 and 5 f0 (< 0.01 sample), one-way
    constant-Q gain at f_ref."""
    s = P.string
    r = design_one_way(distance, s.c0, s.Q, FS, F_C, s.f0, name="probe")
    assert r.diagnostics.E_nc <= config.E_NC_MAX and r.diagnostics.max_abs_R <= 1.0
    for f in (s.f0, 5 * s.f0):
        ph = np.unwrap(np.angle(r.response(np.linspace(0.0, f, 401), FS)))
        assert -ph[-1] / (2 * np.pi * f) * FS == pytest.approx(distance / s.c0 * FS, abs=0.01)
    assert abs(r.response(s.f0, FS)) == pytest.approx(
        math.exp(-math.pi * s.f0 * distance / s.c0 / s.Q), rel=1e-12)


def test_rejected_designs_are_flagged():
    """A torsion segment of 8.04 samples fails the passivity test (§3.3, §4.3.2 step 4)."""
    s = P.string
    r = design_segment(0.07 * s.L, s.c_t, s.Q_t, -1.0, FS, F_C, s.f_torsion)
    assert r.diagnostics.rejected and "passivity" in r.diagnostics.reason
    assert r.diagnostics.G > 1.0 and r.diagnostics.max_abs_R == pytest.approx(1.0)
    with pytest.raises(ValueError, match="both segments"):
        design_line(1e-3, 1e-3, s.c_t, s.Q_t, FS, F_C, s.f_torsion)


def test_invalid_inputs():
    with pytest.raises(ParameterError, match="beta"):
        string_filters(P, 0.5)
    with pytest.raises(ParameterError, match="beta"):
        string_filters(P, float("nan"))
    with pytest.raises(ValueError, match="offset"):
        ReflectionFilter(0, np.array([1.0]), string_filters(P, 0.1)["string_bridge"].diagnostics)


def test_designs_are_deterministic():
    a, b = string_filters(P, 0.0698), string_filters(P, 0.0698)
    for k in a:
        assert a[k].offset == b[k].offset and np.array_equal(a[k].kernel, b[k].kernel)
