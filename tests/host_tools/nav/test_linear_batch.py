"""The linear model vectorised over realisations equals the linear model run on each one."""

from __future__ import annotations

import numpy as np

from firmware_sim.config import statistical_config_from_dict
from host_tools.emulation import seam
from host_tools.nav.linear_batch import LinearBasis, error_terms, realisation_states
from host_tools.nav.navigate import run_linear

RATE_HZ = 50
DURATION_S = 1200.0
STAT = statistical_config_from_dict({
    "site": {"latitude_deg": 45.0, "heading_deg": 30.0},
    "errors": {"gyro": {"bias_dph_sigma": 0.01, "scale_factor_ppm_sigma": 10.0, "misalignment_arcsec_sigma": 10.0},
               "accel": {"bias_ug_sigma": 50.0, "scale_factor_ppm_sigma": 10.0,
                         "misalignment_arcsec_sigma": 10.0}}})


def test_basis_times_terms_equals_the_linear_model_of_each_realisation():
    sequence = seam.sequence_steps("OPT16")
    realised = [seam.realise(STAT, seed, RATE_HZ) for seed in (3, 4, 5)]
    terms = np.array([error_terms(errors) for _, errors in realised])
    basis, times, states = None, [], []
    for counter, outer, inner in seam.encoder_angle_chunks(STAT.nominal, sequence, DURATION_S,
                                                           chunk_samples=7000, rate_hz=RATE_HZ):
        if basis is None:
            basis = LinearBasis(realised[0][1].site, RATE_HZ, 10.0, outer[0], inner[0])
            counter, outer, inner = counter[1:], outer[1:], inner[1:]
        t, X = basis.step(counter, outer, inner)
        times.append(t)
        states.append(realisation_states(X, terms))
    time_s, x = np.concatenate(times), np.concatenate(states, axis=1)
    for r, (config, errors) in enumerate(realised):
        chunks = seam.simulated_chunks(config, sequence, DURATION_S, seed=1, rate_hz=RATE_HZ)
        single = run_linear(chunks, RATE_HZ, errors, output_interval_s=10.0)
        assert np.array_equal(single.time_s, time_s)
        scale = np.abs(single.dpos_m).max()
        assert scale > 10.0                                  # the errors do move the position
        assert np.abs(x[r, :, 6:8] - single.dpos_m).max() < 1e-9 * scale
        assert np.abs(x[r, :, 0:3] - single.phi_rad).max() < 1e-9 * np.abs(single.phi_rad).max()
