"""Schelleng maps (spec §15): analytic bounds, grid extraction, sweep storage/resume/engines,
and the map facts of spec §16 (items 15-19, 22) on reduced grids.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from bowsim_core.analysis.classifier import classify_run
from bowsim_core.analysis.schelleng import MapConfig, beta_grid, load_map, run_cells, run_map
from bowsim_core.analysis.schelleng_bounds import (
    analytic_bounds,
    body_harmonic_admittance,
    extract_bounds,
    f_max_hyperbolic,
    f_max_schelleng,
    f_min_schelleng,
    f_min_woodhouse,
    fit_slope,
    r_equivalent,
    woodhouse_sum,
)
from bowsim_core.cli import main as cli_main
from bowsim_core.errors import DataFileError, ParameterError
from bowsim_core.model.params import ModelParams
from bowsim_core.model.simulator import simulate
from bowsim_core.model.states import REGIME_CODE

H, MS, AP = REGIME_CODE["helmholtz"], REGIME_CODE["multiple_slip"], REGIME_CODE["aperiodic"]
P = ModelParams()
DMU = P.friction.mu_s - P.friction.mu_d
VB = 0.05


# --- analytic bounds (§15.2) --------------------------------------------------------------
@pytest.mark.parametrize("beta, quoted, half_ulp", [(0.02, 4.4, 0.05), (0.1, 1.0, 0.05),
                                                    (0.2, 0.59, 0.005)])
def test_f_max_hyperbolic_spec_numbers(beta, quoted, half_ulp):
    F = f_max_hyperbolic(beta, P.string.Z_eff, VB, DMU, P.friction.v0)
    assert abs(F - quoted) <= half_ulp


def test_f_max_forms():
    # Schelleng's form is the v0 -> 0 limit of the hyperbolic one, and scales as 1/β
    b = np.array([0.02, 0.05, 0.2])
    s = f_max_schelleng(b, 0.55, VB, DMU)
    assert np.allclose(s, 2 * 0.55 * VB / (b * DMU), rtol=1e-15)
    assert np.allclose(f_max_hyperbolic(b, 0.55, VB, DMU, 1e-12), s, rtol=1e-9)
    assert np.allclose(s * b, s[0] * b[0], rtol=1e-14)


def test_f_min_schelleng_ratio_and_spec_numbers():
    b = np.array([0.02, 0.05])
    F = f_min_schelleng(b, 43.0, P.string.Z0, VB, DMU)
    # spec: R = 43 N s/m gives 0.87 N at 0.02 and 0.14 N at 0.05 (R quoted to 2 digits)
    assert F[0] == pytest.approx(0.87, abs=0.012) and F[1] == pytest.approx(0.14, abs=0.005)
    # F_max/F_min = 4 R β / Z0 for Schelleng's two forms with Z = Z0
    ratio = f_max_schelleng(b, P.string.Z0, VB, DMU) / F
    assert np.allclose(ratio, 4 * 43.0 * b / P.string.Z0, rtol=1e-14)


def test_woodhouse_reduces_to_schelleng_for_a_dashpot():
    R = 43.0
    for n_max in (90, 20000):
        Y = np.full(n_max, 1.0 / R, dtype=complex)
        odd = np.arange(1, n_max + 1, 2)
        assert woodhouse_sum(Y) == pytest.approx(np.sum(2.0 / odd**2) / R, rel=1e-12)
    # with all harmonics, R_equiv = R and the two F_min forms agree
    assert r_equivalent(Y) == pytest.approx(R, rel=1e-4)
    assert f_min_woodhouse(0.02, Y, 0.55, VB, DMU) == pytest.approx(
        f_min_schelleng(0.02, R, 0.55, VB, DMU), rel=1e-4)


def test_default_body_r_equivalent_and_woodhouse_f_min():
    # spec §6.4/§15.2: R_equiv = 43 N s/m at 146.8 Hz; F_min = 0.87 N (β = 0.02), 0.14 N (0.05)
    Y = body_harmonic_admittance(P)
    assert Y.size == int(P.numerics.f_c // P.string.f0)
    assert abs(r_equivalent(Y) - 43.0) <= 0.5
    F = f_min_woodhouse(np.array([0.02, 0.05]), Y, P.string.Z0, VB, DMU)
    assert abs(F[0] - 0.87) <= 0.005 and abs(F[1] - 0.14) <= 0.005
    curves = analytic_bounds(P, np.array([0.02, 0.05]), VB)
    assert np.array_equal(curves["F_min_woodhouse"], F)
    assert set(curves) == {"F_max_schelleng", "F_max_hyperbolic", "F_min_schelleng",
                           "F_min_woodhouse"}
    rigid = ModelParams.from_dict({"features": {"body": "rigid"}})
    assert set(analytic_bounds(rigid, np.array([0.02]), VB)) == {"F_max_schelleng",
                                                                 "F_max_hyperbolic"}


def test_woodhouse_sum_matches_direct_maximisation():
    rng = np.random.default_rng(3)
    n = np.arange(1, 41)
    Y = (rng.random(40) + 1j * rng.normal(size=40)) * 0.02
    t = np.linspace(0.0, 2 * np.pi, 200001)
    direct = max(np.sum(((1 - (-1.0) ** n * np.exp(1j * n * th)) * Y).real / n**2)
                 for th in t[::50])
    assert woodhouse_sum(Y) == pytest.approx(direct, rel=1e-5)
    assert woodhouse_sum(Y) >= direct


# --- grid extraction (§15.2) --------------------------------------------------------------
FORCES = 0.1 * 25.0 ** (np.arange(20) / 19)
BETAS = 0.02 * 10.0 ** (np.arange(20) / 19)


def column(*runs, n=20, fill=MS):
    c = np.full(n, fill)
    for lo, hi in runs:
        c[lo : hi + 1] = H
    return c


def test_extraction_band_islands_ties_edges():
    cols = [column((3, 8)),               # plain band
            column((2, 4), (7, 12)),      # island: the longer upper run wins
            column((2, 4), (7, 9)),       # tie: the lower run wins
            column((0, 5)),               # reaches the bottom: F_min unresolved
            column((14, 19)),             # reaches the top: F_max unresolved
            column(),                     # no Helmholtz cell
            column((6, 6))]               # a single cell
    b = extract_bounds(np.array(cols), BETAS[: len(cols)], FORCES)
    assert list(b.j_lo) == [3, 7, 2, 0, 14, 20, 6]
    assert list(b.j_hi) == [8, 12, 4, 5, 19, -1, 6]
    gm = lambda j: math.sqrt(FORCES[j] * FORCES[j + 1])  # noqa: E731
    assert b.F_min[0] == pytest.approx(gm(2)) and b.F_max[0] == pytest.approx(gm(8))
    assert b.F_min[1] == pytest.approx(gm(6)) and b.F_max[1] == pytest.approx(gm(12))
    assert b.F_min[2] == pytest.approx(gm(1)) and b.F_max[2] == pytest.approx(gm(4))
    assert math.isnan(b.F_min[3]) and b.F_max[3] == pytest.approx(gm(5))
    assert b.F_min[4] == pytest.approx(gm(13)) and math.isnan(b.F_max[4])
    assert math.isnan(b.F_min[5]) and math.isnan(b.F_max[5])
    assert b.F_min[6] == pytest.approx(gm(5)) and b.F_max[6] == pytest.approx(gm(6))


def test_extraction_slopes_follow_power_laws_and_beta_limit():
    n_F = 60
    forces = 0.05 * 100.0 ** (np.arange(n_F) / (n_F - 1))
    f_max = 0.03 / BETAS  # slope -1
    f_min = 2e-4 / BETAS**2  # slope -2
    codes = np.where((forces > f_min[:, None]) & (forces < f_max[:, None]), H, AP)
    codes[BETAS > 0.125, :46] = H  # off-law F_max above β = 0.125 must not enter the fit
    b = extract_bounds(codes, BETAS, forces)
    assert b.f_max_slope.slope == pytest.approx(-1.0, abs=0.05)
    assert b.f_max_slope.n == int(np.count_nonzero(BETAS <= 0.125))
    assert b.f_min_slope.slope == pytest.approx(-2.0, abs=0.05)
    exact = fit_slope(BETAS, 0.7 * BETAS**-1.3)
    assert exact.slope == pytest.approx(-1.3, rel=1e-12)
    assert exact.intercept == pytest.approx(math.log(0.7), rel=1e-12)
    assert math.isnan(fit_slope(BETAS[:1], [1.0]).slope)


# --- sweeps: cells, storage, resume, engines, CLI ------------------------------------------
TINY = MapConfig(ModelParams.from_dict({"features": {"body": "rigid"}}), (0.05, 0.1),
                 (0.2, 0.4, 0.8), 0.05, 0.15, preset="")
"""2 x 3 cells of 0.15 s runs (window 0.06 s, 8.8 periods): storage and engine mechanics."""


@pytest.fixture(scope="module")
def tiny_rows():
    return run_map(TINY, None, workers=1, progress=False).rows


def test_run_cells_equals_simulate_and_classify(tiny_rows):
    # the batch reuses one Simulator per column; a cell must equal a fresh simulate() run
    i, j = 1, 2
    beta, F = TINY.betas[i], TINY.forces[j]
    blk = simulate(TINY.params, TINY.duration, v_b=TINY.v_b, F=F, beta=beta).internal
    lab = classify_run(blk.bridge_force_x, blk.state, blk.sample_rate, P.string.f0, beta,
                       TINY.v_b, P.numerics.f_c, Z0=P.string.Z0)
    row = next(r for r in tiny_rows if (r["i"], r["j"]) == (i, j))
    assert (row["regime"], row["q"], row["k"], row["d"], row["rho"]) == (
        lab.regime, lab.q, lab.k, lab.d, lab.rho)
    w = slice(lab.window_start, lab.window_end)
    assert row["V_bEff_min"] == blk.effective_bow_velocity[w].min() == TINY.v_b  # no hair
    assert row["F_eff_max"] == row["F_eff_min"] == F  # no dual polarisation
    assert run_cells(TINY, [(1, 2)])[0] == row


def test_interrupted_sweep_resumes_to_an_identical_table(tmp_path, tiny_rows):
    full = tmp_path / "full"
    run_map(TINY, full, workers=1, progress=False)
    assert load_map(full).rows == tiny_rows
    part = tmp_path / "part"
    seen = []

    def interrupt(row):
        seen.append(row)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_map(TINY, part, workers=1, batch=1, progress=False, on_row=interrupt)
    stored = load_map(part)
    assert len(stored.rows) == 2 and not stored.complete
    with open(part / "cells.csv", "a") as fh:  # a line cut short by the interruption
        fh.write("1,2,0.1,0.8,multi")
    with pytest.raises(ParameterError, match="already holds a sweep"):
        run_map(TINY, part, workers=1, progress=False)
    other = dataclasses.replace(TINY, duration=0.2)
    with pytest.raises(ParameterError, match="different sweep"):
        run_map(other, part, workers=1, progress=False, resume=True)
    computed = []
    resumed = run_map(TINY, part, workers=1, progress=False, resume=True,
                      on_row=computed.append)
    assert len(computed) == len(TINY.cells) - 2  # only the missing cells ran
    assert resumed.rows == tiny_rows
    assert (part / "map.csv").read_bytes() == (full / "map.csv").read_bytes()
    meta = json.loads((part / "metadata.json").read_text())
    assert meta["config"]["params"]["features"]["body"] == "rigid"
    assert {"bowsim", "git_revision", "numpy", "numba"} <= set(meta["versions"])
    # a damaged line that is not the last one is an error naming the line
    lines = (part / "cells.csv").read_text().splitlines(keepends=True)
    lines[2] = "0,1,zero\n"
    (part / "cells.csv").write_text("".join(lines))
    (part / "map.csv").unlink()
    with pytest.raises(DataFileError, match=r"cells.csv:3"):
        load_map(part)


def test_dask_local_cluster_equals_local_process_pool(tiny_rows):
    pool = run_map(TINY, None, workers=2, batch=1, progress=False).rows
    dask = run_map(TINY, None, workers=1, dask_local=True, progress=False).rows
    assert dask == pool  # bit for bit: both run on fresh worker processes
    # in-process (serial) cells equal them too, except that a kernel this process compiled
    # itself (cold numba cache) may differ from the cached one in the last bits
    for a, b in zip(pool, tiny_rows, strict=True):
        assert a["regime"] == b["regime"]
        assert a["q"] == pytest.approx(b["q"], rel=1e-9)
        assert a["F_br_max"] == pytest.approx(b["F_br_max"], rel=1e-9)


_FORKED_POOL = """
import json, multiprocessing, sys
from bowsim_core.analysis import sweep
from bowsim_core.analysis.schelleng import run_map
sys.path.insert(0, sys.argv[1])
from test_schelleng import TINY
methods = []
get_context = multiprocessing.get_context
sweep.multiprocessing.get_context = lambda m=None: methods.append(m) or get_context(m)
import warnings
warnings.simplefilter("error", DeprecationWarning)  # the fork's own warning is accounted for
rows = run_map(TINY, None, workers=2, batch=1, progress=False).rows
print(json.dumps({"methods": methods, "rows": rows}))
"""


def test_a_pool_of_cache_loaded_kernels_forks_and_equals_dask():
    # issue 17: a process whose kernels all came from numba's cache (the warm-up child compiles
    # them) forks its pool, whose workers start with the kernels loaded; they are the machine
    # code Dask workers load, so the tables are equal bit for bit. Run in a fresh interpreter:
    # this one may have compiled a kernel, or run threads (Dask), and then uses the forkserver.
    from pathlib import Path

    from conftest import fresh_python

    got = json.loads(fresh_python(_FORKED_POOL, str(Path(__file__).parent)).splitlines()[-1])
    assert got["methods"] == ["fork"]
    dask = run_map(TINY, None, workers=1, dask_local=True, progress=False).rows
    assert json.loads(json.dumps(dask)) == got["rows"]


def test_a_kernel_compiled_here_or_a_thread_keeps_the_pool_off_fork():
    code = ("import numba, threading, time\n"
            "from bowsim_core.analysis import schelleng, sweep\n"
            "before = sweep._fork_is_exact()\n"
            "t = threading.Thread(target=time.sleep, args=(1.0,))\n"
            "t.start()\n"
            "threaded = sweep._fork_is_exact()\n"
            "t.join()\n"
            "def probe(x):\n"
            "    return x + 1.0\n"
            "probe.__module__ = 'bowsim_core.compile_probe'\n"
            "numba.njit(probe)(1.0)\n"
            "print(before, threaded, sweep._fork_is_exact())")
    from conftest import fresh_python

    assert fresh_python(code).split() == ["True", "False", "False"]


def test_cli_reproduce_writes_figures_and_summaries(tmp_path):
    out = tmp_path / "maps"
    args = ["schelleng", "--reproduce", "M2", "--n-beta", "2", "--n-force", "3",
            "--duration", "0.15", "--out", str(out), "--workers", "1", "--no-progress"]
    assert cli_main(args) == 0
    for name in ("M1", "M2"):
        for f in ("schelleng.png", "schelleng.svg", "summary.json", "summary.md", "map.csv"):
            assert (out / name / f).stat().st_size > 0
    assert (out / "M2" / "compare_M1.png").exists() and (out / "M2" / "compare_M1.svg").exists()
    s = json.loads((out / "M2" / "summary.json").read_text())
    smap = load_map(out / "M2")
    assert s["helmholtz"] == smap.count("helmholtz") and s["n_cells"] == 6
    assert len(s["columns"]) == 2 and "F_max_rigid" in s["columns"][0]
    assert "| M2 |" in (out / "reproduce.md").read_text()
    # a second call reuses the stored maps
    assert cli_main(args) == 0
    # the compare front end
    assert cli_main(["schelleng", "--compare", str(out / "M1"), str(out / "M2"),
                     "--out", str(tmp_path)]) == 0
    assert (tmp_path / "compare_M1.png").exists()
    assert cli_main(["schelleng", "--reproduce", "M9", "--out", str(out)]) == 2


# --- spec §16 items 15-19 and 22 on a reduced grid ----------------------------------------
# Reduction: every other β and every other force of the seed's 20 x 20 grid (10 x 10 cells,
# β_i for i = 0, 2, ..., 18 and F_j for j = 0, 2, ..., 18), with the full protocol otherwise
# (1.0 s runs, v_b = 0.05 m/s, sawtooth start, last 0.4 s classified). Every cell is therefore
# identical to the corresponding cell of the full map; what changes is the resolution of the
# extracted bounds (one grid step is 25^(2/19) = 1.40 x in force) and the number of columns
# in the fits.
def reduced(preset: str) -> MapConfig:
    full = MapConfig.from_preset(preset)
    return MapConfig(full.params, full.betas[::2], full.forces[::2], full.v_b, full.duration,
                     preset=preset)


@pytest.fixture(scope="module")
def maps():
    return {p: run_map(reduced(p), None, progress=False) for p in ("M1", "M2")}


def test_maps_are_finite_and_fully_labelled(maps):
    for smap in maps.values():
        assert smap.complete
        for r in smap.rows:
            assert r["regime"] != "unknown"
            assert all(math.isfinite(r[c]) for c in ("q", "k", "d", "rho", "F_eff_max",
                                                     "V_bEff_min", "V_bEff_max"))


def test_item15_f_max_slope(maps):
    for smap in maps.values():
        s = smap.bounds().f_max_slope
        assert s.n >= 3
        assert -1.8 <= s.slope <= -0.7


def test_item16_f_min_slope_modal(maps):
    s = maps["M2"].bounds().f_min_slope
    assert s.n >= 4
    assert -3.0 <= s.slope <= -1.3


def test_item17_f_max_rigid_close_to_modal(maps):
    r, m = maps["M1"].bounds(), maps["M2"].bounds()
    cols = [i for i in range(r.betas.size) if r.betas[i] <= 0.125
            and math.isfinite(r.F_max[i]) and math.isfinite(m.F_max[i])]
    assert len(cols) >= 3
    within = sum(abs(int(r.j_hi[i]) - int(m.j_hi[i])) <= 1 for i in cols)
    assert within >= 0.7 * len(cols)


def test_item18_modal_f_min_not_below_rigid(maps):
    r, m = maps["M1"].bounds(), maps["M2"].bounds()
    assert np.all(m.j_lo >= r.j_lo - 1)
    n_F = maps["M2"].forces.size
    for smap, b in ((maps["M1"], r), (maps["M2"], m)):
        no_h = ~np.any(smap.codes == H, axis=1)
        assert np.all(b.j_lo[no_h] == n_F) and np.all(b.j_lo[~no_h] < n_F)
    # the body adds a minimum force: at small β the modal band starts higher than the rigid one
    small = r.betas <= 0.05
    assert np.sum(m.j_lo[small]) > np.sum(r.j_lo[small])


def test_item19_rigid_plain_string_bottom_row_is_helmholtz():
    # rigid body, no stiffness, no torsion; F = 0.1 N, every seed-grid β >= 0.05, 1 s runs
    p = ModelParams.from_dict({"features": {"body": "rigid", "torsion": False,
                                            "bending_stiffness": False}})
    b = beta_grid(20)
    smap = run_map(MapConfig(p, tuple(b[b >= 0.05]), (0.1,), VB, 1.0), None, progress=False)
    assert smap.count("helmholtz") >= 0.8 * len(smap.rows)


def test_item22_longitudinal_hair_map_is_at_least_as_playable(maps):
    cfg = reduced("M4")
    try:
        simulate(cfg.params, 0.01, v_b=VB, F=0.5, beta=0.1)
    except ParameterError as exc:
        if "hair" not in str(exc):
            raise
        pytest.skip(f"longitudinal hair not in this kernel yet: {exc}")
    m4, m2 = run_map(cfg, None, progress=False), maps["M2"]
    assert m4.count("helmholtz") >= 0.9 * m2.count("helmholtz")
    assert m4.count("alf") >= m2.count("alf")


def test_item26_labels_do_not_depend_on_the_sample_rate():
    # 5 x 5 sub-grid (every 4th β and F of the seed grid, from index 2), modal_1d body, 1 s
    # runs, at f_s and 2 f_s with f_c fixed in Hz.
    base = MapConfig.from_preset("M2")
    f_c = base.params.numerics.f_c
    rows = {}
    for fs in (88200.0, 176400.0):
        params = dataclasses.replace(base.params, numerics=dataclasses.replace(
            base.params.numerics, fs=fs, lowpass_cutoff_hz=f_c))
        cfg = MapConfig(params, base.betas[2::4], base.forces[2::4], VB, 1.0, preset="M2")
        rows[fs] = run_map(cfg, None, progress=False).rows
    agree = sum(a["regime"] == b["regime"] for a, b in zip(rows[88200.0], rows[176400.0],
                                                           strict=True))
    assert agree >= 0.85 * 25
    for a, b in zip(rows[88200.0], rows[176400.0], strict=True):
        assert math.isfinite(a["F_br_max"]) and math.isfinite(b["F_br_max"])
        assert b["F_br_max"] <= 1.5 * a["F_br_max"] and a["F_br_max"] <= 1.5 * b["F_br_max"]


def test_map_config_validation():
    with pytest.raises(ParameterError, match="preset"):
        MapConfig.from_preset("M7")
    with pytest.raises(ParameterError, match="duration"):
        MapConfig.from_preset("M1", duration=0.05)  # window shorter than 5.5 periods
    with pytest.raises(ParameterError, match="betas"):
        MapConfig(P, (0.1, 0.05), (0.5,))
    with pytest.raises(ParameterError, match="betas"):
        MapConfig(P, (0.1, 0.6), (0.5,))
    with pytest.raises(ParameterError, match="forces"):
        MapConfig(P, (0.1,), (-0.5,))
    with pytest.raises(ParameterError, match="n_beta"):
        MapConfig.from_preset("M1", n_beta=0)
    m5 = MapConfig.from_preset("M5", forward_slip=False).params.features
    assert (m5.body, m5.dual_polarization, m5.hair_longitudinal, m5.stick_modes,
            m5.torsion, m5.bending_stiffness, m5.forward_slip) == (
        "modal_2d", True, True, True, True, True, False)
    with pytest.raises(ParameterError, match="workers"):
        run_map(TINY, None, workers=0, progress=False)
    with pytest.raises(ParameterError, match="scheduler"):
        run_map(TINY, None, scheduler="tcp://127.0.0.1:1", dask_local=True, progress=False)
