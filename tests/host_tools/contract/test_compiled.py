"""contract.compiled: the DBC compiled for decoding equals what cantools gives, survives
its JSON cache, and a bad DBC is refused each time (never cached)."""

import numpy as np
import pytest

from host_tools.contract.compiled import CompiledDbc, compiled_dbc
from host_tools.contract.dbc import DEFAULT_DBC_PATH, load_database, load_user_database
from host_tools.contract.layouts import database_layouts
from host_tools.exceptions import UsageError
from host_tools.traffic.decode.decoder import decode_log
from tests.helpers.synth_frames import imu_stream


def test_compiled_dbc_is_cantools_layouts_and_survives_its_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RINS_CACHE_DIR", str(tmp_path / "cache"))
    db = load_database()
    direct = CompiledDbc.from_database(db)
    assert direct.layouts == database_layouts(db)
    assert [m.name for m in direct.messages] == [m.name for m in db.messages] and direct.version == db.version
    first = compiled_dbc(DEFAULT_DBC_PATH, load_user_database)            # compiled and written
    assert len(list((tmp_path / "cache").glob("dbc-*.json"))) == 1
    calls = []
    again = compiled_dbc(DEFAULT_DBC_PATH, lambda path: calls.append(path))   # read back: no cantools
    assert first == again == direct and calls == []
    entry = next((tmp_path / "cache").glob("dbc-*.json"))
    entry.write_text("{not json")                                            # damaged: compiled again
    assert compiled_dbc(DEFAULT_DBC_PATH, load_user_database) == direct


def test_a_bad_dbc_is_refused_every_time(tmp_path, monkeypatch):
    monkeypatch.setenv("RINS_CACHE_DIR", str(tmp_path / "cache"))
    bad = tmp_path / "bad.dbc"
    bad.write_text("VERSION \"1.0\"\nBO_ nonsense\n")
    for _ in range(2):
        with pytest.raises(UsageError, match="not a usable DBC"):
            compiled_dbc(bad, load_user_database)
    with pytest.raises(UsageError, match="no such DBC file"):
        compiled_dbc(tmp_path / "missing.dbc", load_user_database)
    assert not list((tmp_path / "cache").glob("dbc-*.json"))


def test_decode_with_the_compiled_dbc_equals_decode_with_cantools(tmp_path):
    import can

    log = tmp_path / "run.blf"
    with can.Logger(log) as writer:
        for msg in imu_stream(300, "fd"):
            writer.on_message_received(msg)
    decode_log(log, tmp_path / "a.npz", load_database())
    decode_log(log, tmp_path / "b.npz", CompiledDbc.from_database(load_database()))
    a, b = np.load(tmp_path / "a.npz"), np.load(tmp_path / "b.npz")
    assert a.files == b.files
    for key in a.files:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
