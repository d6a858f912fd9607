"""The state machine: every transition, every reject reason, the watchdog, and the command
table (``states.COMMAND_TABLE``) against docs/firmware.md and against the answers in every state.

Driven directly on the simulation clock (no bus): rate 90 deg/s (a motion takes 2 s),
dwell 1 s, boot 0.5 s.
"""

import math
import re
from pathlib import Path

import can
import numpy as np
import pytest

from firmware_sim.config import GimbalConfig, WatchdogConfig
from firmware_sim.gimbal import MOTION_BY_NAME, Attitude
from firmware_sim.node import FirmwareNode
from firmware_sim.protocol import HOST_MESSAGES, MOTION_NONE, Command, HostFrame, Phase, State, upload_checksum
from firmware_sim.protocol import RejectReason as R
from firmware_sim.sequences import BUILTIN_SEQUENCES
from firmware_sim.states import COMMAND_TABLE, UPLOAD_RULE, Ack, GimbalController
from tests.helpers.bench_host import fast_config
from tests.helpers.channels import unique_channel

MOTION_S = 2.0
DWELL_S = 1.0
BOOT_S = 0.5


def make(timeout_s=1e6, **gimbal):
    cfg = GimbalConfig(**{"rate_dps": 90.0, "dwell_s": DWELL_S, **gimbal})
    return GimbalController(cfg, WatchdogConfig(heartbeat_timeout_s=timeout_s), boot_time_s=BOOT_S)


def idle(timeout_s=1e6, **gimbal):
    c = make(timeout_s, **gimbal)
    c.advance(BOOT_S)
    assert c.state == State.IDLE
    return c


def at(c, t):
    c.advance(t)
    return c


def cmd(c, code, seq=0, arg=0):
    return c.command(int(code), seq, arg)


def upload(c, text, start=None):
    motions = [MOTION_BY_NAME[t] for t in text.split()]
    start = motions[0].start if start is None else start
    assert c.upload_begin(len(motions), int(start)).accepted
    for i, m in enumerate(motions):
        assert c.upload_step(i, m.code).accepted
    return c.upload_commit(len(motions), upload_checksum(m.code for m in motions))


def angles_deg(c, t):
    a, b, *_ = c.trajectory.kinematics(np.array([t]))
    return math.degrees(a[0]), math.degrees(b[0])


# --- transitions ---------------------------------------------------------------------

def test_boot_timer_to_idle_at_attitude_a():
    c = make()
    assert c.state == State.BOOT
    at(c, BOOT_S - 1e-6)
    assert c.state == State.BOOT
    at(c, BOOT_S)
    assert (c.state, c.attitude, c.phase) == (State.IDLE, Attitude.A, Phase.HOLD)


def test_start_runs_steps_with_dwell_and_repeats_with_cycle_count():
    c = idle()
    t0 = c.now_s
    assert cmd(c, Command.START_SEQUENCE, 3).accepted          # FLIP_Z: Az+ Dz-
    s = c.status()
    assert (s.state, s.phase, s.motion, s.step_index, s.sequence_id, s.sequence_length) == \
        (State.RUNNING, Phase.ROTATING, MOTION_BY_NAME["Az+"].code, 0, 3, 2)
    at(c, t0 + MOTION_S + 0.1)
    s = c.status()
    assert (s.phase, s.attitude, s.motion, s.step_index) == (Phase.DWELL, Attitude.D, MOTION_NONE, 0)
    at(c, t0 + MOTION_S + DWELL_S + 0.1)
    s = c.status()
    assert (s.phase, s.attitude, s.motion, s.step_index) == (Phase.ROTATING, Attitude.D, MOTION_BY_NAME["Dz-"].code, 1)
    period = 2 * (MOTION_S + DWELL_S)
    at(c, t0 + period + 0.1)
    s = c.status()
    assert (s.step_index, s.cycle_count, s.attitude, s.phase) == (0, 1, Attitude.A, Phase.ROTATING)
    at(c, t0 + 5 * period + 0.1)
    assert c.status().cycle_count == 5
    # the trajectory lands exactly on the attitudes, and the motion starts at the dwell end
    assert angles_deg(c, t0 + MOTION_S) == pytest.approx((180.0, 0.0), abs=1e-9)
    assert angles_deg(c, t0 + MOTION_S + DWELL_S) == pytest.approx((180.0, 0.0), abs=1e-9)
    assert angles_deg(c, t0 + MOTION_S + DWELL_S + 1.0) == pytest.approx((90.0, 0.0), abs=1e-9)


def test_zero_dwell_chains_motions_back_to_back():
    c = idle(dwell_s=0.0)
    t0 = c.now_s
    assert cmd(c, Command.START_SEQUENCE, 1).accepted
    at(c, t0 + 8 * MOTION_S + 0.5)
    s = c.status()
    assert (s.cycle_count, s.step_index, s.phase) == (1, 0, Phase.ROTATING)
    assert angles_deg(c, t0 + 8 * MOTION_S) == pytest.approx((0.0, 720.0), abs=1e-9)  # OPT8 winds +720


def test_stop_while_rotating_finishes_the_motion_then_idle():
    c = idle()
    t0 = c.now_s
    cmd(c, Command.START_SEQUENCE, 1)
    at(c, t0 + 0.5)
    assert cmd(c, Command.STOP).accepted
    assert (c.state, c.phase) == (State.STOPPING, Phase.ROTATING)
    assert cmd(c, Command.STOP).accepted and c.state == State.STOPPING   # idempotent
    at(c, t0 + MOTION_S - 0.01)
    assert c.state == State.STOPPING
    at(c, t0 + MOTION_S)
    assert (c.state, c.phase, c.attitude) == (State.IDLE, Phase.HOLD, Attitude.D)
    at(c, t0 + 10)
    assert angles_deg(c, t0 + 10) == pytest.approx((180.0, 0.0), abs=1e-9)


def test_stop_while_dwelling_is_idle_at_once_and_a_new_start_begins_now():
    c = idle()
    t0 = c.now_s
    cmd(c, Command.START_SEQUENCE, 3)
    at(c, t0 + MOTION_S + 0.25)
    assert cmd(c, Command.STOP).accepted
    assert (c.state, c.phase) == (State.IDLE, Phase.HOLD)
    at(c, t0 + 5)
    assert cmd(c, Command.HOME).accepted and c.state == State.HOMING
    at(c, t0 + 5 + MOTION_S / 2)
    assert angles_deg(c, t0 + 5 + MOTION_S / 2) == pytest.approx((90.0, 0.0), abs=1e-9)


def test_stop_in_idle_is_accepted_and_changes_nothing():
    c = idle()
    before = c.status()
    assert cmd(c, Command.STOP).accepted
    assert c.status() == before


def test_home_from_c_takes_two_motions_then_idle_at_a():
    c = idle(dwell_s=0.0)
    assert upload(c, "Az+ Dx+ Cx- Dz-").accepted
    t0 = c.now_s
    cmd(c, Command.START_SEQUENCE, 0)
    at(c, t0 + 1.5 * MOTION_S)              # rotating Dx+ (step 1)
    assert cmd(c, Command.STOP).accepted
    at(c, t0 + 2 * MOTION_S)                # Dx+ finished: at C
    assert (c.state, c.attitude) == (State.IDLE, Attitude.C)
    t1 = c.now_s
    assert cmd(c, Command.HOME).accepted
    assert c.state == State.HOMING and c.phase == Phase.ROTATING
    at(c, t1 + MOTION_S + 0.1)
    assert c.state == State.HOMING and c.attitude == Attitude.B   # outer first
    at(c, t1 + 2 * MOTION_S)
    assert (c.state, c.attitude) == (State.IDLE, Attitude.A)
    assert angles_deg(c, t1 + 2 * MOTION_S) == pytest.approx((0.0, 0.0), abs=1e-9)


def test_home_at_a_is_accepted_and_stays_idle():
    c = idle()
    assert cmd(c, Command.HOME).accepted
    assert c.state == State.IDLE


def test_home_unwinds_an_axis_with_a_travel_limit():
    c = idle(dwell_s=0.0, outer_travel_limit_deg=720.0)
    assert upload(c, "Az+ Dz+ Az+ Dz+ Az- Dz- Az- Dz-").accepted
    t0 = c.now_s
    cmd(c, Command.START_SEQUENCE, 0)
    at(c, t0 + 1.5 * MOTION_S)
    cmd(c, Command.STOP)
    at(c, t0 + 2 * MOTION_S)                 # outer at +360: attitude A but wound
    assert (c.state, c.attitude, c.winding.outer) == (State.IDLE, Attitude.A, 2)
    t1 = c.now_s
    assert cmd(c, Command.HOME).accepted and c.state == State.HOMING
    at(c, t1 + 2 * MOTION_S)
    assert (c.state, c.winding.outer, c.winding.inner) == (State.IDLE, 0, 0)


def test_stop_while_homing_finishes_the_motion():
    c = idle()
    cmd(c, Command.START_SEQUENCE, 3)
    at(c, c.now_s + MOTION_S + 0.1)
    cmd(c, Command.STOP)                      # IDLE at D
    t1 = c.now_s
    cmd(c, Command.HOME)
    at(c, t1 + 0.5)
    assert cmd(c, Command.STOP).accepted and c.state == State.STOPPING
    at(c, t1 + MOTION_S)
    assert (c.state, c.attitude) == (State.IDLE, Attitude.A)


@pytest.mark.parametrize("moving", ["running", "stopping", "homing"])
def test_watchdog_finishes_the_motion_then_holds_in_fault(moving):
    c = idle(timeout_s=1.0)
    t0 = c.now_s
    if moving == "homing":
        cmd(c, Command.START_SEQUENCE, 3)
        for k in range(1, 5):
            at(c, t0 + 0.5 * k + 0.05)
            c.heartbeat()
        cmd(c, Command.STOP)                    # dwelling at D: IDLE
        t0 = c.now_s
        cmd(c, Command.HOME)
    else:
        cmd(c, Command.START_SEQUENCE, 3)
    at(c, t0 + 0.5)
    c.heartbeat()                               # alive at t0 + 0.5
    if moving == "stopping":
        cmd(c, Command.STOP)
    at(c, t0 + 1.49)
    assert not c.fault_watchdog
    at(c, t0 + 1.51)                            # 1 s of silence: trips mid-motion
    assert (c.state, c.phase, c.fault_watchdog) == (State.FAULT, Phase.ROTATING, True)
    assert cmd(c, Command.CLEAR_FAULT).reason == R.WRONG_STATE   # still moving
    at(c, t0 + MOTION_S)                        # the motion is finished, never cut short
    assert (c.state, c.phase) == (State.FAULT, Phase.HOLD)
    at(c, t0 + 30)
    end = angles_deg(c, t0 + 30)
    assert end == pytest.approx(angles_deg(c, t0 + MOTION_S), abs=1e-12)
    assert end[0] % 180 == pytest.approx(0.0, abs=1e-9)
    assert cmd(c, Command.START_SEQUENCE, 3).reason == R.FAULT_ACTIVE
    assert cmd(c, Command.CLEAR_FAULT).accepted
    assert (c.state, c.fault_watchdog) == (State.IDLE, False)


def test_watchdog_while_dwelling_holds_at_once():
    c = idle(timeout_s=1.0)
    t0 = c.now_s
    cmd(c, Command.START_SEQUENCE, 3)
    for k in range(1, 5):
        at(c, t0 + 0.5 * k)
        c.heartbeat()                            # alive until t0 + 2.0
    at(c, t0 + 2.9)
    assert c.state == State.RUNNING and c.phase == Phase.DWELL
    at(c, t0 + 3.1)                              # tripped at t0 + 3.0, before the dwell end
    assert (c.state, c.phase) == (State.FAULT, Phase.HOLD)
    at(c, t0 + 10)
    assert angles_deg(c, t0 + 10) == pytest.approx((180.0, 0.0), abs=1e-9)


def _paced(c, t_s, speed, step_s=0.05):
    """Advance in node-sized steps with the wall time of an emulator paced at ``speed``."""
    while c.now_s < t_s - 1e-12:
        t = min(t_s, c.now_s + step_s)
        c.advance(t, wall_s=t / speed)


def _start_paced(c, speed):
    c.set_wall_time(c.now_s / speed)
    assert cmd(c, Command.START_SEQUENCE, 1).accepted       # OPT8 repeats until stopped


def test_watchdog_at_10x_never_faults_a_host_keeping_its_wall_clock_promise():
    """10 Hz of wall time with a 0.5 s hiccup: 5 s of simulation silence, 0.5 s of wall silence."""
    speed = 10.0
    c = idle(timeout_s=1.0)
    _start_paced(c, speed)
    t = c.now_s
    for k in range(60):
        t += 0.1 * speed * (5 if k == 30 else 1)             # the hiccup before beat 30
        _paced(c, t, speed)
        c.heartbeat()
    assert (c.state, c.fault_watchdog) == (State.RUNNING, False)


def test_watchdog_at_10x_faults_a_silent_host_after_the_timeout_of_wall_time():
    speed = 10.0
    c = idle(timeout_s=1.0)
    _start_paced(c, speed)
    last_s = c.now_s + 3.0
    _paced(c, last_s, speed)
    c.heartbeat()
    _paced(c, last_s + 0.99 * speed, speed)                  # 0.99 s of wall silence
    assert not c.fault_watchdog
    _paced(c, last_s + 1.0 * speed + 0.05, speed)            # 1 s of wall silence, plus one step
    assert (c.state, c.fault_watchdog) == (State.FAULT, True)


def test_watchdog_slower_than_real_time_counts_simulation_time():
    speed = 0.25
    c = idle(timeout_s=1.0)
    _start_paced(c, speed)
    t0 = c.now_s
    _paced(c, t0 + 0.99, speed, step_s=0.01)                 # 3.96 s of wall time, 0.99 s of device time
    assert not c.fault_watchdog
    _paced(c, t0 + 1.01, speed, step_s=0.01)
    assert c.fault_watchdog


def test_watchdog_not_armed_while_idle():
    c = idle(timeout_s=0.1)
    at(c, 100.0)
    assert c.state == State.IDLE and not c.fault_watchdog


def test_reset_goes_to_boot_and_clears_ram_but_not_the_attitude():
    c = idle()
    assert upload(c, "Az+ Dz-").accepted
    cmd(c, Command.SET_RATE, 0, 45_000)
    cmd(c, Command.START_SEQUENCE, 0)
    assert cmd(c, Command.RESET).reason == R.WRONG_STATE        # never while rotating
    at(c, c.now_s + 4.1)                                         # dwelling at D (45 deg/s: 4 s)
    assert c.phase == Phase.DWELL
    assert cmd(c, Command.RESET).accepted
    assert c.state == State.BOOT and c.uploaded is None and c.rate_dps == 90.0
    at(c, c.now_s + BOOT_S)
    assert (c.state, c.attitude) == (State.IDLE, Attitude.D)


def test_stop_and_reset_act_in_fault_while_the_motion_finishes():
    """Issue 16: a motion started before a watchdog fault could not be stopped over CAN."""
    c = idle(timeout_s=0.5)
    t0 = c.now_s
    cmd(c, Command.START_SEQUENCE, 3)
    at(c, t0 + 0.6)
    assert (c.state, c.phase) == (State.FAULT, Phase.ROTATING)
    assert cmd(c, Command.STOP).accepted and c.state == State.FAULT
    assert cmd(c, Command.RESET).accepted and c.phase == Phase.ROTATING   # never cut short
    at(c, t0 + MOTION_S + 0.01)
    assert (c.state, c.fault_watchdog, c.phase) == (State.BOOT, False, Phase.HOLD)
    at(c, c.now_s + BOOT_S)
    assert (c.state, c.attitude) == (State.IDLE, Attitude.D)


@pytest.mark.parametrize("rate_dps", [0.001, 0.01, 0.999])
def test_set_rate_slower_than_a_gimbal_turns_is_refused(rate_dps):
    c = idle()
    unchanged(c, cmd(c, Command.SET_RATE, 0, round(rate_dps * 1000)), R.BAD_ARGUMENT)
    assert cmd(c, Command.SET_RATE, 0, 1000).accepted and c.rate_dps == 1.0


def test_reset_from_fault_and_from_idle():
    c = idle(timeout_s=0.5)
    cmd(c, Command.START_SEQUENCE, 3)
    at(c, c.now_s + 5)
    assert c.state == State.FAULT
    assert cmd(c, Command.RESET).accepted and c.state == State.BOOT and not c.fault_watchdog
    at(c, c.now_s + BOOT_S)
    assert cmd(c, Command.RESET).accepted and c.state == State.BOOT
    at(c, c.now_s + BOOT_S / 2)
    assert cmd(c, Command.RESET).accepted                        # in BOOT: the boot timer starts again
    at(c, c.now_s + BOOT_S * 0.9)
    assert c.state == State.BOOT
    at(c, c.now_s + BOOT_S * 0.1)
    assert c.state == State.IDLE


def test_set_rate_and_dwell_apply_to_the_next_motion():
    c = idle()
    assert cmd(c, Command.SET_RATE, 0, 45_000).accepted        # 45 deg/s: a motion takes 4 s
    assert cmd(c, Command.SET_DWELL, 0, 250).accepted          # 0.25 s
    t0 = c.now_s
    cmd(c, Command.START_SEQUENCE, 3)
    at(c, t0 + 3.9)
    assert c.phase == Phase.ROTATING
    at(c, t0 + 4.1)
    assert c.phase == Phase.DWELL
    at(c, t0 + 4.3)
    assert c.phase == Phase.ROTATING and c.step_index == 1


def test_request_identity_is_accepted_in_every_state():
    c = make()
    assert cmd(c, Command.REQUEST_IDENTITY).accepted            # BOOT
    at(c, BOOT_S)
    cmd(c, Command.START_SEQUENCE, 3)
    assert cmd(c, Command.REQUEST_IDENTITY).accepted and c.state == State.RUNNING


# --- reject reasons --------------------------------------------------------------------

def unchanged(c, ack, reason, step=255):
    assert (ack.accepted, ack.reason, ack.step) == (False, reason, step)


def test_unknown_command():
    c = idle()
    before = c.status()
    for code in (0, 9, 200, 255):
        unchanged(c, cmd(c, code), R.UNKNOWN_COMMAND)
    assert c.status() == before


def test_wrong_state_in_boot():
    c = make()
    for code in (Command.START_SEQUENCE, Command.STOP, Command.HOME, Command.CLEAR_FAULT,
                 Command.SET_RATE, Command.SET_DWELL):
        unchanged(c, cmd(c, code, 1, 1000), R.WRONG_STATE)
    unchanged(c, c.upload_begin(2, 0), R.WRONG_STATE)
    assert c.state == State.BOOT


def test_wrong_state_while_running():
    c = idle()
    cmd(c, Command.START_SEQUENCE, 3)
    before = c.status()
    for code, arg in ((Command.START_SEQUENCE, 0), (Command.HOME, 0), (Command.SET_RATE, 1000),
                      (Command.SET_DWELL, 1000), (Command.CLEAR_FAULT, 0)):
        unchanged(c, cmd(c, code, 3, arg), R.WRONG_STATE)
    unchanged(c, c.upload_begin(2, 0), R.WRONG_STATE)
    unchanged(c, c.upload_step(0, 0), R.WRONG_STATE)
    unchanged(c, c.upload_commit(2, 0), R.WRONG_STATE)
    assert c.status() == before and c.rate_dps == 90.0


def test_clear_fault_without_fault_is_wrong_state():
    c = idle()
    unchanged(c, cmd(c, Command.CLEAR_FAULT), R.WRONG_STATE)


def test_fault_active_rejects_everything_but_stop_clear_reset_identity():
    c = idle(timeout_s=0.5)
    cmd(c, Command.START_SEQUENCE, 3)
    at(c, c.now_s + 5)
    assert c.state == State.FAULT and c.phase == Phase.HOLD
    assert cmd(c, Command.STOP).accepted and c.state == State.FAULT    # holding already: nothing to stop
    for code in (Command.START_SEQUENCE, Command.HOME, Command.SET_RATE, Command.SET_DWELL):
        unchanged(c, cmd(c, code, 3, 1000), R.FAULT_ACTIVE)
    unchanged(c, c.upload_begin(2, 0), R.FAULT_ACTIVE)
    unchanged(c, c.upload_step(0, 0), R.FAULT_ACTIVE)
    unchanged(c, c.upload_commit(2, 0), R.FAULT_ACTIVE)
    assert c.state == State.FAULT


@pytest.mark.parametrize("code,arg", [(Command.SET_RATE, 0), (Command.SET_RATE, 100_001),
                                      (Command.SET_DWELL, 86_400_001)])
def test_bad_argument(code, arg):
    c = idle()
    unchanged(c, cmd(c, code, 0, arg), R.BAD_ARGUMENT)
    assert (c.rate_dps, c.dwell_s) == (90.0, DWELL_S)


def test_unknown_sequence_and_no_sequence():
    c = idle()
    unchanged(c, cmd(c, Command.START_SEQUENCE, 4), R.UNKNOWN_SEQUENCE)
    unchanged(c, cmd(c, Command.START_SEQUENCE, 255), R.UNKNOWN_SEQUENCE)
    unchanged(c, cmd(c, Command.START_SEQUENCE, 0), R.NO_SEQUENCE)
    assert c.state == State.IDLE


def test_wrong_start_attitude():
    c = idle()
    assert upload(c, "Dz+ Az+").accepted
    unchanged(c, cmd(c, Command.START_SEQUENCE, 0), R.WRONG_START_ATTITUDE)
    assert c.state == State.IDLE


def test_travel_limit_at_start_for_a_winding_builtin():
    c = idle(inner_travel_limit_deg=720.0)
    unchanged(c, cmd(c, Command.START_SEQUENCE, 1), R.TRAVEL_LIMIT, 8)   # OPT8: net +720 per period
    assert cmd(c, Command.START_SEQUENCE, 2).accepted                   # OPT16 peaks at +720, net 0


def test_travel_limit_at_start_counts_the_present_winding():
    c = idle(dwell_s=0.0, outer_travel_limit_deg=360.0)
    assert upload(c, "Az+ Dz+ Az- Dz-").accepted                          # peak +360, net 0
    cmd(c, Command.START_SEQUENCE, 0)
    at(c, c.now_s + 1.5 * MOTION_S)
    cmd(c, Command.STOP)
    at(c, c.now_s + 0.5 * MOTION_S)                                       # at A, outer +360
    assert (c.state, c.attitude, c.winding.outer) == (State.IDLE, Attitude.A, 2)
    unchanged(c, cmd(c, Command.START_SEQUENCE, 0), R.TRAVEL_LIMIT, 0)   # would reach +540
    unchanged(c, cmd(c, Command.START_SEQUENCE, 3), R.TRAVEL_LIMIT, 0)   # FLIP_Z too


def test_upload_not_open():
    c = idle()
    unchanged(c, c.upload_step(0, 0), R.UPLOAD_NOT_OPEN)
    unchanged(c, c.upload_commit(1, 0), R.UPLOAD_NOT_OPEN)
    assert upload(c, "Az+ Dz-").accepted
    unchanged(c, c.upload_commit(2, upload_checksum([0, 13])), R.UPLOAD_NOT_OPEN)  # closed by commit


@pytest.mark.parametrize("length,start,reason", [(0, 0, R.BAD_LENGTH), (65, 0, R.BAD_LENGTH),
                                                 (2, 4, R.BAD_ARGUMENT), (2, 255, R.BAD_ARGUMENT)])
def test_upload_begin_rejects(length, start, reason):
    c = idle()
    unchanged(c, c.upload_begin(length, start), reason)
    assert c.upload is None


def test_step_out_of_order_and_unknown_motion_change_nothing():
    c = idle()
    assert c.upload_begin(2, 0).accepted
    unchanged(c, c.upload_step(1, 12), R.STEP_OUT_OF_ORDER, 1)
    unchanged(c, c.upload_step(0, 16), R.UNKNOWN_MOTION, 0)
    unchanged(c, c.upload_step(0, 255), R.UNKNOWN_MOTION, 0)
    assert c.upload_step(0, 0).accepted
    unchanged(c, c.upload_step(0, 0), R.STEP_OUT_OF_ORDER, 0)             # a repeated step
    assert c.upload_step(1, 13).accepted
    unchanged(c, c.upload_step(2, 0), R.STEP_OUT_OF_ORDER, 2)             # beyond the length
    assert c.upload_commit(2, upload_checksum([0, 13])).accepted
    assert [m.name for m in c.uploaded.motions] == ["Az+", "Dz-"]


def test_length_mismatch():
    c = idle()
    c.upload_begin(2, 0)
    c.upload_step(0, 0)
    unchanged(c, c.upload_commit(2, upload_checksum([0])), R.LENGTH_MISMATCH, 1)   # step 1 missing
    c.upload_step(1, 13)
    unchanged(c, c.upload_commit(3, upload_checksum([0, 13])), R.LENGTH_MISMATCH)
    assert c.upload_commit(2, upload_checksum([0, 13])).accepted


def test_checksum_mismatch_keeps_the_previous_upload():
    c = idle()
    assert upload(c, "Az+ Dz-").accepted
    previous = c.uploaded
    c.upload_begin(2, 0)
    c.upload_step(0, 0)
    c.upload_step(1, 12)
    unchanged(c, c.upload_commit(2, upload_checksum([0, 13])), R.CHECKSUM_MISMATCH)
    assert c.uploaded is previous and c.upload is not None


def test_not_chained_names_the_step():
    c = idle()
    unchanged(c, upload(c, "Az+ Dz+ Bz- Cz+"), R.NOT_CHAINED, 2)
    unchanged(c, upload(c, "Az+ Dz-", start=Attitude.B), R.NOT_CHAINED, 0)


def test_not_closed_names_the_last_step():
    c = idle()
    unchanged(c, upload(c, "Az+ Dx+ Cz-"), R.NOT_CLOSED, 2)


def test_travel_limit_at_commit_names_the_step_or_the_period():
    c = idle(inner_travel_limit_deg=540.0)
    unchanged(c, upload(c, "Ax+ Bx+ Ax+ Bx+ Ax- Bx- Ax- Bx-"), R.TRAVEL_LIMIT, 3)   # reaches +720
    unchanged(c, upload(c, "Ax+ Bx+"), R.TRAVEL_LIMIT, 2)                            # net +360 per period
    assert upload(c, "Ax+ Bx+ Ax+ Bx- Ax- Bx-").accepted                             # peak 540, net 0


def test_every_builtin_is_feasible_closed_and_repeats_without_limits():
    c = idle(dwell_s=0.0)
    for seq_id, seq in BUILTIN_SEQUENCES.items():
        assert seq.start == Attitude.A
        assert c.attitude == Attitude.A
        t0 = c.now_s
        assert cmd(c, Command.START_SEQUENCE, seq_id).accepted
        at(c, t0 + 2 * len(seq) * MOTION_S + 0.1)
        assert c.status().cycle_count == 2
        cmd(c, Command.STOP)
        at(c, c.now_s + MOTION_S)
        assert c.state == State.IDLE
        cmd(c, Command.HOME)
        at(c, c.now_s + 2 * MOTION_S)
        assert (c.state, c.attitude) == (State.IDLE, Attitude.A)


def test_every_reject_reason_is_exercised_here():
    import inspect
    import sys
    source = inspect.getsource(sys.modules[__name__])
    for reason in R:
        if reason != R.NONE:
            assert f"R.{reason.name}" in source, reason


# --- the command table ------------------------------------------------------------------

DOC = Path(__file__).resolve().parents[2] / "docs" / "firmware.md"


def documented_table() -> dict[str, tuple[frozenset, bool]]:
    """The "accepted in" column of docs/firmware.md's command table: name -> (states, holding only)."""
    text = DOC.read_text(encoding="utf-8")
    block = text[text.index("| command | accepted in | rejections |"):]
    rows = {}
    for line in block.splitlines()[2:]:
        if not line.startswith("|"):
            break
        name, accepted, _ = (cell.strip() for cell in line.strip("|").split("|"))
        states = frozenset(State) if "every state" in accepted else frozenset(
            State[word] for word in re.findall(r"\b[A-Z]+\b", accepted) if word in State.__members__)
        holding = "not while rotating" in accepted or "while holding" in accepted
        rows[name.split(" (")[0]] = (states, holding)
    return rows


def test_the_command_table_is_the_documented_one():
    doc = documented_table()
    assert {name: (rule.states, rule.holding_only) for name, rule in
            ((c.name, COMMAND_TABLE[c]) for c in Command)} == {c.name: doc[c.name] for c in Command}
    assert (UPLOAD_RULE.states, UPLOAD_RULE.holding_only) == doc["SeqUploadBegin / Step / Commit"]
    assert doc["any other code"] == (frozenset(), False)
    assert set(COMMAND_TABLE) == set(Command)


def fault(holding):
    c = idle(timeout_s=0.5)
    cmd(c, Command.START_SEQUENCE, 3)
    return at(c, c.now_s + (5.0 if holding else 1.0))


def homing():
    c = idle()
    cmd(c, Command.START_SEQUENCE, 3)                 # FLIP_Z: Az+ to D, then dwell
    at(c, c.now_s + MOTION_S + 0.1)
    cmd(c, Command.STOP)                               # IDLE at D
    cmd(c, Command.HOME)
    return c


def stopping():
    c = idle()
    cmd(c, Command.START_SEQUENCE, 3)
    cmd(c, Command.STOP)
    return c


def running(dwelling):
    c = idle()
    cmd(c, Command.START_SEQUENCE, 3)
    return at(c, c.now_s + (MOTION_S + 0.1 if dwelling else 0.1))


SITUATIONS = {
    "boot": (make, State.BOOT, Phase.HOLD),
    "idle": (idle, State.IDLE, Phase.HOLD),
    "running, rotating": (lambda: running(False), State.RUNNING, Phase.ROTATING),
    "running, dwell": (lambda: running(True), State.RUNNING, Phase.DWELL),
    "stopping": (stopping, State.STOPPING, Phase.ROTATING),
    "homing": (homing, State.HOMING, Phase.ROTATING),
    "fault, rotating": (lambda: fault(False), State.FAULT, Phase.ROTATING),
    "fault, holding": (lambda: fault(True), State.FAULT, Phase.HOLD),
}


@pytest.mark.parametrize("situation", SITUATIONS)
@pytest.mark.parametrize("command", list(Command), ids=lambda c: c.name)
def test_every_command_in_every_state_follows_the_table(situation, command):
    build, state, phase = SITUATIONS[situation]
    c = build()
    assert (c.state, c.phase) == (state, phase)
    before = c.status()
    ack = cmd(c, command, 3, 1000)                   # FLIP_Z; 1 deg/s; 1 s
    expected = COMMAND_TABLE[command].reject_reason(state, phase)
    if expected is None:
        assert ack.accepted, ack
    else:
        assert ack == Ack.reject(expected)
        assert c.status() == before


@pytest.mark.parametrize("situation", SITUATIONS)
def test_uploads_follow_the_table_and_unknown_codes_are_rejected_everywhere(situation):
    build, state, phase = SITUATIONS[situation]
    c = build()
    before = c.status()
    gate = UPLOAD_RULE.reject_reason(state, phase)
    assert c.upload_begin(2, 0) == (Ack(True) if gate is None else Ack.reject(gate))
    for code in (0, 9, 15, 16, 128, 255):
        assert cmd(c, code, 3, 1000) == Ack.reject(R.UNKNOWN_COMMAND)
    if gate is not None:
        assert c.status() == before


def test_reset_then_boot_rejects_what_the_table_says():
    c = idle()
    assert cmd(c, Command.RESET).accepted and c.state == State.BOOT
    assert cmd(c, Command.HOME) == Ack.reject(R.WRONG_STATE)
    at(c, c.now_s + BOOT_S)
    assert c.state == State.IDLE


def test_the_node_rejects_a_frame_it_has_no_handler_for():
    """Every host message has its handler; any other name is an invalid frame, no ack,
    never taken for another message (once, any frame but three was a SeqUploadCommit)."""
    channel = unique_channel()
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        node = FirmwareNode(bus, fast_config(), speed=None)
        node._apply(HostFrame("SeqUploadAbort", 0x7F0, 0, {"SequenceLength": 2, "Checksum": 0}))
        assert (node.stats.rx_invalid_frames, node.stats.acks_sent) == (1, 0)
        for name in HOST_MESSAGES:                    # each known one is handled: heartbeat or an ack
            signals = dict.fromkeys(("CommandCode", "SequenceId", "Argument", "SequenceLength",
                                     "StartAttitude", "StepIndex", "MotionCode", "Checksum"), 0)
            node._apply(HostFrame(name, 0, 0, signals))
        assert (node.stats.rx_invalid_frames, node.stats.acks_sent) == (1, len(HOST_MESSAGES) - 1)
    finally:
        bus.shutdown()
