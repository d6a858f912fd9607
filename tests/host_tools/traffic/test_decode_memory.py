"""Decode keeps nothing of a chunk once its samples are written: memory does not grow with the log."""

import gc
import weakref

import numpy as np

from host_tools.contract.dbc import load_database
from host_tools.contract.layouts import database_layouts
from host_tools.traffic.decode.imu import IMU_FORMATS, ImuAssembler
from tests.helpers.synth_frames import imu_payloads


def _chunk(layouts, fmt, counters):
    """The decoded columns of the IMU messages of ``fmt`` for ``counters``, as the decoder adds them."""
    payloads = imu_payloads(counters, fmt)
    by_name = {layout.name: layout for layout in layouts.values()}
    tables = {}
    for name in IMU_FORMATS[fmt]:
        table = by_name[name].decode(payloads[name])
        table["time_s"] = (counters + 1) / 200.0
        tables[name] = table
    return tables


def test_the_assembler_holds_no_array_of_a_chunk_it_has_handed_on():
    layouts = database_layouts(load_database())
    by_name = {layout.name: layout for layout in layouts.values()}
    for fmt in IMU_FORMATS:
        imu = ImuAssembler(fmt, by_name)
        refs = []
        for first in (0, 1000, 2000):
            counters = np.arange(first, first + 1000, dtype=np.int64)
            for name, table in _chunk(layouts, fmt, counters).items():
                full = counters.copy()
                refs.append(weakref.ref(full))
                imu.add(name, full, table)
                del full
            batches = imu.take(final=True)
            assert sum(len(columns["imu_sample_counter"]) for columns in batches) == 1000
            del batches
        gc.collect()
        assert [r for r in refs if r() is not None] == [], fmt
