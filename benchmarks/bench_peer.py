"""Cost of a simulated second against a real peer, STK's `Bowed`, measured in the same run.

Prints one flat JSON object as its last line (benchmarks/README.md): ``stk_ns_88k``,
``base_ns_88k``, ``full_ns_88k``, ``stk_cost_ratio`` (bowsim base over STK per sample),
``full_over_base``, each the median over ``ROUNDS`` interleaved rounds with ``*_spread`` =
max/min over the rounds. All at 88.2 kHz, ``SIM_S`` simulated seconds of continuous bowing,
CPU time of one thread: the STK driver (benchmarks/stk_bowed, built by ``make stk-peer``)
times its own tick loop after construction and the attack; bowsim times `Simulator.step`
after construction, one warm-up block (JIT loaded) and a reset. Without the driver (no
libstk-dev) the ``stk_*`` keys are left out and stderr says how to install it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench_unify import summarise  # noqa: E402

STK_DRIVER = ROOT / "benchmarks" / "stk_bowed" / "build" / "bowed_driver"
SIM_S = 2.0  # simulated seconds per timing
ROUNDS = 7
V_B, F_NOM, BETA = 0.05, 0.5, 0.1  # bowsim's bowing (m/s, N, x_b/L): Helmholtz motion


def full_params(p):
    """All toggles on (bench_core2.py): modal_2d, dual polarisation, longitudinal hair, stick
    modes, on top of the base model's torsion and stiffness."""
    return dataclasses.replace(p, features=dataclasses.replace(
        p.features, body="modal_2d", dual_polarization=True, hair_longitudinal=True,
        stick_modes=True))


def stk_ns(fs: float, f0: float) -> float:
    """CPU ns per sample of the STK driver's tick loop (SIM_S seconds at fs)."""
    out = subprocess.run([str(STK_DRIVER), repr(fs), repr(f0), repr(SIM_S)], check=True,
                         stdout=subprocess.PIPE, text=True)
    return float(json.loads(out.stdout)["ns_per_sample"])


def step_ns(sim, n: int) -> float:
    """CPU ns per internal sample of ``n`` steps of ``sim`` from the §11 start."""
    sim.reset()
    t = time.process_time()
    sim.step(n, v_b=V_B, F=F_NOM)
    return (time.process_time() - t) / n * 1e9


def main() -> int:
    from bowsim_core.model.params import ModelParams
    from bowsim_core.model.simulator import Simulator

    base = ModelParams()
    fs, f0 = float(base.numerics.fs), float(base.string.f0)
    assert fs == 88200.0, f"bench_peer compares at 88.2 kHz, the model runs at {fs} Hz"
    figures: dict[str, float] = {"peer_load_avg_1min": round(os.getloadavg()[0], 2)}
    sims = {"base": Simulator(base, BETA), "full": Simulator(full_params(base), BETA)}
    for sim in sims.values():
        sim.step(882, v_b=V_B, F=F_NOM)  # JIT load / compile and first touch, untimed
    has_stk = STK_DRIVER.exists()
    if not has_stk:
        print(f"bench_peer: no STK driver at {STK_DRIVER}: install libstk-dev "
              "(apt-get install libstk-dev) and run `make stk-peer`; the stk_* keys are "
              "left out", file=sys.stderr)
    n = int(SIM_S * fs)
    rounds: dict[str, list[float]] = {}
    for _ in range(ROUNDS):
        r = {f"{kind}_ns_88k": step_ns(sim, n) for kind, sim in sims.items()}
        if has_stk:
            r["stk_ns_88k"] = stk_ns(fs, f0)
            r["stk_cost_ratio"] = r["base_ns_88k"] / r["stk_ns_88k"]
        r["full_over_base"] = r["full_ns_88k"] / r["base_ns_88k"]
        for key, val in r.items():
            rounds.setdefault(key, []).append(val)
    figures.update(summarise(rounds))
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
