"""Physics core II (spec §7-9): the full-model kernel against its per-sample reference, the
hair lines' fundamentals (§16 items 6-7), the seed's reference cases (items 20-21), the
structural invariances (items 23-25) and every feature toggle combination (§1.1)."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from bowsim_core.errors import ParameterError
from bowsim_core.io.data import load_body_table, load_stick_table
from bowsim_core.model import config
from bowsim_core.model.base import CONTROL_SMOOTHING_S, SignalBlock
from bowsim_core.model.fftconv import _arrival, _push, build_bank
from bowsim_core.model.params import Features, ModelParams
from bowsim_core.model.reflection import hair_filters
from bowsim_core.model.simulator import Simulator, simulate
from bowsim_core.model.states import SLIP_BACKWARD, STICK
from tests.conftest import bank_step_start
from tests.naive import kernel_full_naive

FS = 88200.0
FLOAT_FIELDS = [f.name for f in dataclasses.fields(SignalBlock)
                if f.name not in ("first_sample", "sample_rate", "state")]


def _params(body="modal_2d", probe=0.138, table=None, **feat):
    p = ModelParams()
    feat.setdefault("dual_polarization", body == "modal_2d")
    return dataclasses.replace(
        p, features=dataclasses.replace(p.features, body=body, **feat),
        numerics=dataclasses.replace(p.numerics, probe_position=probe),
        body=dataclasses.replace(p.body, table=table))


# ---------------------------------------------------------------------------------------------
# jitted kernel == naive reference, every new path
# ---------------------------------------------------------------------------------------------

NAIVE_CASES = {  # name: (params kwargs, beta, F, steps)
    "dual-modal_2d": (dict(body="modal_2d"), 0.1, 0.4, 900),
    "dual-rigid-probe_bridge_side": (dict(body="rigid", dual_polarization=True), 0.25, 0.3,
                                     700),
    "dual-modal_1d-no_torsion-probe_at_bow": (
        dict(body="modal_1d", dual_polarization=True, torsion=False, probe=0.069), 0.1, 0.4,
        700),
    "hair_l-modal_1d": (dict(body="modal_1d", hair_longitudinal=True), 0.05, 0.8, 900),
    "hair_l-stick-rigid-no_forward_slip": (
        dict(body="rigid", hair_longitudinal=True, stick_modes=True, forward_slip=False), 0.02,
        2.11, 700),
    "all-on": (dict(body="modal_2d", hair_longitudinal=True, stick_modes=True), 0.037, 0.544,
               1100),
    "dual-stick-modal_1d-no_stiffness": (
        dict(body="modal_1d", dual_polarization=True, stick_modes=True,
             bending_stiffness=False), 0.1, 0.4, 1100),
}


def _compare(params, beta, v_b, F, block_override=None, f_drive=None):
    sim = Simulator(params, beta, _block_override=block_override)
    blk = sim.step(v_b.size, v_b=v_b, F=F, f_drive=f_drive)
    ref = kernel_full_naive(params, beta, v_b, F, f_drive=f_drive,
                            smoothing_s=CONTROL_SMOOTHING_S)
    np.testing.assert_array_equal(blk.state, ref["state"])
    for name in FLOAT_FIELDS:
        got, want = getattr(blk, name), ref[name]
        scale = max(1.0, float(np.max(np.abs(want))))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * scale, err_msg=name)
    return blk, ref


@pytest.mark.parametrize("case", list(NAIVE_CASES))
def test_full_kernel_matches_naive(case):
    kw, beta, F, n = NAIVE_CASES[case]
    blk, ref = _compare(_params(**kw), beta, np.full(n, 0.05), np.full(n, F))
    assert np.any(blk.state == STICK) and np.any(blk.state == SLIP_BACKWARD)
    feat = _params(**kw).features
    if feat.dual_polarization and feat.body == "modal_2d":
        assert np.max(np.abs(blk.fluctuating_force)) > 1e-6  # the Y path is exercised
    if feat.hair_longitudinal:
        assert np.ptp(blk.effective_bow_velocity) > 0.01


@pytest.mark.parametrize("block", [0, 16])
def test_full_kernel_block_layouts_match_naive(block):
    """All-direct (0) and small forced FFT blocks: the long hair kernels both ways."""
    n = 1000
    _compare(_params("modal_2d", hair_longitudinal=True, stick_modes=True), 0.1,
             np.full(n, 0.05), np.full(n, 0.4), block_override=block)


# ---------------------------------------------------------------------------------------------
# hair lines, linear (§16 items 6-7): fundamentals from simulated impulse responses
# ---------------------------------------------------------------------------------------------


def _peak_fit(x, fs, lo_hz, hi_hz, n_fft):
    """Largest spectral peak of x in [lo_hz, hi_hz], fitted as one decaying pole over its
    half-power bins (1/X = p0 + p1 f, as tests/test_linear_string.py): returns (f_n, Q)."""
    X = np.fft.rfft(x, n_fft)
    f = np.arange(X.size) * fs / n_fft
    lo, hi = np.searchsorted(f, [lo_hz, hi_hz])
    k = lo + int(np.argmax(np.abs(X[lo:hi])))
    p2 = np.abs(X[k]) ** 2
    a, b = k, k
    while np.abs(X[a - 1]) ** 2 >= p2 / 2:
        a -= 1
    while np.abs(X[b + 1]) ** 2 >= p2 / 2:
        b += 1
    A = np.stack([np.ones(b + 1 - a), f[a:b + 1]], axis=1).astype(complex)
    p0, p1 = np.linalg.lstsq(A, 1.0 / X[a:b + 1], rcond=None)[0]
    f_n, sig = -(p0 / p1).real, -(p0 / p1).imag
    return f_n, f_n / (2.0 * sig)


def test_hair_longitudinal_fundamental():  # item 7
    """Bow lifted (F = 0): the kernel drives the hair with -f_drive at the contact, so V_bEff
    - v_b is the simulated impulse response of the free longitudinal ribbon (rigid ends)."""
    p = _params("modal_1d", dual_polarization=False, hair_longitudinal=True)
    n = 8820
    f_drive = np.zeros(n)
    f_drive[1] = 1.0
    blk = simulate(p, n / FS, v_b=0.05, F=0.0, beta=0.1, f_drive=f_drive).internal
    assert np.all(blk.effective_force == 0.0)
    u = blk.effective_bow_velocity - blk.nominal_bow_velocity
    target = p.hair.c_L / (2 * p.hair.L_h)  # 1769 Hz
    f_n, Q = _peak_fit(u, FS, 0.5 * target, 1.5 * target, 1 << 18)
    assert abs(f_n / target - 1.0) < 0.01, f_n
    assert abs(Q / p.hair.Q_L - 1.0) < 0.1, Q


def _line_impulse(frog, tip, Z, n):
    """Simulated impulse response of a free hair line: its two filters in the production
    convolver bank, closed by a transparent contact driven by a unit force impulse
    (departures c_out = c_in(other side) + F/(2Z)); returns the contact velocity."""
    bank = build_bank([(0, frog.offset, frog.kernel), (1, tip.offset, tip.kernel)], 2)
    v = np.zeros(n)
    args = (bank.ci, bank.head, bank.outbuf, bank.hsum, bank.hist, bank.nh)
    for k in range(n):
        bank_step_start(bank, k)
        c_fr, c_tip = _arrival(*args, 0, k), _arrival(*args, 1, k)
        g = (1.0 if k == 1 else 0.0) / (2 * Z)
        _push(bank.hist, bank.nh, 0, k, c_tip + g)  # toward the frog
        _push(bank.hist, bank.nh, 1, k, c_fr + g)  # toward the tip
        v[k] = c_fr + c_tip + g
    return v


def test_hair_transverse_fundamental():  # item 6
    p = _params("modal_2d")
    fl = Simulator(p, 0.1)._model.filters  # the filters the simulator runs
    v = _line_impulse(fl["hair_t_frog"], fl["hair_t_tip"], p.hair.Z_bt0, 44100)
    target = p.hair.c_h / (2 * p.hair.L_h)  # 67.9 Hz
    f_n, Q = _peak_fit(v, FS, 0.5 * target, 1.5 * target, 1 << 20)
    assert abs(f_n / target - 1.0) < 0.01, f_n
    assert abs(Q / p.hair.Q_t - 1.0) < 0.1, Q


@pytest.mark.parametrize("prefix,n", [("hair_t", 44100), ("hair_l", 8820)])
def test_hair_energy_window_keeps_the_loop_modes(prefix, n):
    """§4.3.2 step 2: the shorter (energy-window) hair kernels the simulator uses keep the
    frequencies and Q's of the line's first modes of the 1e-5 peak design (modes 1, 2, 4, 5:
    at bow_beta = 0.31 the contact sits near a node of mode 3, |sin(3 pi 0.31)| = 0.22)."""
    p = _params("modal_2d", hair_longitudinal=True)
    full = hair_filters(p)
    short = hair_filters(p, config.HAIR_ENERGY_WINDOW)
    names = (f"{prefix}_frog", f"{prefix}_tip")
    assert sum(full[k].kernel.size for k in names) > 3 * sum(short[k].kernel.size
                                                              for k in names)
    c = p.hair.c_h if prefix == "hair_t" else p.hair.c_L
    f1 = c / (2 * p.hair.L_h)
    v_full = _line_impulse(*(full[k] for k in names), 1.0, n)
    v_short = _line_impulse(*(short[k] for k in names), 1.0, n)
    for m in (1, 2, 4, 5):
        fa, qa = _peak_fit(v_full, FS, (m - 0.2) * f1, (m + 0.2) * f1, 1 << 20)
        fb, qb = _peak_fit(v_short, FS, (m - 0.2) * f1, (m + 0.2) * f1, 1 << 20)
        assert abs(fb / fa - 1) < 1e-3 and abs(qb / qa - 1) < 0.02, (m, fa, fb, qa, qb)


# ---------------------------------------------------------------------------------------------
# the seed's reference cases (§16 items 20-21)
# ---------------------------------------------------------------------------------------------


def test_dual_polarisation_reference_case():  # item 20
    p = _params("modal_2d")
    blk = simulate(p, 0.6, v_b=0.05, F=0.544, beta=0.037).internal
    last = slice(-int(0.3 * FS), None)
    amp = 0.5 * np.ptp(blk.fluctuating_force[last])
    assert 0.002 * 0.544 <= amp <= 0.2 * 0.544, amp
    np.testing.assert_array_equal(blk.effective_force,
                                  np.maximum(0.0, blk.nominal_force + blk.fluctuating_force))
    assert np.ptp(blk.match_velocity[last]) > 0 and np.ptp(blk.bridge_force_y[last]) > 0


def test_longitudinal_hair_reference_case():  # item 21
    p = _params("modal_1d", dual_polarization=False, hair_longitudinal=True)
    blk = simulate(p, 1.0, v_b=0.05, F=2.11, beta=0.02).internal
    v = blk.effective_bow_velocity[-int(0.5 * FS):]
    assert -0.30 <= v.min() <= -0.05, v.min()
    assert 0.15 <= v.max() <= 0.40, v.max()
    spec = np.abs(np.fft.rfft((v - v.mean()) * np.hanning(v.size)))
    f = np.fft.rfftfreq(v.size, 1 / FS)
    band = (f >= 1600) & (f <= 2000)
    above = (f >= 1000) & (f <= 6000)  # the strongest component above 1 kHz is the hair's
    assert band[np.flatnonzero(above)[np.argmax(spec[above])]], \
        f[above][np.argmax(spec[above])]


# ---------------------------------------------------------------------------------------------
# structural invariances (§16 items 23-25)
# ---------------------------------------------------------------------------------------------


def _table_with(tmp_path, theta):
    """The default body table with its angles replaced by theta(theta_deg)."""
    tab = load_body_table()
    rows = [f"{k},{nm},{float(f)!r},{float(q)!r},{float(m)!r},{float(theta(t))!r}"
            for k, nm, f, q, m, t in
            zip(tab.index, tab.names, tab.f_hz, tab.Q, tab.m_kg, tab.theta_deg, strict=True)]
    path = tmp_path / "body.csv"
    path.write_text("k,name,f_hz,Q,m_kg,theta_deg\n" + "\n".join(rows) + "\n")
    return str(path)


def _assert_close(a, b, rel, skip=()):
    for name in FLOAT_FIELDS:
        if name in skip:
            continue
        x, y = getattr(a, name), getattr(b, name)
        scale = max(float(np.max(np.abs(y))), 1e-300)
        assert np.max(np.abs(x - y)) <= rel * scale, name
    np.testing.assert_array_equal(a.state, b.state)


def test_zero_angles_dual_equals_modal_1d(tmp_path):  # item 23
    table = _table_with(tmp_path, lambda t: 0.0)
    two = simulate(_params("modal_2d", table=table), 0.3, v_b=0.05, F=0.5, beta=0.08).internal
    one = simulate(_params("modal_1d", table=table), 0.3, v_b=0.05, F=0.5, beta=0.08).internal
    assert np.all(two.fluctuating_force == 0.0)
    y = ("probe_displacement_y", "probe_velocity_y", "bridge_force_y", "bridge_velocity_y",
         "fluctuating_force", "match_velocity")
    _assert_close(two, one, 1e-9, skip=y)
    assert np.ptp(one.bridge_force_x) > 0.1


def test_angles_plus_180_change_nothing(tmp_path):  # item 24, all toggles on, full run
    kw = dict(hair_longitudinal=True, stick_modes=True)
    base = simulate(_params("modal_2d", table=_table_with(tmp_path, lambda t: t), **kw), 1.0,
                    v_b=0.05, F=0.544, beta=0.037).internal
    flip = simulate(_params("modal_2d", table=_table_with(tmp_path, lambda t: t + 180.0),
                            **kw), 1.0, v_b=0.05, F=0.544, beta=0.037).internal
    _assert_close(flip, base, 1e-9)
    assert np.ptp(base.fluctuating_force) > 1e-3


@pytest.mark.parametrize("hair_l", [False, True])
def test_dual_rigid_has_no_fluctuating_force(hair_l):  # item 25
    blk = simulate(_params("rigid", dual_polarization=True, hair_longitudinal=hair_l), 0.3,
                   v_b=0.05, F=0.5, beta=0.08).internal
    assert np.all(blk.fluctuating_force == 0.0) and np.all(blk.match_velocity == 0.0)
    assert np.all(blk.effective_force == blk.nominal_force)
    assert np.ptp(blk.bridge_force_x) > 0.1


# ---------------------------------------------------------------------------------------------
# feature toggles (§1.1): every combination runs or is refused with a clear error
# ---------------------------------------------------------------------------------------------

TOGGLES = dict(body=("rigid", "modal_1d", "modal_2d"), dual_polarization=(False, True),
               hair_transverse=(None, False, True), hair_longitudinal=(False, True),
               stick_modes=(False, True), torsion=(False, True),
               bending_stiffness=(False, True), forward_slip=(False, True))


def _expected_error(c):
    if c["hair_transverse"] is not None and c["hair_transverse"] != c["dual_polarization"]:
        return "features.hair_transverse"
    if c["body"] == "modal_2d" and not c["dual_polarization"]:
        return "features.body"
    if c["stick_modes"] and not (c["dual_polarization"] or c["hair_longitudinal"]):
        return "features.stick_modes"
    return None


def _cached(monkeypatch):
    """Design each distinct set of filters once (they depend on a few toggles only)."""
    import bowsim_core.model.full as full
    import bowsim_core.model.simulator as simulator

    cache = {}

    def wrap(fn, key):
        def designed(params, *args):
            k = (fn.__name__, key(params.features), args)
            if k not in cache:
                cache[k] = fn(params, *args)
            return cache[k]
        return designed

    string = wrap(full.string_filters,
                  lambda f: (f.body == "rigid", f.torsion, f.bending_stiffness))
    monkeypatch.setattr(full, "string_filters", string)
    monkeypatch.setattr(simulator, "string_filters", string)
    monkeypatch.setattr(full, "hair_filters", wrap(
        full.hair_filters, lambda f: (f.hair_transverse_on, f.hair_longitudinal,
                                        f.stick_modes)))


def test_every_toggle_combination_runs_or_is_refused(monkeypatch):
    _cached(monkeypatch)
    ran = refused = 0
    base = ModelParams()
    for values in itertools.product(*TOGGLES.values()):
        c = dict(zip(TOGGLES, values, strict=True))
        want = _expected_error(c)
        if want is not None:
            with pytest.raises(ParameterError) as exc:
                Features(**c)
            assert exc.value.field == want and want in str(exc.value), c
            refused += 1
            continue
        feat = Features(**c)
        if c["hair_transverse"] is not None:
            assert feat.hair_transverse_on == c["dual_polarization"]
            continue  # the same model as hair_transverse = None, which runs below
        blk = Simulator(dataclasses.replace(base, features=feat), 0.1).step(400, v_b=0.05, F=0.4)
        assert all(np.all(np.isfinite(getattr(blk, nm))) for nm in FLOAT_FIELDS), c
        assert (np.ptp(blk.effective_bow_velocity) > 0) == c["hair_longitudinal"], c
        if not c["dual_polarization"]:
            assert not np.any(blk.fluctuating_force) and not np.any(blk.bridge_force_y), c
        ran += 1
    assert ran == 18 * 2 ** 3 and refused > 0  # 18 body/dual/hair/stick choices x 8


# ---------------------------------------------------------------------------------------------
# bowsim seed-case (the documented commands of the two reference cases)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case,keys", [
    ("dual", ("F_fluc_percent_of_F_nom", "Y_over_X_velocity_amplitude")),
    ("hair", ("V_bEff_min_m_s", "V_bEff_max_m_s", "dominant_above_1kHz_hz")),
])
def test_seed_case_command_prints_its_figures(case, keys, capsys, tmp_path):
    from bowsim_core.cli import main

    png = tmp_path / "case.png"
    assert main(["seed-case", case, "--duration", "0.2", "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    for key in keys + ("seed", "regime"):
        assert key in text, key
    assert png.stat().st_size > 1000


def test_seed_case_rejects_a_bad_duration(capsys):
    from bowsim_core.cli import main

    assert main(["seed-case", "dual", "--duration", "nan"]) == 2
    assert capsys.readouterr().err == ("bowsim seed-case: error: --duration = nan is outside "
                                       "the allowed range [0.05, inf) s\n")


@pytest.mark.parametrize("Q", [10.0, 30.0])
def test_stick_mode_q_is_selectable(Q):
    """§9.2: StickParams.Q (10 in play, 30 free) sets every stick mode's pole radius."""
    p = _params("modal_2d", hair_longitudinal=True, stick_modes=True)
    p = dataclasses.replace(p, stick=dataclasses.replace(p.stick, Q=Q))
    sim = Simulator(p, 0.1)
    tip = sim._model.stick
    w = 2 * np.pi * np.asarray(load_stick_table().f_hz)
    np.testing.assert_allclose(np.abs(tip.E), np.exp(-w / (2 * Q) / FS), rtol=1e-12)
    blk = sim.step(2000, v_b=0.05, F=0.4)
    other = dataclasses.replace(p, stick=dataclasses.replace(p.stick, Q=40.0 - Q))
    assert not np.array_equal(blk.effective_bow_velocity,
                              Simulator(other, 0.1).step(2000, v_b=0.05, F=0.4)
                              .effective_bow_velocity)
