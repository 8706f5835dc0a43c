"""How much a lock-step β column could gain per cell (issue 17 item 4): an experiment, not a bench.

docs/modules.md ("Lock-step β columns") argues from these figures why lock-step columns were
not built. Lanes (cells side by side, cell-minor) can only speed up the parts of a step whose
loads they share: the direct head sums and the FFT block updates. This script measures, in
interleaved rounds in one process:

* the real FFT of a block update (2B = 256 samples) on L lanes side by side, with the lane
  loop innermost and L fixed at compile time, against the per-cell transform
  (`bowsim_core.model.rfft.rfft_rows`), per lane and transform;
* the per-cell head pass (`bowsim_core.model.headpass.head_pass`, 209 taps) against this core's
  peak of fused multiply-adds (16 independent chains), per multiply-add of 4-wide vectors.

Prints one JSON object. ``python benchmarks/lockstep_ceiling.py``; a few seconds.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numba  # noqa: E402
import numpy as np  # noqa: E402

from bowsim_core.model import config  # noqa: E402
from bowsim_core.model.config import NON_NEGATIVE as NN  # noqa: E402
from bowsim_core.model.headpass import head_pass  # noqa: E402
from bowsim_core.model.rfft import REV, TW, first_pass, rfft_rows, stages  # noqa: E402

M = 128  # complex points: the transform of a B = 128 block update
ROUNDS = 7
LANE_COUNTS = (4, 8, 16)


def lane_rfft(lanes: int):
    """A compiled rfft of 2M real samples on ``lanes`` lanes (sample s of lane l at s*L + l).

    The same steps as `rfft_rows` (the bit-reversed gather into the twiddle-free first pass,
    the stages two per pass, the separation but for bins 0 and M), each with the lane loop
    innermost and of constant length.
    """
    L = lanes

    @numba.njit(fastmath=config.FASTMATH)
    def run(x, zr, zi, out_r, out_i, reps):
        for _ in range(reps):
            for g in range(0, M, 4):  # the bit-reversed gather into the first pass, as rfft_rows
                for lane in range(L):
                    q0 = (2 * REV[M + g] * L + lane) & NN
                    q1 = (2 * REV[M + g + 1] * L + lane) & NN
                    q2 = (2 * REV[M + g + 2] * L + lane) & NN
                    q3 = (2 * REV[M + g + 3] * L + lane) & NN
                    i0 = (g * L + lane) & NN
                    i1 = (i0 + L) & NN
                    i2 = (i1 + L) & NN
                    i3 = (i2 + L) & NN
                    (zr[i0], zi[i0], zr[i1], zi[i1], zr[i2], zi[i2], zr[i3],
                     zi[i3]) = first_pass(x[q0], x[q0 + L], x[q1], x[q1 + L], x[q2], x[q2 + L],
                                          x[q3], x[q3 + L])
            stages(zr, zi, M, L)
            for k in range(1, M):
                ka = (k * L) & NN
                kb = ((M - k) * L) & NN
                wr = TW[0, M + k]
                wi = TW[1, M + k]
                for lane in range(L):
                    ar = zr[(ka + lane) & NN]
                    ai = zi[(ka + lane) & NN]
                    br = zr[(kb + lane) & NN]
                    bi = -zi[(kb + lane) & NN]
                    o_r = 0.5 * (ai - bi)
                    o_i = -0.5 * (ar - br)
                    out_r[(ka + lane) & NN] = 0.5 * (ar + br) + wr * o_r - wi * o_i
                    out_i[(ka + lane) & NN] = 0.5 * (ai + bi) + wr * o_i + wi * o_r

    return run


@numba.njit(fastmath=config.FASTMATH)
def _cell_rfft(x, z, out, reps):
    for _ in range(reps):
        rfft_rows(x, 0, M, z, out, 0)


@numba.njit(fastmath={"contract"})
def _fma_chains(n, c, d):
    """16 independent chains of a <- a c + d: the core's multiply-add throughput."""
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = a8 = a9 = a10 = a11 = a12 = a13 = a14 = a15 = 1.0
    for _ in range(n):
        a0 = a0 * c + d
        a1 = a1 * c + d
        a2 = a2 * c + d
        a3 = a3 * c + d
        a4 = a4 * c + d
        a5 = a5 * c + d
        a6 = a6 * c + d
        a7 = a7 * c + d
        a8 = a8 * c + d
        a9 = a9 * c + d
        a10 = a10 * c + d
        a11 = a11 * c + d
        a12 = a12 * c + d
        a13 = a13 * c + d
        a14 = a14 * c + d
        a15 = a15 * c + d
    return a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7 + a8 + a9 + a10 + a11 + a12 + a13 + a14 + a15


@numba.njit(fastmath=config.FASTMATH)
def _head_passes(head, hist, n_taps, out, reps):
    for r in range(reps):
        head_pass(head, 0, hist, (r * 8) & 1023, n_taps, out, 0)


def _seconds(fn, *args) -> float:
    t = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t


def main() -> int:
    rng = np.random.default_rng(0)
    x1 = rng.standard_normal(2 * M)
    z1 = np.zeros((2, M))
    o1 = np.zeros((2, M + 1))
    lanes = {}
    for L in LANE_COUNTS:
        x = np.ascontiguousarray(np.repeat(x1[:, None], L, axis=1).ravel())
        bufs = [np.zeros(M * L) for _ in range(4)]
        run = lane_rfft(L)
        run(x, *bufs, 1)
        _cell_rfft(x1, z1, o1, 1)
        spec = bufs[2][:M * L].reshape(M, L)[1:, 0] + 1j * bufs[3].reshape(M, L)[1:, 0]
        assert np.allclose(spec, o1[0, 1:M] + 1j * o1[1, 1:M], rtol=0, atol=1e-12), L
        lanes[L] = (run, x, bufs)
    head = rng.standard_normal(256)
    hist = rng.standard_normal(4096)
    out = np.zeros(8)
    _fma_chains(10, 0.9, 0.1)
    _head_passes(head, hist, 209, out, 10)
    reps = 4000
    rounds: dict[str, list[float]] = {}
    for _ in range(ROUNDS):
        cell = _seconds(_cell_rfft, x1, z1, o1, reps) / reps * 1e9
        rounds.setdefault("cell_fft_ns", []).append(cell)
        for L, (run, x, bufs) in lanes.items():
            per_lane = _seconds(run, x, *bufs, reps // L) / (reps // L) / L * 1e9
            rounds.setdefault(f"lane_fft_ns_L{L}", []).append(per_lane)
            rounds.setdefault(f"lane_fft_gain_L{L}", []).append(cell / per_lane)
        n = 4_000_000
        fma = _seconds(_fma_chains, n, 0.999, 1e-9) / (16 * n) / 4 * 1e9
        hp = _seconds(_head_passes, head, hist, 209, out, 50_000) / (50_000 * 209 * 8) * 1e9
        rounds.setdefault("fma_peak_ns_per_mac", []).append(fma)
        rounds.setdefault("head_pass_ns_per_mac", []).append(hp)
        rounds.setdefault("head_pass_peak_fraction", []).append(fma / hp)
    figures = {k: round(float(np.median(v)), 4) for k, v in rounds.items()}
    figures["rounds"] = ROUNDS
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
