"""The fixed-beta probe output, computed per block after the step loop (spec §12).

The probe velocity is feed-forward and output only (`bowsim_core.model.simulator` module
docstring): v_p[n] = a[n] + sum_k P[k] d[n - o - k], the arrival from the probe's side plus
the departure toward x_p through the one-way filter P over 2|x_p - x_b| (offset o, taps P),
and the displacement its running integral y += h v_p from t = 0. The step loop records a and
d in the probe rows (`bowsim_core.model.kernel.F_PROBE_FIR`) and, at the end of the same call, turns
them into v_p and y in place (`_probe_fir` on the `ProbeStage` bundle), carrying the last
o + len(P) - 1 departures across blocks. Each output is summed
in the same order whatever the block, so streaming equals offline bit for bit.
"""

from __future__ import annotations

from collections import namedtuple

import numba
import numpy as np

from bowsim_core import jit_cache
from bowsim_core.model import config
from bowsim_core.model.headpass import LANES, head_pass

jit_cache.configure()  # before the first cached kernel

Probe = namedtuple("Probe", "rev tails rows")
"""A fixed-path probe filter as the step loop takes it (`bowsim_core.model.kernel`): its taps
reversed, the departures each probe carries across blocks (float64 [k, history]) and per
probe the (velocity row, displacement row, carried slot) (int64 [k, 3]); k = 0: none."""

@numba.njit(cache=True, fastmath=config.FASTMATH, nogil=True)
def _fir_lanes(rev, x, acc):
    """Compute acc[i] = sum_j rev[j] x[i + j], `LANES` outputs per `head_pass`.

    acc.size is a multiple of `LANES`; every output's taps are summed by the same code, so
    an output does not depend on where its block starts.
    """
    for i in range(0, acc.size, LANES):
        head_pass(rev, 0, x, i, rev.size, acc, i)


# nogil: a per-block entry point, run on a worker thread by the fast-mode ROS node
@numba.njit(cache=True, fastmath=config.FASTMATH, nogil=True)
def _probe_fir(rev, tail, v, d, h, y0):
    """Run one block of one probe in place: ``v`` becomes v_p and ``d`` the displacement y.

    ``v`` (arrivals a, m/s) becomes v_p and ``d`` (departures toward x_p, m/s) the displacement
    y (m) from ``y0``.

    ``rev`` is P reversed and ``tail`` the last o + len(P) - 1 departures before the block
    (updated in place): over the departures x extended in front by the tail,
    v_p[i] = a[i] + sum_j rev[j] x[i + j]. Every output goes through the same code
    (`_fir_lanes`, the block padded to a multiple of `LANES`), so its sum does not depend on
    where the block starts. Returns the last y.
    """
    t_len = tail.size
    n = v.size
    n_pad = -(-n // LANES) * LANES
    x = np.zeros(t_len + n_pad)
    for j in range(t_len):  # loops, not slice copies: no shape-check message to compile
        x[j] = tail[j]
    for j in range(n):
        x[t_len + j] = d[j]
    for j in range(t_len):
        tail[j] = x[n + j]
    acc = np.empty(n_pad)
    _fir_lanes(rev, x, acc)
    y = y0
    for i in range(n):
        v[i] += acc[i]
        y += h * v[i]
        d[i] = y
    return y


class ProbeStage:
    """The per-block probe filter of one fixed-beta model (module docstring).

    :param offset: first lag o of the one-way filter (samples, >= 1).
    :param kernel: its taps P (``kernel[k]`` at lag o + k).
    :param rows: triples (velocity row ``O_*``, displacement row ``O_*``, carried
        displacement slot ``S_*``) of the probes to process: X, and Y with dual polarisation.
    """

    def __init__(self, offset: int, kernel: np.ndarray, rows) -> None:
        self.rows = tuple(rows)
        self.history = int(offset) + kernel.size - 1
        """Departures before a block that its outputs read (o + len(P) - 1)."""
        self.bundle = Probe(rev=np.ascontiguousarray(np.asarray(kernel, np.float64)[::-1]),
                            tails=np.zeros((len(self.rows), self.history)),
                            rows=np.array(self.rows, np.int64).reshape(-1, 3))
        """The `Probe` the step loop runs."""

    def reset(self, histories) -> None:
        """Go back to t = 0 from the departures ``histories``.

        ``histories[r]`` holds the departures of row pair r at steps -history .. -1 (m/s; the
        §11 start).
        """
        for r, hist in enumerate(histories):
            self.bundle.tails[r] = hist
