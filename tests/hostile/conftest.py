"""Fixtures of the hostile suite: real recordings of the emulator, made once per session."""

from __future__ import annotations

import pytest

from tests.hostile.corpus import record_bases
from tests.hostile.harness import run_host


@pytest.fixture(scope="session")
def bases(tmp_path_factory):
    """{"classic.blf": path, "classic.log": ..., "fd.blf": ...}: 4 s of OPT8, every log format."""
    return record_bases(tmp_path_factory.mktemp("bases"))


@pytest.fixture(scope="session")
def decoded_base(bases, tmp_path_factory):
    """The clean classic recording decoded once (an earlier good result the attacks must not touch)."""
    decoded = tmp_path_factory.mktemp("decoded") / "decoded.npz"
    assert run_host(["decode", bases["classic.blf"], "-o", decoded]).status == 0
    return decoded
