"""rins-host nav on a real CAN log: emulator on a virtual bus -> BLF log -> nav (decoding it)."""

from __future__ import annotations

import numpy as np
import pytest

from host_tools.cli import main
from host_tools.emulation.cases import Case, run_case


@pytest.mark.slow
def test_nav_reads_a_log_and_its_decoded_file_alike(tmp_path, capsys, dbc_path):
    config = dbc_path.parent.parent / "config" / "errorfree.toml"
    result = run_case(Case("RINS OPT16", "OPT16", "opt16"), tmp_path, str(config), 120.0, fd=False, seed=1)
    from_log, from_npz = tmp_path / "log-nav.npz", tmp_path / "npz-nav.npz"
    assert main(["nav", str(result.log_path), "-o", str(from_log), "--errors", str(config), "--model", "all"]) == 0
    text = capsys.readouterr().out
    assert main(["nav", str(result.decoded_path), "-o", str(from_npz), "--errors", str(config), "--model", "all"]) == 0
    assert "strapdown:" in text and "gaps: none" in text
    with np.load(from_log) as a, np.load(from_npz) as b:
        assert np.array_equal(a["strapdown.dpos_m"], b["strapdown.dpos_m"])
        # error-free data, all models: sub-metre after two minutes (quantisation only)
        assert a["strapdown.horizontal_m"].max() < 0.1
        assert np.abs(a["linear.dpos_m"]).max() == 0.0
