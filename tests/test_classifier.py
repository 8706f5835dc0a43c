"""Regime classifier (spec §14) on synthetic canonical waveforms, streaming windows and gaps.

The synthetic signals are idealised stick-slip waveforms: the bridge force falls linearly
during stick and jumps back during each slip (the Helmholtz sawtooth for one slip of duty β
per period, Euphonics §9.3.1), with the contact state marking the slips.
"""

from __future__ import annotations

import numpy as np
import pytest

from bowsim_core.analysis.classifier import (
    Label,
    StreamingClassifier,
    _autocorrelation,
    _period,
    _window_stats,
    classify_run,
    classify_window,
)
from bowsim_core.errors import ParameterError
from bowsim_core.model.states import FREE, REGIME_CODE, SLIP_BACKWARD, STICK

FS = 88200.0
F0 = 146.8
N0 = FS / F0
FC = 0.3 * FS / 2
VB = 0.05
Z0 = 0.55


def stick_slip(n: int, period: float, slips, beta: float, amp: float = 1.0, phase0=0.37):
    """Periodic stick-slip signal.

    ``slips`` is a list of (onset phase, duration as a fraction of ``period``, relative jump).
    Returns (bridge_force_x, state); the force amplitude is ``amp`` x the Helmholtz jump
    2 Z0 v_b / β.
    """
    ph = np.mod(np.arange(n) / period + phase0, 1.0)
    state = np.full(n, STICK, dtype=np.uint8)
    force = np.zeros(n)
    total = sum(j for _, _, j in slips)
    for onset, width, jump in slips:
        u = np.mod(ph - onset, 1.0)
        inside = u < width
        state[inside] = SLIP_BACKWARD
        force += jump * np.where(inside, u / width, 1.0)
    force -= total * ph
    return amp * 2 * Z0 * VB / beta * force, state


def classify(force, state, beta, **kw):
    return classify_window(force, state, FS, F0, beta, VB, FC, Z0=Z0, **kw)


W = int(0.4 * FS)


@pytest.mark.parametrize("beta", [0.02, 0.05, 0.1, 0.2])
def test_ideal_helmholtz(beta):
    F, s = stick_slip(W, N0, [(0.0, beta, 1.0)], beta)
    lab = classify(F, s, beta)
    assert lab.regime == "helmholtz" and lab.code == REGIME_CODE["helmholtz"]
    assert abs(lab.q - 1.0) < 1e-3
    assert abs(lab.k - 1.0) < 0.02
    assert abs(lab.d - beta) < 2 / N0
    assert lab.rho > 0.99
    assert lab.m == 0
    assert lab.confidence > 0.7


def test_helmholtz_confidence_falls_near_the_duty_bound():
    beta = 0.1
    F, s = stick_slip(W, N0, [(0.0, 0.52 * beta, 1.0)], beta)
    lab = classify(F, s, beta)
    assert lab.regime == "helmholtz"
    assert lab.confidence < 0.1


def test_double_slip():
    beta = 0.1
    F, s = stick_slip(W, N0, [(0.0, beta, 1.0), (0.5, beta / 2, 0.4)], beta)
    lab = classify(F, s, beta)
    assert lab.regime == "multiple_slip"
    assert abs(lab.q - 1) < 1e-3 and abs(lab.k - 2) < 0.05


def test_long_slip_is_multiple_slip():
    beta = 0.05
    F, s = stick_slip(W, N0, [(0.0, 3 * beta, 1.0)], beta)
    assert classify(F, s, beta).regime == "multiple_slip"


def test_short_single_slip_is_raman_higher():
    beta = 0.1
    F, s = stick_slip(W, N0, [(0.0, 0.3 * beta, 1.0)], beta)
    lab = classify(F, s, beta)
    assert (lab.regime, lab.m) == ("raman_higher", 1)


@pytest.mark.parametrize("ratio", [1.5, 2.0])
def test_alf(ratio):
    beta = 0.05
    F, s = stick_slip(W, ratio * N0, [(0.0, beta, 1.0)], beta)
    lab = classify(F, s, beta)
    assert lab.regime == "alf"
    assert abs(lab.q - ratio) < 2e-3
    assert abs(lab.k - 1) < 0.05


def test_period_doubled_helmholtz_is_multiple_slip():
    beta = 0.05
    F, s = stick_slip(W, 2 * N0, [(0.0, beta / 2, 1.0), (0.5, beta / 2 * 0.7, 0.3)], beta)
    lab = classify(F, s, beta)
    assert lab.regime == "multiple_slip"
    assert abs(lab.q - 2) < 2e-3 and abs(lab.k - 2) < 0.05


@pytest.mark.parametrize("m", [2, 3])
def test_raman_orders(m):
    beta = 0.05
    F, s = stick_slip(W, N0 / m, [(0.0, beta, 1.0)], beta)
    lab = classify(F, s, beta)
    assert (lab.regime, lab.m) == ("raman_higher", m)
    assert abs(lab.q - 1 / m) < 1e-3


def test_aperiodic_noise():
    rng = np.random.default_rng(5)
    beta = 0.1
    F = rng.normal(0.0, 2 * Z0 * VB / beta, W)
    s = np.where(rng.random(W) < 0.2, SLIP_BACKWARD, STICK).astype(np.uint8)
    lab = classify(F, s, beta)
    assert lab.regime == "aperiodic"
    assert lab.q == 0.0 and lab.rho < 0.8
    assert lab.confidence > 0.5


def test_stuck_decayed_continuous_slip():
    beta = 0.1
    F, s = stick_slip(W, N0, [(0.0, beta, 1.0)], beta)
    stuck = classify(F, np.zeros(W, np.uint8), beta)
    assert (stuck.regime, stuck.d, stuck.confidence) == ("stuck", 0.0, 1.0)
    decayed = classify(0.01 * F, s, beta)
    assert decayed.regime == "decayed" and decayed.confidence > 0.5
    # the threshold is 5 % of the Helmholtz RMS: 6 % is no longer decayed
    assert classify(0.06 * F, s, beta).regime == "helmholtz"
    cont = classify(F, np.full(W, SLIP_BACKWARD, np.uint8), beta)
    assert cont.regime == "continuous_slip" and cont.d == 1.0
    # bow lifted (F_eff = 0 throughout): the string decays freely, it is not slipping
    lifted = classify(F, np.full(W, FREE, np.uint8), beta)
    assert lifted.regime == "decayed" and lifted.d == 1.0 and lifted.confidence == 1.0


def test_free_thresholds_come_first():
    """§14 step 0: F_nom < 1 mN or |v_b| < 1 mm/s at every sample is ``free``, before the
    other rules; the confidence is how far below its threshold the control stayed."""
    beta = 0.1
    F, s = stick_slip(W, N0, [(0.0, beta, 1.0)], beta)  # Helmholtz motion
    assert classify(F, s, beta, F_nom=1.1e-3).regime == "helmholtz"
    lifted = classify(F, s, beta, F_nom=0.9e-3)
    assert (lifted.regime, lifted.code) == ("free", REGIME_CODE["free"])
    assert lifted.confidence == pytest.approx(0.1)
    assert classify_window(F, s, FS, F0, beta, -1.1e-3, FC, Z0=Z0).regime == "helmholtz"
    stopped = classify_window(F, s, FS, F0, beta, -0.9e-3, FC, Z0=Z0, F_nom=0.5)
    assert stopped.regime == "free" and stopped.confidence == pytest.approx(0.1)
    # at every sample: one sample of the note left in the window keeps the §14 rules
    F_nom = np.zeros(W)
    F_nom[-1] = 0.5
    assert classify(F, s, beta, F_nom=F_nom).regime == "helmholtz"
    v_b = np.full(W, 1e-4)
    v_b[0] = VB
    assert classify_window(F, s, FS, F0, beta, v_b, FC, Z0=Z0).regime == "helmholtz"
    # before step 1: no slip, or a free contact, with the bow lifted is free
    for state in (np.zeros(W, np.uint8), np.full(W, FREE, np.uint8)):
        assert classify(F, state, beta, F_nom=0.0).regime == "free"


def naive_slip_episodes(state):
    runs = []  # [start, end) of maximal non-stick runs
    for i, st in enumerate(state):
        if st != STICK:
            if runs and runs[-1][1] == i:
                runs[-1][1] = i + 1
            else:
                runs.append([i, i + 1])
    merged = []
    for r in runs:
        if merged and r[0] - merged[-1][1] < 2:
            merged[-1][1] = r[1]
        else:
            merged.append(list(r))
    return sum(1 for a, b in merged if b - a >= 2)


@pytest.mark.parametrize("seed", range(5))
def test_window_stats_match_naive(seed):
    rng = np.random.default_rng(seed)
    p = [0.1, 0.4, 0.7, 0.5, 0.95][seed]
    s = np.where(rng.random(3000) < p, rng.choice([SLIP_BACKWARD, FREE], 3000), STICK)
    s = s.astype(np.uint8)
    F = rng.normal(0.3, 1.0, 3000)
    starts = np.array([0, 1, 700, 1999])
    nonstick, free, mean, energy, n_slip = _window_stats(F, s, starts, 1001)
    for w, a in enumerate(starts):
        win, sw = F[a:a + 1001], s[a:a + 1001]
        assert n_slip[w] == naive_slip_episodes(sw)
        assert nonstick[w] == np.count_nonzero(sw != STICK)
        assert free[w] == np.count_nonzero(sw == FREE)
        assert mean[w] == pytest.approx(win.mean(), rel=1e-14, abs=1e-15)
        assert energy[w] == pytest.approx(((win - win.mean())**2).sum(), rel=1e-12)


def test_autocorrelation_matches_direct_sum():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(3, 1500))
    x[2] = 0.0  # no energy: r = 0, not NaN
    r = _autocorrelation(x, 700)
    assert r.shape == (3, 701) and not r[2].any()
    for row in range(2):
        for tau in (0, 1, 90, 333, 700):
            a, b = x[row, : x.shape[1] - tau], x[row, tau:]
            assert r[row, tau] == pytest.approx(a @ b / np.sqrt((a @ a) * (b @ b)), abs=1e-12)
    # one row alone gives the same numbers as in a batch, bit for bit
    assert np.array_equal(_autocorrelation(x[1], 700)[0], r[1])


def naive_period(r, lag_lo, lag_hi):
    """§14 step 3 written out: the smallest-lag peak within RHO_DROP of the best (>= 0.8)."""
    peaks = [i for i in range(max(lag_lo, 1), min(lag_hi, r.size - 2) + 1)
             if r[i] > r[i - 1] and r[i] >= r[i + 1]]
    if not peaks:
        return 0.0, 0.0, 0.8, 0.0
    r_max = max(r[i] for i in peaks)
    thr = max(0.8, r_max - 0.05)
    ok = [i for i in peaks if r[i] >= thr]
    if not ok:
        return 0.0, r_max, thr, r_max
    p = ok[0]
    a, b, c = r[p - 1], r[p], r[p + 1]
    delta = 0.5 * (a - c) / (a - 2 * b + c) if a - 2 * b + c < 0 else 0.0
    return p + delta, min(1.0, b - 0.25 * (a - c) * delta), thr, r_max


@pytest.mark.parametrize("case", ["periodic", "octave", "weak", "flat"])
def test_period_matches_naive(case):
    lag = np.arange(1400.0)
    r = {"periodic": np.cos(2 * np.pi * lag / 300.37),
         "octave": 0.5 * np.cos(2 * np.pi * lag / 150.2) + 0.5 * np.cos(2 * np.pi * lag / 300.4),
         "weak": 0.6 * np.cos(2 * np.pi * lag / 300.0),
         "flat": np.zeros(1400)}[case]
    got = _period(r, 45, 1351)
    assert got == naive_period(r, 45, 1351)
    if case == "periodic":
        assert got[0] == pytest.approx(300.37, abs=0.05)
    if case in ("weak", "flat"):
        assert got[0] == 0.0


def test_classify_run_uses_last_fraction_and_halves():
    beta = 0.1
    n = int(FS)  # 1 s run
    F, s = stick_slip(n, N0, [(0.0, beta, 1.0)], beta)
    F[: n // 2] *= 0.0  # a first half that would be "stuck"/decayed is outside the window
    s[: n // 2] = STICK
    lab = classify_run(F, s, FS, F0, beta, VB, FC, Z0=Z0, first_sample=100)
    assert lab.regime == "helmholtz"
    assert (lab.window_start, lab.window_end) == (100 + n - int(0.4 * n), 100 + n)
    # non-stationary window: Helmholtz, then one short slip per period (raman_higher)
    F2, s2 = stick_slip(n, N0, [(0.0, 0.4 * beta, 1.0)], beta)
    half = n - int(0.2 * n)
    F[half:], s[half:] = F2[half:], s2[half:]
    assert classify_run(F, s, FS, F0, beta, VB, FC, Z0=Z0).regime == "helmholtz"
    lab = classify_run(F, s, FS, F0, beta, VB, FC, Z0=Z0, check_halves=True)
    assert lab.regime == "aperiodic" and lab.code == REGIME_CODE["aperiodic"]
    assert 0.0 <= lab.confidence <= 1.0


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"beta": 0.7}, "beta"),
        ({"beta": float("nan")}, "beta"),
        ({"v_b": float("inf")}, "v_b"),
        ({"fs": -1.0}, "fs"),
        ({"f_c": 0.0}, "f_c"),
    ],
)
def test_bad_scalars(kw, field):
    F, s = stick_slip(W, N0, [(0.0, 0.1, 1.0)], 0.1)
    args = {"fs": FS, "f0": F0, "beta": 0.1, "v_b": VB, "f_c": FC} | kw
    with pytest.raises(ParameterError, match=field):
        classify_window(F, s, **args)


def test_bad_arrays():
    F, s = stick_slip(W, N0, [(0.0, 0.1, 1.0)], 0.1)
    F[17] = np.nan
    with pytest.raises(ParameterError, match=r"bridge_force_x\[17\] = nan"):
        classify(F, s, 0.1)
    with pytest.raises(ParameterError, match="state"):
        classify(F[:100], s, 0.1)
    with pytest.raises(ParameterError, match="state"):
        classify(np.zeros(W), np.full(W, 7), 0.1)
    with pytest.raises(ParameterError, match="window length"):
        classify(np.zeros(2000), np.zeros(2000, np.uint8), 0.1)
    F[17] = 0.0  # the controls: each message names the argument, its value and what is allowed
    with pytest.raises(ParameterError, match=r"^F_nom = nan is outside the allowed range "
                                             r"finite values \(N\)$"):
        classify(F, s, 0.1, F_nom=float("nan"))
    F_nom = np.zeros(W)
    F_nom[5] = -np.inf
    with pytest.raises(ParameterError, match=r"^F_nom\[5\] = -inf"):
        classify_run(F, s, FS, F0, 0.1, VB, FC, F_nom=F_nom)
    with pytest.raises(ParameterError, match=rf"^v_b has shape \(3,\); .* shape \({W},\)"):
        classify_window(F, s, FS, F0, 0.1, np.ones(3), FC)
    with pytest.raises(ParameterError, match="window_s"):
        StreamingClassifier(FS, F0, FC, window_s=0.02)


def blocks(F, s, size, start=0):
    for a in range(0, F.size, size):
        yield start + a, F[a : a + size], s[a : a + size]


def test_streaming_windows_equal_classify_window():
    beta = 0.07
    n = int(0.5 * FS)
    F, s = stick_slip(n, N0, [(0.0, beta, 1.0)], beta)
    sc = StreamingClassifier(FS, F0, FC, window_s=0.1, hop_s=0.01, Z0=Z0)
    labels = []
    for first, f, st in blocks(F, s, 882, start=1000):
        labels += sc.push(first, f, st, beta, VB)
    win, hop = 8820, 882
    assert len(labels) == (n - win) // hop + 1
    for i, lab in enumerate(labels):
        assert isinstance(lab, Label)
        assert (lab.window_start, lab.window_end) == (1000 + i * hop, 1000 + i * hop + win)
        a = lab.window_start - 1000
        assert lab == classify(F[a : a + win], s[a : a + win], beta, window_start=1000 + a)
        assert lab.regime == "helmholtz"
    # the labels do not depend on how the stream is cut into blocks
    sc2 = StreamingClassifier(FS, F0, FC, Z0=Z0)
    labels2, a = [], 0
    for size in [1, 5000, 37, 20000, 1234] * 10:
        if a >= n:
            break
        labels2 += sc2.push(1000 + a, F[a : a + size], s[a : a + size],
                            np.full(min(size, n - a), beta), VB)
        a += size
    assert labels2 == labels


def test_streaming_gap_and_restart():
    beta = 0.1
    n = int(0.4 * FS)
    F, s = stick_slip(n, N0, [(0.0, beta, 1.0)], beta)
    sc = StreamingClassifier(FS, F0, FC, Z0=Z0)
    labels = []
    missing = (11 * 882, 13 * 882)  # two blocks lost
    for first, f, st in blocks(F, s, 882):
        if missing[0] <= first < missing[1]:
            continue
        labels += sc.push(first, f, st, beta, VB)
    gaps = [lab for lab in labels if lab.regime == "unknown"]
    assert len(gaps) == 1 and sc.gaps == [missing]
    assert (gaps[0].window_start, gaps[0].window_end) == missing
    assert gaps[0].confidence == 0.0 and gaps[0].code == REGIME_CODE["unknown"]
    after = labels[labels.index(gaps[0]) + 1 :]
    assert after and after[0].window_start == missing[1]
    for lab in labels:
        if lab.regime != "unknown":  # no window spans the missing samples
            assert lab.window_end <= missing[0] or lab.window_start >= missing[1]
            assert lab.regime == "helmholtz"
    # a restart (first_sample goes back) is reported too and starts a fresh stretch
    out = sc.push(0, F[:882], s[:882], beta, VB)
    assert [lab.regime for lab in out] == ["unknown"] and sc.gaps[-1] == (n, 0)


def test_streaming_regime_change_and_bad_controls():
    beta = 0.1
    n = int(0.3 * FS)
    F, s = stick_slip(n, N0, [(0.0, beta, 1.0)], beta)
    s[n // 2 :] = STICK
    sc = StreamingClassifier(FS, F0, FC, Z0=Z0)
    labels = sc.push(0, F, s, beta, VB)
    assert labels[0].regime == "helmholtz" and labels[-1].regime == "stuck"
    with pytest.raises(ParameterError, match=r"beta\[3\]"):
        sc.push(n, F[:10], s[:10], np.array([0.1, 0.1, 0.1, 0.6] + [0.1] * 6), VB)


def test_simulated_runs():
    """Real runs (rigid body, 0.5 s): Helmholtz at 0.4 F_max,hyp (spec §16 items 8-14 set-up)
    and not Helmholtz far above F_max; the streaming front end labels the steady part of the
    same run Helmholtz too."""
    from bowsim_core.analysis.schelleng_bounds import f_max_hyperbolic
    from bowsim_core.model.params import ModelParams
    from bowsim_core.model.simulator import simulate

    p = ModelParams.from_dict({"features": {"body": "rigid"}})
    beta = 0.1
    fr = p.friction
    F = 0.4 * f_max_hyperbolic(beta, p.string.Z_eff, VB, fr.mu_s - fr.mu_d, fr.v0)
    blk = simulate(p, 0.5, v_b=VB, F=F, beta=beta).internal
    fs, f0, f_c = blk.sample_rate, p.string.f0, p.numerics.f_c
    lab = classify_run(blk.bridge_force_x, blk.state, fs, f0, beta, VB, f_c, Z0=p.string.Z0)
    assert lab.regime == "helmholtz"
    assert abs(lab.q - 1) < 0.01 and abs(lab.k - 1) < 0.05 and 0.8 * beta <= lab.d <= 1.5 * beta
    sc = StreamingClassifier(fs, f0, f_c, Z0=p.string.Z0)
    labels = []
    for a in range(0, blk.bridge_force_x.size, 882):
        labels += sc.push(a, blk.bridge_force_x[a : a + 882], blk.state[a : a + 882],
                          blk.beta[a : a + 882], blk.nominal_bow_velocity[a : a + 882])
    steady = [lab for lab in labels if lab.window_start >= int(0.2 * fs)]
    assert steady and all(lab.regime == "helmholtz" for lab in steady)
    high = simulate(p, 0.5, v_b=VB, F=2.5, beta=beta).internal
    lab = classify_run(high.bridge_force_x, high.state, fs, f0, beta, VB, f_c, Z0=p.string.Z0)
    assert lab.regime != "helmholtz"


# --- the end of a note (§14 step 0) on simulated gestures ------------------------------------
NOTE_S = 0.4  # the bowed note [s], then the gesture's last segments
RELEASE_S = 0.02
RING_S = 0.5
SETTLED_S = 0.05
"""Windows that start this long after the release's end are ``free``: 25 time constants of the
2 ms control smoothing (§4.5) take the released F_nom and v_b far below 1 mN and 1 mm/s."""


def gesture_run(*segments: str):
    """A rigid-body run of a gesture script at β = 0.1, F_nom = 0.4 F_max,hyp, v_b = VB,
    played as the simulator node plays it (control samples through a ControlBuffer,
    interpolated to f_s); returns (params, SignalBlock at f_s)."""
    from bowsim_core.analysis.schelleng_bounds import f_max_hyperbolic
    from bowsim_core.gesture.controls import ControlBuffer
    from bowsim_core.gesture.script import parse_gesture
    from bowsim_core.model.params import ModelParams
    from bowsim_core.model.simulator import Simulator

    p = ModelParams.from_dict({"features": {"body": "rigid"}})
    beta, fr = 0.1, p.friction
    F = float(0.4 * f_max_hyperbolic(beta, p.string.Z_eff, VB, fr.mu_s - fr.mu_d, fr.v0))
    text = f"start: {{force: {F}, velocity: {VB}, beta: {beta}}}\nsegments:\n" + "".join(
        f"  - {seg}\n" for seg in segments)
    track = parse_gesture(text, "note.yaml")
    buf = ControlBuffer((F, VB, beta))
    buf.insert(0.0, track.control_rate, track.force, track.velocity, track.beta)
    sim = Simulator(p, beta)
    force, v_b, _ = buf.sample(np.arange(int(round(track.duration * sim.fs))) / sim.fs)
    return p, sim.step(force.size, v_b=v_b, F=force)


def stream(p, blk) -> list[Label]:
    """The run through a StreamingClassifier in 10 ms blocks with its controls, as the
    classifier node feeds it."""
    sc = StreamingClassifier(blk.sample_rate, p.string.f0, p.numerics.f_c, Z0=p.string.Z0)
    labels, n = [], int(0.01 * blk.sample_rate)
    for a in range(0, len(blk), n):
        sl = slice(a, a + n)
        labels += sc.push(a, blk.bridge_force_x[sl], blk.state[sl], blk.beta[sl],
                          blk.nominal_bow_velocity[sl], F_nom=blk.nominal_force[sl])
    return labels


def offline(p, blk) -> Label:
    return classify_run(blk.bridge_force_x, blk.state, blk.sample_rate, p.string.f0, 0.1,
                        blk.nominal_bow_velocity, p.numerics.f_c, Z0=p.string.Z0,
                        F_nom=blk.nominal_force)


@pytest.mark.parametrize("end", [
    "ramp: {duration: 0.02, force: 0.0, velocity: 0.0, shape: linear}",  # released
    "ramp: {duration: 0.02, force: 0.0, shape: linear}",  # lifted, the arm still moving
    "ramp: {duration: 0.02, velocity: 0.0, shape: linear}",  # stopped, still pressing
], ids=["release", "lift", "stop"])
def test_note_ending_in_a_release_is_free_after_it(end):
    """F_nom and/or v_b ramp to 0 after a Helmholtz note and the string rings: the windows
    after the release are ``free`` (offline and streaming), the note's are Helmholtz."""
    p, blk = gesture_run(f"hold: {{duration: {NOTE_S}}}", end, f"hold: {{duration: {RING_S}}}")
    fs = blk.sample_rate
    lab = offline(p, blk)  # the last 0.4 of the run: 0.37 s of ringing
    assert lab.window_start >= (NOTE_S + RELEASE_S + SETTLED_S) * fs
    assert lab.regime == "free" and lab.confidence > 0.99
    labels = stream(p, blk)
    assert labels[-1].window_end == len(blk)
    note = [lb for lb in labels if 0.2 * fs <= lb.window_start and lb.window_end <= NOTE_S * fs]
    after = [lb for lb in labels if lb.window_start >= (NOTE_S + RELEASE_S + SETTLED_S) * fs]
    assert note and all(lb.regime == "helmholtz" for lb in note)
    assert after and all(lb.regime == "free" and lb.confidence > 0.99 for lb in after)
    # the label changes once, from the note's regimes to free, and stays
    first_free = next(i for i, lb in enumerate(labels) if lb.regime == "free")
    assert labels[first_free].window_start >= NOTE_S * fs
    assert all(lb.regime == "free" for lb in labels[first_free:])


@pytest.mark.parametrize("segments", [
    ("hold: {duration: 0.9}",),
    ("hold: {duration: 0.4}", "bow_change: {duration: 0.02}", "hold: {duration: 0.5}"),
], ids=["held", "bow_change"])
def test_bowed_note_is_never_free(segments):
    """A note that stays bowed, also through a bow change (v_b passes 0 within 20 ms), is
    never ``free``, offline or streaming; its steady windows before any change are Helmholtz,
    and the run's last 0.4 (the new stroke) is Helmholtz again."""
    p, blk = gesture_run(*segments)
    fs = blk.sample_rate
    assert offline(p, blk).regime == "helmholtz"
    labels = stream(p, blk)
    assert labels[-1].window_end == len(blk)
    assert [lb.regime for lb in labels].count("free") == 0
    steady = [lb for lb in labels if 0.2 * fs <= lb.window_start and lb.window_end <= NOTE_S * fs]
    assert steady and all(lb.regime == "helmholtz" for lb in steady)


def test_fast_len_is_scipys_next_fast_len_and_spares_a_worker_scipy_fft():
    # issue 17: the autocorrelation's FFT is numpy's (the same pocketfft) and the kernels' are
    # bowsim_core.model.rfft, so a map worker (the pool's forkserver preload, then a cell,
    # which loads the kernels) never imports scipy.fft or scipy.special
    import scipy.fft
    from conftest import fresh_python

    from bowsim_core.analysis.classifier import fast_len

    for n in [*range(1, 5001), 35281, 52921, 10**6 + 7, 2**20 + 1]:
        assert fast_len(n) == scipy.fft.next_fast_len(n, real=True), n
    code = ("import sys, bowsim_core.analysis.schelleng as s, bowsim_core.model.simulator\n"
            "def loaded():\n"
            "    return sorted(m for m in sys.modules if m.startswith(('scipy.fft', "
            "'scipy.special')))\n"
            "print(loaded())\n"
            "m2 = s.MapConfig.from_preset('M2', n_beta=2, n_force=2, duration=0.1)\n"
            "rows = s.run_cells(m2, [(1, 1)])\n"
            "print(len(rows), loaded())")
    assert fresh_python(code).split("\n")[:2] == ["[]", "1 []"]
