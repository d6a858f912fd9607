"""host_tools.device.observer: device clock from the IMU sample counter, state segments, faults."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from host_tools.contract.dbc import load_database
from host_tools.device.observer import DeviceClock, DeviceObserver, StateTimeline
from tests.helpers.synth_frames import encoded_frame, imu_stream


def _status(state="RUNNING", phase="DWELL", motion="NONE", step=0, attitude="A", **faults):
    signals = {"State": state, "Phase": phase, "Motion": motion, "StepIndex": step, "Attitude": attitude,
               "SequenceId": "OPT8", "FaultWatchdog": 0, "FaultTravelLimit": 0, "FaultImuSaturation": 0,
               "FaultTxFailure": 0, "FaultBusOff": 0}
    signals.update(faults)
    return signals


def test_clock_unwraps_the_12_bit_classic_counter_against_the_full_counter():
    clock = DeviceClock()
    clock.on_classic_counter(5, 0.0)
    assert clock.time_s is None                      # a 12-bit counter alone cannot be placed
    clock.on_full_counter(4095, 0.0, rate_hz=200)
    clock.on_classic_counter(0, 0.005)               # wrapped: sample 4096
    clock.on_classic_counter(3, 0.020)               # sample 4099
    assert clock.sample_counter == 4099
    assert clock.time_s == 4099 / 200
    clock.on_classic_counter(1, 0.021)               # late, older sample: time never moves back
    assert clock.sample_counter == 4099


def test_clock_speed_ratio_is_device_time_over_wall_time():
    clock = DeviceClock()
    clock.on_full_counter(0, 10.0, rate_hz=100)
    clock.on_full_counter(1000, 11.0)                # 10 s of device time in 1 s of wall time
    assert clock.device_span_s() == 10.0
    assert clock.speed_ratio() == 10.0


def test_segments_change_on_state_phase_motion_or_step_and_end_at_the_next_one():
    tl = StateTimeline()
    tl.add_status(_status("IDLE", "HOLD"), 0.0, 0.0)
    tl.add_status(_status("IDLE", "HOLD"), 0.1, 0.1)
    tl.add_status(_status("RUNNING", "ROTATING", "Az+", 0), 0.2, 0.2)
    tl.add_status(_status("RUNNING", "ROTATING", "Az+", 0), 0.3, 1.2)
    tl.add_status(_status("RUNNING", "DWELL", "NONE", 0, "D"), 0.4, 2.2)
    tl.add_status(_status("RUNNING", "ROTATING", "Dz-", 1, "D"), 0.5, 3.2)
    tl.add_status(_status("STOPPING", "ROTATING", "Dz-", 1, "D"), 0.6, 4.2)
    tl.add_status(_status("IDLE", "HOLD", "NONE", 1, "A"), 0.7, 5.2)
    assert [(s.state, s.phase, s.motion) for s in tl.segments] == [
        ("IDLE", "HOLD", None), ("RUNNING", "ROTATING", "Az+"), ("RUNNING", "DWELL", None),
        ("RUNNING", "ROTATING", "Dz-"), ("STOPPING", "ROTATING", "Dz-"), ("IDLE", "HOLD", None),
    ]
    az, = [m for m in tl.motions() if m.motion == "Az+"]
    assert (az.start_s, az.end_s) == (0.2, 2.2)      # ends where the dwell's first status is
    dwell, = tl.dwells()
    assert dwell.duration_s == 1.0 and dwell.attitude == "D"
    assert tl.state == "IDLE"
    assert "Az+" in "\n".join(tl.format_lines())


def test_faults_are_recorded_as_they_rise_and_clear():
    tl = StateTimeline()
    tl.add_status(_status(), 0.0, 1.0)
    tl.add_status(_status("FAULT", "HOLD", FaultWatchdog=1), 0.1, 2.0)
    tl.add_status(_status("FAULT", "HOLD", FaultWatchdog=1), 0.2, 3.0)
    tl.add_status(_status("IDLE", "HOLD"), 0.3, 4.0)
    assert [(e.fault, e.active, e.time_s) for e in tl.faults] == [("FaultWatchdog", True, 2.0),
                                                                  ("FaultWatchdog", False, 4.0)]
    assert tl.faults_seen() == ["FaultWatchdog"]


def test_observer_places_status_at_the_latest_imu_sample_and_ignores_corrupt_frames():
    obs = DeviceObserver(load_database())
    for msg in imu_stream(40, "classic", rate_hz=200, first=1000, sync_every=20):
        obs.on_message(msg)
    assert obs.clock.sample_counter == 1039
    obs.on_message(encoded_frame("DeviceStatus", {"State": "RUNNING", "Phase": "DWELL", "Motion": "NONE"}, 0, 5.0))
    bad = encoded_frame("DeviceStatus", {"State": "FAULT", "Phase": "HOLD", "Motion": "NONE"}, 1, 5.1)
    bad.data[0] ^= 0xFF
    obs.on_message(bad)
    assert [s.state for s in obs.timeline.segments] == ["RUNNING"]
    assert obs.timeline.segments[0].start_s == 1039 / 200


_FULL_STEPS = st.one_of(st.just(1), st.integers(0, 3), st.integers(-3, 3), st.integers(-200, -100),
                       st.sampled_from([-127, -128, -129]), st.integers(-20_000, 20_000))
_CLASSIC_STEPS = st.one_of(st.just(1), st.integers(-5, 5), st.sampled_from([2047, 2048, 2049]), st.integers(0, 4095))


@settings(max_examples=600, deadline=None)
@given(st.lists(st.lists(st.one_of(st.tuples(st.just("full"), _FULL_STEPS, st.sampled_from([0, 100, 200])),
                                   st.tuples(st.just("classic"), _CLASSIC_STEPS, st.just(0))), max_size=60),
                max_size=5),
       st.integers(0, 20_000), st.integers(0, 4095), st.sampled_from([1024, 3]), st.booleans())
def test_counters_in_numpy_passes_move_the_clock_as_one_by_one(runs, full, low, window, started):
    """on_counters against on_full_counter / on_classic_counter frame by frame, runs of both
    kinds mixed: full counters (ImuSync with its rate, ImuFd without) that step on, stand
    still, step back a little (older samples) or far (reboots), jump; classic ones that step
    on, stand still, step back and jump; classic ones before any full counter (ignored); the
    pass window full size and tiny (passes end mid-run); on a clock started or not."""
    from host_tools.device import observer

    saved = observer.STEADY_WINDOW
    observer.STEADY_WINDOW = window
    try:
        one, batch = DeviceClock(), DeviceClock()
        if started:
            one.on_full_counter(full, 0.0, 200)
            batch.on_full_counter(full, 0.0, 200)
            low = full % 4096
        k = 1
        for run in runs:
            kinds, counters, walls, rates = [], [], [], []
            for kind, step, rate in run:
                wall_s = 0.005 * k
                k += 1
                if kind == "full":
                    full = max(0, full + step)
                    low = full % 4096
                    one.on_full_counter(full, wall_s, rate or None)
                    counters.append(full)
                else:
                    low = (low + step) % 4096      # the step from the frame before
                    one.on_classic_counter(low, wall_s)
                    counters.append(low)
                kinds.append(kind == "full"), walls.append(wall_s), rates.append(rate)
            batch.on_counters(np.array(kinds, bool), np.array(counters, np.int64), np.array(walls),
                              np.array(rates, np.int64))
            assert vars(one) == vars(batch)
    finally:
        observer.STEADY_WINDOW = saved


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_blocks_move_the_clock_and_timeline_as_the_frames_one_by_one(data):
    """DeviceObserver.on_intact_frames (the counters between statuses in numpy passes; fed by
    inspect's TrafficStats in chunks of any size) against on_message per frame: classic
    and FD streams with ImuSync, DeviceStatus, corrupt frames, older samples, a reboot."""
    from host_tools.canbus.frames import FrameBlock
    from host_tools.traffic.inspect import TrafficStats

    fmt = data.draw(st.sampled_from(["classic", "fd"]))
    n = data.draw(st.integers(10, 400))
    frames = list(imu_stream(n, fmt, sync_every=data.draw(st.sampled_from([1, 3, 20])),
                             first=data.draw(st.sampled_from([0, 4000, 70_000]))))
    frames += [encoded_frame("DeviceStatus", _status(step=k // 3), k % 16, 0.02 * k + 0.001) for k in range(n // 4)]
    if data.draw(st.booleans()):
        frames += list(imu_stream(30, fmt, sync_every=7, t0=frames[-1].timestamp + 1.0))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    stream = []
    for msg in sorted(frames, key=lambda m: m.timestamp):
        r = rng.random()
        if r < 0.03:
            msg.data[rng.integers(len(msg.data))] ^= 1 << int(rng.integers(8))
        elif r < 0.06 and stream:
            stream.insert(max(0, len(stream) - int(rng.integers(1, 30))), msg)   # an older sample, late
            continue
        stream.append(msg)
    db = load_database()
    one = DeviceObserver(db)
    for msg in stream:
        one.on_message(msg)
    stats = TrafficStats(db, chunk_frames=data.draw(st.integers(1, 300)))
    stats.add_block(FrameBlock.from_messages(stream))
    batch = stats.report().observer
    assert vars(one.clock) == vars(batch.clock)
    assert (one.timeline.segments, one.timeline.faults, one.timeline.last_status) == \
        (batch.timeline.segments, batch.timeline.faults, batch.timeline.last_status)
