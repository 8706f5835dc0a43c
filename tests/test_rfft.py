"""The block updates' real FFTs (bowsim_core.model.rfft) against numpy.fft, and their limits."""

import numpy as np
import pytest

from bowsim_core.model.fftconv import build_bank
from bowsim_core.model.rfft import MAX_HALF, MIN_HALF, irfft_rows, rfft_rows

HALVES = [MIN_HALF << k for k in range((MAX_HALF // MIN_HALF).bit_length())]
EPS = np.finfo(float).eps


def test_sizes_cover_every_block_the_cost_model_picks():
    from bowsim_core.model.fftconv import _NS_BLOCK

    assert HALVES[0] == MIN_HALF and HALVES[-1] == MAX_HALF
    assert set(_NS_BLOCK) <= set(HALVES)


@pytest.mark.parametrize("m", HALVES)
def test_forward_matches_numpy_rfft(m):
    rng = np.random.default_rng(m)
    x = rng.standard_normal(2 * m + 7)
    out = np.full((2, m + 4), np.nan)
    rfft_rows(x, 5, m, np.empty((2, m)), out, 2)
    X = np.fft.rfft(x[5:5 + 2 * m])
    got = out[0, 2:m + 3] + 1j * out[1, 2:m + 3]
    # a few ulp of the spectrum's scale; a wrong twiddle or permutation is O(1)
    assert np.abs(got - X).max() <= 8 * EPS * np.abs(X).max()
    assert np.isnan(out[:, :2]).all() and np.isnan(out[:, m + 3:]).all()  # nothing else written


@pytest.mark.parametrize("m", HALVES)
def test_inverse_second_half_matches_numpy_irfft(m):
    rng = np.random.default_rng(m + 1)
    X = np.fft.rfft(rng.standard_normal(2 * m))
    X[1:-1] += 1e-3 * (rng.standard_normal(m - 1) + 1j * rng.standard_normal(m - 1))
    y = np.full(m + 3, np.nan)
    irfft_rows(np.stack([X.real, X.imag]), m, np.empty((2, m)), y, 1, m // 2)
    ref = np.fft.irfft(X, 2 * m)
    assert np.abs(y[1:m + 1] - ref[m:]).max() <= 8 * EPS * np.abs(ref).max()
    assert np.isnan(y[0]) and np.isnan(y[m + 1:]).all()


def test_round_trip_whole_inverse():
    m = 256
    x = np.random.default_rng(7).standard_normal(2 * m)
    spec = np.empty((2, m + 1))
    z = np.empty((2, m))
    rfft_rows(x, 0, m, z, spec, 0)
    y = np.empty(2 * m)
    irfft_rows(spec, m, z, y, 0, 0)
    assert np.abs(y - x).max() <= 8 * EPS * np.abs(x).max()


@pytest.mark.parametrize("block", [2, 24, 2 * MAX_HALF])
def test_bank_rejects_blocks_the_transforms_do_not_have(block):
    kernel = np.ones(6 * MAX_HALF)
    with pytest.raises(ValueError, match=rf"FFT block size = {block} must be a power of 2 in "
                                         rf"\[{MIN_HALF}, {MAX_HALF}\]"):
        build_bank([(0, 1, kernel)], 1, block_override=block)
