"""The convolver bank's direct sums (`bowsim_core.model.headpass`, `fftconv._arrival`) against
numpy: the 8-output pass, the 8-tap near sum, and whole convolvers of every head layout."""

import numpy as np
import pytest

from bowsim_core.model.fftconv import C_FAR, C_HEAD_LEN, _arrival, _push, build_bank
from bowsim_core.model.headpass import LANES, head_pass, near_sum
from tests.conftest import bank_step_start


@pytest.mark.parametrize("n", [0, 1, 3, 4, 5, 37, 209])
def test_head_pass_is_eight_sliding_dot_products(n):
    rng = np.random.default_rng(n)
    head, hist = rng.standard_normal(n + 13), rng.standard_normal(n + 40)
    hs, xs = 5, 11
    out = np.full(LANES + 3, np.nan)
    head_pass(head, hs, hist, xs, n, out, 2)
    want = [head[hs:hs + n] @ hist[xs + i:xs + i + n] for i in range(LANES)]
    np.testing.assert_allclose(out[2:2 + LANES], want, rtol=1e-13, atol=1e-13)
    assert np.isnan(out[:2]).all() and np.isnan(out[2 + LANES:]).all()  # nothing else written


def test_near_sum_is_an_eight_tap_dot_product():
    rng = np.random.default_rng(1)
    head, hist = rng.standard_normal(30), rng.standard_normal(30)
    got = near_sum(head, 3, hist, 17)
    assert got == pytest.approx(head[3:3 + LANES] @ hist[17:17 + LANES], rel=1e-14)


# (offset, taps): heads entirely near (o + taps <= LANES), split at LANES, starting at it,
# entirely far, and no head at all (every lag in the FFT tail)
LAYOUTS = [(1, 1), (1, 5), (3, 5), (1, 8), (2, 200), (7, 2), (8, 30), (9, 1), (19, 300),
           (130, 400), (4, 900)]


@pytest.mark.parametrize("block", [None, 0, 16, 64])
def test_bank_arrivals_equal_direct_convolution(block):
    """Every convolver's output at every step is sum_j r[j] d[n - j] over the departures so
    far, from a run that starts (and its head blocks) at step 0, with 1e-12 relative."""
    rng = np.random.default_rng(7)
    specs = [(c, o, rng.standard_normal(m) * 0.9 ** np.arange(m) / 4)
             for c, (o, m) in enumerate(LAYOUTS)]
    bank = build_bank(specs, len(specs), block_override=block)
    near = bank.ci[:, C_HEAD_LEN] - bank.ci[:, C_FAR]
    assert {int(k) for k in near} >= {0, 1, 5, 7}  # every near layout
    assert (bank.ci[:, C_FAR] > 0).any()  # and far heads
    n_steps = 1500
    d = np.zeros((len(specs), n_steps))
    got = np.zeros_like(d)
    for n in range(n_steps):
        bank_step_start(bank, n)
        for c in range(len(specs)):
            got[c, n] = _arrival(bank.ci, bank.head, bank.outbuf, bank.hsum, bank.hist,
                                 bank.nh, c, n)
            # a departure that feeds back (like the string's), so errors would propagate
            d[c, n] = 0.5 * np.tanh(got[c, n]) + rng.standard_normal()
            _push(bank.hist, bank.nh, c, n, d[c, n])
    for c, (_, o, kernel) in enumerate(specs):
        r = np.concatenate([np.zeros(o), kernel])
        want = np.convolve(d[c], r)[:n_steps]
        np.testing.assert_allclose(got[c], want, rtol=0, atol=1e-12 * np.abs(want).max(),
                                   err_msg=f"convolver {c}, offset {o}, {kernel.size} taps")
