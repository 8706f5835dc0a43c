"""Streaming Simulator == offline simulate (bit for bit), determinism, decimation, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.io import wavfile

from bowsim_core.errors import ParameterError
from bowsim_core.model import config
from bowsim_core.model.base import OUT_FIELDS, SignalBlock
from bowsim_core.model.decimate import Decimator
from bowsim_core.model.params import ModelParams
from bowsim_core.model.simulator import Simulator, simulate

FS = 88200.0


def _params(body="modal_1d", **feat):
    p = ModelParams()
    return dataclasses.replace(p, features=dataclasses.replace(p.features, body=body, **feat))


def _assert_same(a: SignalBlock, b: SignalBlock):
    assert a.first_sample == b.first_sample and a.sample_rate == b.sample_rate
    for f in dataclasses.fields(SignalBlock):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y), f.name


CORE2 = {  # physics core II (spec §7-9): every new output through both APIs
    "dual-modal_2d-hair_l-stick": dict(body="modal_2d", dual_polarization=True,
                                       hair_longitudinal=True, stick_modes=True),
    "dual-rigid": dict(body="rigid", dual_polarization=True),
    "hair_l-modal_1d": dict(body="modal_1d", hair_longitudinal=True),
}


@pytest.mark.parametrize("body", ["rigid", "modal_1d", *CORE2])
def test_blocks_of_any_size_equal_offline(body):
    params = _params(**CORE2[body]) if body in CORE2 else _params(body)
    n = 12000
    t = np.arange(n) / FS
    v_b = 0.05 + 0.01 * np.sin(2 * np.pi * 3 * t)
    F = 0.5 + 0.2 * np.sin(2 * np.pi * 5 * t)
    run = simulate(params, n / FS, v_b=v_b, F=F, beta=0.08)
    sim = Simulator(params, beta=0.08)
    sizes = [1, 7, 0, 64, 333, 1000, 2, 4096, 127]
    blocks, dec, pos = [], Decimator(FS), 0
    out_blocks = []
    i = 0
    while pos < n:
        k = min(sizes[i % len(sizes)], n - pos)
        blk = sim.step(k, v_b=v_b[pos:pos + k], F=F[pos:pos + k], beta=0.08)
        assert blk.first_sample == pos and len(blk) == k
        if k:
            blocks.append(blk)
            out_blocks.append(dec(blk))
        pos += k
        i += 1
    _assert_same(SignalBlock.concatenate(blocks), run.internal)
    _assert_same(SignalBlock.concatenate(out_blocks), run.output)
    assert len(run.output) == n // 2 and run.output.sample_rate == 44100.0
    if params.features.body == "modal_2d":  # the core II outputs are live, not zeros
        for name in ("fluctuating_force", "match_velocity", "bridge_force_y",
                     "bridge_velocity_y", "probe_velocity_y", "probe_displacement_y",
                     "effective_bow_velocity"):
            assert np.ptp(getattr(run.internal, name)) > 0, name


def test_deterministic_and_reset():
    params = _params()
    a = simulate(params, 0.05, v_b=0.05, F=0.6, beta=0.12)
    b = simulate(params, 0.05, v_b=0.05, F=0.6, beta=0.12)
    _assert_same(a.internal, b.internal)
    sim = Simulator(params, beta=0.12)
    first = sim.step(3000, v_b=0.05, F=0.6)
    sim.step(500, v_b=0.07, F=0.3)
    sim.reset()
    again = sim.step(3000, v_b=0.05, F=0.6)
    _assert_same(first, again)
    head = {f.name: getattr(a.internal, f.name) for f in dataclasses.fields(SignalBlock)}
    head = {k: (v[:3000] if isinstance(v, np.ndarray) else v) for k, v in head.items()}
    _assert_same(first, SignalBlock(**head))  # the streaming start equals the offline one


def test_decimator_passes_the_audio_band_and_delays_state():
    dec = Decimator(FS)
    n = 8820
    t = np.arange(n) / FS
    x = np.sin(2 * np.pi * 1000.0 * t)
    blk = simulate(_params("rigid"), n / FS, v_b=0.05, F=0.4, beta=0.1).internal
    blk.bridge_force_x = x
    out = dec(blk)
    y = out.bridge_force_x[200:]
    assert abs(np.std(y) * np.sqrt(2) - 1.0) < 1e-3  # pass band gain 1
    # a tone above the output Nyquist is removed (stop band)
    dec.reset()
    blk.bridge_force_x = np.sin(2 * np.pi * 30000.0 * t)
    assert np.max(np.abs(dec(blk).bridge_force_x[200:])) < 1e-3
    # state m is the input state at step 2m - 27
    np.testing.assert_array_equal(out.state[20:], blk.state[2 * np.arange(20, len(out)) - 27])


def test_decimator_equals_direct_convolution():
    """The polyphase half-band stage (skipping the zero taps and all-zero signals) against
    np.convolve with the full 55-tap filter, a random run with a zero row cut into odd
    blocks, to 1e-13; the even taps away from the centre are exactly zero. The controls are
    taken at step 2m - 27, like the state, and as their first value before t = 0."""
    from bowsim_core.model.base import EXACT_FIELDS, OUT_FIELDS
    from bowsim_core.model.decimate import HALFBAND_DELAY, halfband_taps

    taps = halfband_taps()
    j = np.arange(taps.size) - HALFBAND_DELAY
    assert np.all(taps[(j % 2 == 0) & (j != 0)] == 0.0) and abs(taps.sum() - 1) < 1e-15
    rng = np.random.default_rng(3)
    n = 5000
    blk = simulate(_params("rigid"), n / FS, v_b=0.05, F=0.4, beta=0.1).internal
    for name in OUT_FIELDS:
        setattr(blk, name, rng.standard_normal(n))
    blk.bridge_force_y = np.zeros(n)
    dec, pos, outs = Decimator(FS), 0, []
    for k in [1, 2, 3, 54, 55, 56, 999, 1000, 4000]:
        k = min(k, n - pos)
        part = {f.name: getattr(blk, f.name) for f in dataclasses.fields(SignalBlock)}
        part = {key: (v[pos:pos + k] if isinstance(v, np.ndarray) else v)
                for key, v in part.items()}
        outs.append(dec(SignalBlock(**{**part, "first_sample": pos})))
        pos += k
    out = SignalBlock.concatenate([o for o in outs if len(o)])
    assert len(out) == n // 2
    aligned = 2 * np.arange(n // 2) - HALFBAND_DELAY
    for name in OUT_FIELDS:
        x = getattr(blk, name)
        if name in EXACT_FIELDS:
            ref = np.where(aligned >= 0, x[np.maximum(aligned, 0)], x[0])
            np.testing.assert_array_equal(getattr(out, name), ref, err_msg=name)
            continue
        ref = np.convolve(x, taps)[:n:2]  # inputs before t = 0 are zero
        np.testing.assert_allclose(getattr(out, name), ref, rtol=0, atol=1e-13, err_msg=name)


def test_wav_export(tmp_path):
    run = simulate(_params(), 0.05, v_b=0.05, F=0.5, beta=0.1)
    path = tmp_path / "bridge.wav"
    scale = run.write_wav(path)
    rate, data = wavfile.read(path)
    assert rate == 44100 and data.dtype == np.float32
    np.testing.assert_allclose(data, scale * run.output.bridge_force_x, rtol=1e-6, atol=1e-7)
    assert np.max(np.abs(data)) == pytest.approx(0.99, rel=1e-6)


def test_run_output_decimates_a_field_when_it_is_read(tmp_path):
    """`Run.output` decimates lazily, per field, and `write_wav` only the X bridge force;
    every field is still bit for bit the whole run through one `Decimator`."""
    run = simulate(_params(), 0.02, v_b=0.05, F=0.5, beta=0.1)
    out = run.output
    assert not set(vars(out)) & set(OUT_FIELDS)  # nothing filtered yet
    run.write_wav(tmp_path / "bridge.wav")
    assert set(vars(out)) & set(OUT_FIELDS) == {"bridge_force_x"}
    _assert_same(out, Decimator(FS)(run.internal))  # reads (so decimates) every field
    assert set(OUT_FIELDS) <= set(vars(out))


def test_diagnostics_name_every_filter():
    d = simulate(_params(), 0.01, v_b=0.05, F=0.5, beta=0.05).diagnostics
    assert set(d["filters"]) == {"string_bridge", "string_finger", "torsion_bridge",
                                 "torsion_finger", "probe"}
    tb = d["filters"]["torsion_bridge"]
    assert tb["short_segment"] and "N_min" in tb["reason"]  # 2 beta L / c_t f_s < 8 here
    for name, f in d["filters"].items():
        assert f["E_nc"] <= 1e-3 and f["max_abs_R"] <= 1.0 + 1e-12
        if name == "probe":  # not in the bank: all direct, per block after the step loop
            assert (f["block"], f["fft_partitions"]) == (0, 0) and f["direct_taps"] >= 1
        else:
            assert f["block"] >= 1 and f["direct_taps"] + f["fft_partitions"] >= 1


@pytest.mark.parametrize("model", ["base", "core2", "base moving", "core2 moving"])
def test_non_finite_state_is_reported(model):
    params = _params(**({} if model.startswith("base") else CORE2["dual-modal_2d-hair_l-stick"]))
    moving = model.endswith("moving")
    sim = Simulator(params, beta=0.1, moving_beta=moving)
    beta = {"beta": np.full(10, 0.1)} if moving else {}
    sim.step(10, v_b=0.05, F=0.5, **beta)
    # corrupt the state: the next step must notice (and name it, not a row the kind leaves
    # unwritten)
    state = sim._model.model.lines.fo if moving else sim._model.bank.hist
    state[:] = np.nan
    with pytest.raises(FloatingPointError, match="non-finite state at step 10 "):
        sim.step(10, v_b=0.05, F=0.5, **beta)


@pytest.mark.parametrize("kwargs,field", [
    (dict(beta=0.7), "beta"),
    (dict(beta=0.0), "beta"),
    (dict(F=-0.1), "F"),
    (dict(F=np.nan), "F"),
    (dict(v_b=np.inf), "v_b"),
    (dict(v_b=np.array([0.05, np.nan, 0.05])), "v_b[1]"),
    (dict(F=np.ones(5)), "F"),
    (dict(duration=-1.0), "duration"),
])
def test_simulate_rejects_bad_controls(kwargs, field):
    args = dict(duration=3 / FS, v_b=0.05, F=0.5, beta=0.1)
    args.update(kwargs)
    with pytest.raises(ParameterError) as exc:
        simulate(_params(), **args)
    assert exc.value.field == field
    assert str(exc.value.value) in str(exc.value) or field in str(exc.value)


def test_simulator_rejects_bad_steps_and_switches_to_moving_beta():
    sim = Simulator(_params(), beta=0.1)
    with pytest.raises(ParameterError, match="n = -1"):
        sim.step(-1, v_b=0.05, F=0.5)
    with pytest.raises(ParameterError) as exc:
        sim.step(3, v_b=0.05, F=0.5, f_drive=np.array([0.0, np.nan, 0.0]))
    assert exc.value.field == "f_drive"
    sim.step(3, v_b=0.05, F=0.5, beta=np.full(3, 0.1))  # a constant beta array: the fixed path
    assert not sim.moving
    with pytest.raises(ParameterError, match="shape"):
        sim.step(3, v_b=0.05, F=0.5, beta=np.full(4, 0.1))
    # a new beta: the moving-bow path of spec §4.5 from that sample on (tests/test_moving_beta)
    blk = sim.step(3, v_b=0.05, F=0.5, beta=np.array([0.1, 0.1, 0.12]))
    assert sim.moving and sim.beta == 0.12 and np.all(blk.beta == 0.1)
    blk = sim.step(300, v_b=0.05, F=0.5)  # no beta: the last one is kept
    assert sim.beta == 0.12
    # the smoothed beta reaches the kernel one control period late (bowsim_core.model.moving)
    k = config.MOVING_CONTROL_PERIOD - 1  # step 5 + 256, the first one moved
    assert np.all(blk.beta[:k] == 0.1) and blk.beta[k] > 0.1
    with pytest.raises(ParameterError) as exc:
        Simulator(_params(), beta=0.5)
    assert exc.value.field == "beta"


def test_output_rate_needs_power_of_two_ratio():
    p = ModelParams()
    p = dataclasses.replace(p, numerics=dataclasses.replace(p.numerics, output_rate=29400.0))
    run = simulate(p, 0.001, v_b=0.05, F=0.5, beta=0.1)
    with pytest.raises(ParameterError, match="power-of-2"):
        _ = run.output


@pytest.mark.parametrize("model", ["base", "core2"])
def test_a_run_without_the_probe_is_the_same_run_with_nan_probe_fields(model):
    # issue 17: map cells skip the probe's filter; it is feed-forward, so nothing else moves
    p = _params(**CORE2["dual-modal_2d-hair_l-stick"]) if model == "core2" else _params()
    probe_x = ("probe_displacement_x", "probe_velocity_x")
    probe = probe_x + (("probe_displacement_y", "probe_velocity_y") if model == "core2" else ())
    beta = np.concatenate([np.full(2000, 0.1), np.linspace(0.1, 0.12, 2000)])  # then moving
    blocks = []
    for on in (True, False):
        sim = Simulator(p, 0.1, probe=on)
        names = set(sim.diagnostics["filters"])
        blocks.append(SignalBlock.concatenate([sim.step(1500, v_b=0.05, F=0.5),
                                               sim.step(4000, v_b=0.05, F=0.5, beta=beta)]))
        assert ("probe" in names) == on
        assert sim.moving
    with_probe, without = blocks
    assert all(np.isfinite(getattr(with_probe, f)).all() for f in probe)
    for f in dataclasses.fields(SignalBlock):
        x, y = getattr(with_probe, f.name), getattr(without, f.name)
        if f.name in probe:
            assert np.all(np.isnan(y)), f.name
        elif isinstance(x, np.ndarray):
            assert np.array_equal(x, y), f.name


@pytest.mark.parametrize("moving", [False, True])
def test_a_model_build_runs_blas_on_one_thread(monkeypatch, moving):
    # issue 17: OpenBLAS's idle threads spun on the other core for ~0.1 s after every build,
    # taking it from a map's second worker; the build's BLAS runs on one thread, then the
    # process's own setting is back
    from threadpoolctl import threadpool_info, threadpool_limits

    from bowsim_core.io import data
    from bowsim_core.model import moving as moving_mod
    from bowsim_core.model import simulator as simulator_mod

    def blas_threads():
        return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]

    def build():
        sim = Simulator(_params(), 0.1, moving_beta=moving)
        sim.step(10, v_b=0.05, F=0.5)

    build()  # every library a build loads is loaded
    seen = []

    def spy(module, name):
        inner = getattr(module, name)

        def recorded(*args, **kwargs):
            seen.append((name, blas_threads()))
            return inner(*args, **kwargs)

        monkeypatch.setattr(module, name, recorded)

    spy(moving_mod if moving else simulator_mod, "_design" if moving else "string_filters")
    spy(data, "load_body_table")
    moving_mod.tables.cache_clear()  # the moving bow's design tables are built again
    with threadpool_limits(limits=2, user_api="blas"):  # a process that runs BLAS on 2 threads
        before = blas_threads()
        build()
        after = blas_threads()
    assert before and set(before) == {2}
    assert {name for name, _ in seen} == {"_design" if moving else "string_filters",
                                          "load_body_table"}
    assert all(n == [1] * len(before) for _, n in seen), seen
    assert after == before
