"""Tests of firmware_sim.quantize: carried remainder, saturation, chunking."""

import numpy as np
import pytest

from firmware_sim.quantize import IncrementQuantizer

CLASSIC_THETA = (2e-8, 21)   # DBC ImuClassic* dTheta: 2e-8 rad, 21-bit signed
FD_VEL = (1e-9, 32)          # DBC ImuFd dVel*: 1e-9 m/s, 32-bit signed


def reference_quantize(x_lsb, raw_min, raw_max):
    """Sample-by-sample definition of the module docstring, in plain Python."""
    carry = [0.0] * x_lsb.shape[1]
    raw = np.zeros(x_lsb.shape, dtype=np.int64)
    sat = np.zeros(x_lsb.shape, dtype=bool)
    for k, row in enumerate(x_lsb):
        for i, x in enumerate(row):
            total = x + carry[i]
            u = int(np.rint(total))
            carry[i] = total - u
            raw[k, i] = min(max(u, raw_min), raw_max)
            sat[k, i] = raw[k, i] != u
    return raw, sat


def test_range_of_the_dbc_signals():
    q = IncrementQuantizer(*CLASSIC_THETA)
    assert (q.raw_min, q.raw_max) == (-(1 << 20), (1 << 20) - 1)
    assert q.raw_max * q.lsb == pytest.approx(0.0209715, abs=1e-7)   # DBC maximum
    q = IncrementQuantizer(*FD_VEL)
    assert (q.raw_min, q.raw_max) == (-(1 << 31), (1 << 31) - 1)


def test_matches_the_sample_by_sample_definition_including_saturation():
    rng = np.random.default_rng(5)
    q = IncrementQuantizer(*CLASSIC_THETA)
    span = 1.05 * (q.raw_max + 1)
    x_lsb = rng.uniform(-span, span, size=(20000, 3))
    x_lsb[::7] = rng.uniform(-3.0, 3.0, size=x_lsb[::7].shape)  # small values too
    raw, sat = q.quantize(x_lsb * q.lsb)
    ref_raw, ref_sat = reference_quantize(x_lsb * q.lsb / q.lsb, q.raw_min, q.raw_max)
    np.testing.assert_array_equal(raw, ref_raw)
    np.testing.assert_array_equal(sat, ref_sat)
    assert 0.02 < sat.mean() < 0.08  # about 5 % of the samples are beyond the range
    assert raw.dtype == np.int64 and sat.dtype == bool


@pytest.mark.parametrize("n", [1_000_000, pytest.param(6_000_000, marks=pytest.mark.slow)])
def test_running_sum_tracks_true_integral_over_millions_of_samples(n):
    """Millions of samples up to and beyond the range: raw and flags equal an exact integer
    reference, and |sum raw + lost excess - sum true| <= 0.5 LSB at every sample.

    The true values are K / 1024 LSB with integer K (the first odd, the rest even, so that
    no running sum is ever a tie at half an LSB); then the carried quantiser is exactly
    u_k = Q_k - Q_k-1 with Q_k = floor(S_k / 1024 + 1/2), S_k = K_1 + ... + K_k.
    """
    rng = np.random.default_rng(11)
    q = IncrementQuantizer(*CLASSIC_THETA)
    half_range = int(q.raw_max) * 512                              # K / 2 up to the range
    k = 2 * rng.integers(-half_range, half_range, size=(n, 3))
    k[: n // 2] = 2 * (k[: n // 2] // 8192)                        # half the run small values
    beyond = k[n // 2 :: 97]                                       # about 0.5 % beyond the range
    k[n // 2 :: 97] = np.where(beyond < 0, -1, 1) * 2 * rng.integers(half_range, 2 * half_range,
                                                                     size=beyond.shape)
    k[0] += 1
    s_cum = np.cumsum(k, axis=0)                                  # exact, in 1/1024 LSB
    q_cum = (s_cum + 512) // 1024
    u = np.diff(q_cum, axis=0, prepend=np.zeros((1, 3), dtype=np.int64))
    want_raw = np.clip(u, q.raw_min, q.raw_max)
    got_raw, got_sat = [], []
    for start in range(0, n, 250_000):                           # the carry crosses calls
        raw, sat = q.quantize(k[start:start + 250_000] * (q.lsb / 1024))
        got_raw.append(raw)
        got_sat.append(sat)
    got_raw, got_sat = np.concatenate(got_raw), np.concatenate(got_sat)
    np.testing.assert_array_equal(got_raw, want_raw)
    np.testing.assert_array_equal(got_sat, u != want_raw)
    assert 0.002 < got_sat.mean() < 0.01                          # some samples saturate
    excess = np.cumsum(u - got_raw, axis=0)
    err = np.cumsum(got_raw, axis=0) + excess - s_cum / 1024
    assert np.abs(err).max() <= 0.5
    assert np.abs(err).max() > 0.49                               # the bound is reached


def test_saturated_sample_is_clipped_flagged_and_its_excess_not_carried():
    q = IncrementQuantizer(*CLASSIC_THETA)
    lsb = q.lsb
    values = np.array([[q.raw_max + 10.3, q.raw_min - 7.25, 2.0],
                       [0.0, 0.0, 0.0],
                       [0.3, -0.3, 0.0]]) * lsb
    raw, sat = q.quantize(values)
    np.testing.assert_array_equal(raw[0], [q.raw_max, q.raw_min, 2])
    np.testing.assert_array_equal(sat[0], [True, True, False])
    np.testing.assert_array_equal(raw[1], [0, 0, 0])     # excess (10, -7) lost
    np.testing.assert_array_equal(raw[2], [1, -1, 0])    # sub-LSB remainder (0.3, -0.25) kept
    assert not sat[1:].any()


def test_chunking_does_not_change_the_output():
    rng = np.random.default_rng(3)
    values = rng.normal(0.0, 40.0, size=(100_000, 3)) * 1e-9
    whole_raw, whole_sat = IncrementQuantizer(*FD_VEL).quantize(values)
    q = IncrementQuantizer(*FD_VEL)
    parts, start = [], 0
    for size in rng.integers(1, 5000, size=200):
        parts.append(q.quantize(values[start:start + size])[0])
        start += size
    parts.append(q.quantize(values[start:])[0])
    np.testing.assert_array_equal(np.concatenate(parts), whole_raw)
    assert not whole_sat.any()


def test_carry_keeps_a_constant_sub_lsb_rate():
    """0.3 LSB per sample gives 3 counts every 10 samples, none lost."""
    q = IncrementQuantizer(*CLASSIC_THETA)
    raw, _ = q.quantize(np.full((1000, 1), 0.3 * q.lsb))
    assert raw.sum() == 300
    assert set(np.unique(raw)) == {0, 1}


def test_bad_input():
    with pytest.raises(ValueError, match="lsb"):
        IncrementQuantizer(0.0, 21)
    with pytest.raises(ValueError, match="raw_bits"):
        IncrementQuantizer(1e-8, 1)
    q = IncrementQuantizer(*CLASSIC_THETA)
    with pytest.raises(ValueError, match="finite"):
        q.quantize(np.array([[np.nan, 0.0, 0.0]]))
    q.quantize(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="shape"):
        q.quantize(np.zeros((2, 2)))
