"""The simulation clock: tick sizes, absolute deadlines, catching up (no timing claims)."""

import threading
import time

import pytest

from firmware_sim.clock import SimClock, samples_per_tick


@pytest.mark.parametrize("rate_hz,speed,expected", [
    (200, 1.0, 1), (1000, 1.0, 5), (100, 1.0, 1), (300, 1.0, 2),      # about 5 ms of wall time
    (200, 4.0, 4), (200, 1000.0, 10),                                  # at most 50 ms of sim time
    (200, None, 20), (1000, None, 100),                                # 0.1 s at full speed
])
def test_samples_per_tick(rate_hz, speed, expected):
    assert samples_per_tick(rate_hz, speed) == expected


def test_deadlines_are_absolute_and_scaled_by_speed():
    clock = SimClock(4.0)
    clock.start(sim_t0_s=10.0)
    wall0 = clock.deadline(10.0)
    assert clock.deadline(10.0 + 8.0) == pytest.approx(wall0 + 2.0, abs=1e-12)
    assert clock.deadline(10.0 + 4e6) == pytest.approx(wall0 + 1e6, abs=1e-6)   # k * tick, no accumulation


def test_unpaced_never_waits_and_records_nothing():
    clock = SimClock(None)
    clock.start()
    clock.wait_until(1e9, threading.Event())
    assert len(clock.lateness_s) == 0 and clock.ticks_due(0.0, 0.1, 20) == 1


def test_a_stop_event_ends_the_wait():
    clock = SimClock(1.0)
    clock.start()
    stop = threading.Event()
    stop.set()
    t0 = time.perf_counter()
    clock.wait_until(3600.0, stop)
    assert time.perf_counter() - t0 < 60.0 and len(clock.lateness_s) == 0


def test_behind_schedule_plans_the_due_ticks_together_and_records_each_deadline():
    clock = SimClock(1.0)
    clock.start()
    time.sleep(0.06)                                   # at least 11 ticks of 5 ms are due now
    due = clock.ticks_due(0.0, 0.005, 20)
    assert 10 <= due <= 20
    assert clock.ticks_due(0.0, 0.005, 3) == 3
    clock.wait_until(due * 0.005, threading.Event(), missed_s=[i * 0.005 for i in range(1, due)])
    late = list(clock.lateness_s)
    assert len(late) == due and late == sorted(late, reverse=True) and late[0] > late[-1]


def test_speed_must_be_positive():
    with pytest.raises(ValueError):
        SimClock(0.0)
