"""Fixtures of the hostile suite: real recordings of the emulator, made once per session."""

from __future__ import annotations

import pytest

from tests.hostile.corpus import record_bases


@pytest.fixture(scope="session")
def bases(tmp_path_factory):
    """{"classic.blf": path, "classic.log": ..., "fd.blf": ...}: 4 s of OPT8, every log format."""
    return record_bases(tmp_path_factory.mktemp("bases"))
