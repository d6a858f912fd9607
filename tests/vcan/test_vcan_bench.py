"""The live bench over real SocketCAN (issue 12): ``rins-host send``, ``rins-host monitor``
and python-can's bus flags, with rins-fw running, on vcan0 (and vcan1, where nothing listens).

scripts/vcan/bench.sh runs in the same job as the loopback (tests/vcan/conftest.py: on the
host when its kernel has vcan, else in the QEMU VM) and records; these tests judge its
results here: the commands' output and exit status, and candump's log of every frame
(counter and CRC by the DBC's E2E rule, the acks, the device's own DeviceDiag counts).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import can
import pytest

from host_tools.contract.dbc import load_database
from host_tools.contract.e2e import crc_ok
from host_tools.traffic.monitor import RATE_TOLERANCE
from tests.helpers.e2e_witness import COUNTER_COLUMNS, assert_device_lost_nothing, e2e_figures, frames_of

pytestmark = pytest.mark.vcan

SPEED = 0.25                 # rins-fw --speed in the job (RINS_VCAN_SPEED's default)
IMU_RATE_HZ = 200            # scripts/vcan/bench.toml
SILENT_TIMEOUT_S = 10.0      # bench.sh: what the send on the silent channel waits
FOREIGN_ID = 0x123           # bench.sh injects 3 frames of it: outside every filter
SHORT_FRAME = (0x081, b"\x00")   # and this one: SeqUploadBegin, 1 byte instead of 8, inside every filter


@dataclass(frozen=True)
class Bench:
    out: Path
    context: str

    def read(self, name: str) -> str:
        path = self.out / name
        return path.read_text(errors="replace").strip() if path.exists() else f"<no {name}>"

    def frames(self, log: str) -> list[can.Message]:
        return list(can.CanutilsLogReader(self.out / log))


@pytest.fixture(scope="module")
def bench(loopback_run) -> Bench:
    out = loopback_run.out_dir / "bench"
    context = (f"\n--- bench.log\n{loopback_run.read('bench.log')}\n--- timing\n"
               f"{loopback_run.read('bench/timing.env')}\n{loopback_run.diagnostics()}")
    assert loopback_run.read("bench.rc") == "0", context
    return Bench(out, context)


def decoded(db, frames: list[can.Message], name: str) -> list[tuple[can.Message, dict]]:
    """(frame, its signals with choice names) of every frame of message ``name``."""
    frame_id = db.get_message_by_name(name).frame_id
    return [(m, db.decode_message(frame_id, m.data, decode_choices=True)) for m in frames
            if m.arbitration_id == frame_id]


def test_the_bench_job_ran_and_stopped_everything(bench):
    assert bench.read("silent-up.rc") == "0", bench.read("silent-up.log")
    for name in ("fw", "candump", "candump-silent"):
        assert bench.read(f"{name}.rc") == "0", f"{name}: {bench.read(f'{name}.rc')}" + bench.context
    assert bench.read("monitor.rc") == "130", bench.read("monitor.err") + bench.context   # ended by SIGINT


def test_send_accepted_rejected_and_unanswered(bench):
    """exit 0 with the ack and the identity; exit 1 with the device's reason; exit 2 without an answer."""
    assert bench.read("send-identity.rc") == "0", bench.read("send-identity.err") + bench.context
    assert bench.read("send-identity.out").splitlines()[0] == "REQUEST_IDENTITY: ACCEPTED; CommandAck for 0x080 counter 1"
    assert re.fullmatch(r"device: firmware \d+\.\d+\.\d+, DBC 1\.0, IMU fd, 3 built-in sequences",
                        bench.read("send-identity.out").splitlines()[1])
    assert bench.read("send-rejected.rc") == "1", bench.read("send-rejected.err") + bench.context
    assert bench.read("send-rejected.out") == "CLEAR_FAULT: REJECTED (WRONG_STATE); CommandAck for 0x080 counter 1"
    assert bench.read("send-silent.rc") == "2", bench.read("send-silent.out") + bench.context
    assert bench.read("send-silent.out") == ""
    assert bench.read("send-silent.err") == (
        f"rins-host send: error: no Identity frame from the device within {SILENT_TIMEOUT_S:.1f} s")


def test_each_send_frame_carries_its_counter_and_crc_and_is_acked(bench):
    """On vcan0: two sessions of two HostCommands each (the counter sync, then the command), every
    one sealed by the DBC's CRC; the device acks the first session's both and, having dropped the
    second session's out-of-step sync (an E2E counter error, counted in DeviceDiag), its command."""
    db = load_database()
    frames = bench.frames("candump.log")
    commands = decoded(db, frames, "HostCommand")
    assert all(crc_ok(m.arbitration_id, bytes(m.data)) for m, _ in commands)
    assert [(str(s["CommandCode"]), s["Counter"]) for _, s in commands] == [
        ("REQUEST_IDENTITY", 0), ("REQUEST_IDENTITY", 1),     # send REQUEST_IDENTITY: sync, command
        ("REQUEST_IDENTITY", 0), ("CLEAR_FAULT", 1)]          # send CLEAR_FAULT: sync, command
    acks = decoded(db, frames, "CommandAck")
    assert all(crc_ok(m.arbitration_id, bytes(m.data)) for m, _ in acks)
    assert [(s["AckedId"], s["AckedCounter"], str(s["Result"]), str(s["RejectReason"]), str(s["CommandCode"]))
            for _, s in acks] == [
        (0x080, 0, "ACCEPTED", "NONE", "REQUEST_IDENTITY"),
        (0x080, 1, "ACCEPTED", "NONE", "REQUEST_IDENTITY"),
        (0x080, 1, "REJECTED", "WRONG_STATE", "CLEAR_FAULT")]
    ack_counters = [s["Counter"] for _, s in acks]
    assert all((b - a) % 16 == 1 for a, b in zip(ack_counters, ack_counters[1:])), ack_counters
    # each ack follows the command it names
    answered = [commands[0][0], commands[1][0], commands[3][0]]
    assert all(ack.timestamp >= command.timestamp for (ack, _), command in zip(acks, answered))
    last_diag = decoded(db, frames, "DeviceDiag")[-1]
    assert last_diag[0].timestamp > commands[-1][0].timestamp, "no DeviceDiag after the last command"
    assert (last_diag[1]["RxCounterErrors"], last_diag[1]["RxCrcErrors"]) == (1, 0), last_diag[1]

    # vcan1: the one counter-sync frame of the send nobody answered, sealed too, and nothing else
    silent = bench.frames("candump-silent.log")
    assert [(m.arbitration_id, crc_ok(m.arbitration_id, bytes(m.data))) for m in silent] == [(0x080, True)]
    signals = db.decode_message(0x080, silent[0].data, decode_choices=True)
    assert (str(signals["CommandCode"]), signals["Counter"]) == ("REQUEST_IDENTITY", 0)


def monitor_output(bench) -> tuple[list[str], list[str]]:
    """(the summary lines, the final report's lines) of the monitor's stdout."""
    out = bench.read("monitor.out").splitlines()
    lines = [line for line in out if line.startswith("t=")]
    report = out[len(lines):]
    assert out[:len(lines)] == lines, "summary lines after the report"
    return lines, report


def report_rows(report: list[str]) -> dict[str, dict]:
    """inspect's per-message table: {name: {column: value}}."""
    head = next(i for i, line in enumerate(report) if line.startswith("message "))
    columns = report[head].split()
    rows = {}
    for line in report[head + 1:]:
        if line.startswith("unknown IDs"):
            break
        values = line.split()
        rows[values[0]] = dict(zip(columns, values))
    return rows


def test_monitor_prints_a_line_a_second_and_its_report_on_ctrl_c(bench):
    assert bench.read("monitor.err") == "", bench.read("monitor.err")
    lines, report = monitor_output(bench)
    assert len(lines) >= 5, lines
    wall = [float(re.match(r"t=([\d.]+)s ", line)[1]) for line in lines]
    # one line per second, later when the guest is starved (up to 3.5 s apart seen in the VM at load 20);
    # the last one is printed at Ctrl-C, whenever it comes (0.2 s after the one before, seen quiet)
    assert all(0.9 < b - a < 10.0 for a, b in zip(wall[:-1], wall[1:-1])), wall
    assert 0.0 <= wall[-1] - wall[-2] < 10.0, wall
    states = [m[1] for line in lines if (m := re.search(r" state=(\w+) ", line))]
    assert len(states) >= 3 and set(states) <= {"BOOT", "IDLE"} and states[-1] == "IDLE", states

    # What the lines flag: per message, the errors new in each interval (they add up to the report's
    # figures, judged below), and never a fault or the bus load. Their rates over the last 2-40 s are
    # not judged here: in a starved guest the emulator runs in catch-up bursts that such windows see
    # (ImuSync at 8-11 Hz per device second for a few lines, seen at load 18; Identity also goes out
    # on each send's REQUEST_IDENTITY, as the DBC says); the rates over the whole run are, below.
    problems = [p for line in lines for p in line.split(" problems: ", 1)[1].split("; ") if p != "none"]
    flagged: dict[str, int] = {}
    for problem in problems:
        if re.fullmatch(r"\w+ at [\d.]+ Hz \(DBC [\d.]+\)", problem):
            continue
        new_errors = re.fullmatch(r"(\w+) \+(\d+) errors", problem)
        assert new_errors, problem
        flagged[new_errors[1]] = flagged.get(new_errors[1], 0) + int(new_errors[2])

    assert report[0].startswith("live on socketcan vcan0: "), report[:2]
    assert report[-1] == "faults seen: none"
    timeline = report[report.index("state timeline:") + 2:-1]
    assert timeline and {line.split()[3] for line in timeline} <= {"BOOT", "IDLE"}, timeline
    advanced = re.search(r"sample counter advanced ([\d.]+) s in ([\d.]+) s of wall time", "\n".join(report))
    speed = float(advanced[1]) / float(advanced[2])
    assert speed == pytest.approx(SPEED, rel=RATE_TOLERANCE), report[1]

    rows = report_rows(report)
    # rates against the DBC's cycle times, at the device's speed
    for name in ("ImuFd", "ImuSync", "DeviceStatus", "GimbalStatus"):
        rate, dbc = float(rows[name]["rate_hz"]), float(rows[name]["dbc_hz"])
        assert rate == pytest.approx(dbc * speed, rel=RATE_TOLERANCE), (name, rows[name], speed)
    assert float(rows["ImuFd"]["dbc_hz"]) == IMU_RATE_HZ
    # The counter figures are the E2E rule applied to what the monitor's socket received, which
    # is what candump's socket received, in the same order (one delivery loop feeds both):
    # the two damaged host frames (SeqUploadBegin: the short frame; HostCommand: the second
    # session's counter restart) and, for the device's messages, nothing but what a reordered
    # delivery makes of its frames (a CI run of 2026-12-16: the guest kernel handed ImuFd 4-8
    # and GimbalStatus 0-1 to both sockets after ImuFd 9-11 and GimbalStatus 2, timestamps in
    # send order; 3 counter errors and 8 "lost" ImuFd frames by the rule, none lost on the bus).
    db = load_database()
    candump = bench.frames("candump.log")
    for name, row in rows.items():
        figures = {column: int(row[column]) for column in COUNTER_COLUMNS}
        assert figures in witnessed_windows(db, candump, name, int(row["frames"])), (name, row)
    # the lines' errors add up to the report's, but for the lost frames a later line gave back
    # when they came late (a line shows no negative count)
    late = re.search(r"^note: \d+ frames arrived after later frames of their message \(([^)]*)\)", "\n".join(report),
                     re.MULTILINE)
    late_frames = {name: int(n) for name, n in (part.split() for part in late[1].split(", "))} if late else {}
    for name, row in rows.items():
        errors = sum(int(row[column]) for column in ("corrupt", "cnt_err", "lost"))
        assert errors <= flagged.get(name, 0) <= errors + late_frames.get(name, 0), (name, row, lines)
    assert set(flagged) <= set(rows), (flagged, lines)
    assert {column: int(rows["SeqUploadBegin"][column]) for column in COUNTER_COLUMNS} == {
        "corrupt": 1, "cnt_err": 0, "lost": 0, "gaps": 0}
    assert {column: int(rows["HostCommand"][column]) for column in COUNTER_COLUMNS} == {
        "corrupt": 0, "cnt_err": 1, "lost": 0, "gaps": 0}
    assert (rows["HostCommand"]["frames"], rows["CommandAck"]["frames"]) == ("4", "3")


def test_the_device_lost_no_frame_on_the_bus(bench):
    """candump's recording of vcan0: the device's frames intact, their Counters without a gap
    in the order of their timestamps (tests/helpers/e2e_witness.py)."""
    db = load_database()
    frames = bench.frames("candump.log")
    assert len(frames_of(db.get_message_by_name("ImuFd"), frames)) > 100
    assert_device_lost_nothing(db, frames)


def witnessed_windows(db, candump: list[can.Message], name: str, frames: int) -> list[dict[str, int]]:
    """The figures of every run of ``frames`` consecutive frames of message ``name`` in candump's
    recording: the monitor listened from some moment after candump started until before it stopped."""
    message = db.get_message_by_name(name)
    seen = frames_of(message, candump)
    assert len(seen) >= frames, (name, len(seen), frames)
    return [e2e_figures(message, seen[start:start + frames]) for start in range(len(seen) - frames + 1)]


def test_bus_flags_reach_socketcan(bench):
    """--bus-config FILE:SECTION, --filter, --bus-kwargs and the CAN_* environment, as a user gives them."""
    db = load_database()
    frames = bench.frames("candump.log")
    # rins-fw had its bus from the [gimbal] section alone ([default] names a virtual bus)
    assert "[default]\ninterface = virtual" in bench.read("bench.ini")
    assert "rins-fw 0.1.0: socketcan channel vcan0, IMU fd 200 Hz" in bench.read("fw.log"), bench.read("fw.log")

    # the job put 3 foreign frames and one short SeqUploadBegin on vcan0; candump saw them
    assert bench.read("injected.txt").splitlines() == ["123#DEADBEEF"] * 3 + ["081#00"]
    injected = [m for m in frames if m.arbitration_id in (FOREIGN_ID, SHORT_FRAME[0])]
    assert [(m.arbitration_id, bytes(m.data)) for m in injected] == [(FOREIGN_ID, bytes.fromhex("DEADBEEF"))] * 3 + [
        SHORT_FRAME]
    # rins-fw --filter 080:7F0: the kernel gave it the short frame (invalid: DeviceDiag counts it)
    # and none of the foreign ones (they would count 4). A DeviceDiag sent just after the injection,
    # before rins-fw has taken the frame from its socket, may still say 0 (seen in a clean-clone CI
    # run: 0, 1, 1, ...): the count rises once, to 1, and stays there
    diags = decoded(db, frames, "DeviceDiag")
    before = [s["RxInvalidFrames"] for m, s in diags if m.timestamp < injected[0].timestamp]
    after = [s["RxInvalidFrames"] for m, s in diags if m.timestamp > injected[-1].timestamp]
    assert set(before) <= {0} and after and after[-1] == 1 and set(after) <= {0, 1} and after == sorted(after), (
        before, after)

    lines, report = monitor_output(bench)
    rows = report_rows(report)
    # the monitor: interface and channel from CAN_INTERFACE/CAN_CHANNEL (--bus-env), fd=True by
    # --bus-kwargs (a socket without it never receives an FD frame), --filter of the DBC's ranges
    assert report[0].startswith("live on socketcan vcan0: ")
    # (975 ImuFd frames in a quiet run, 4.8 s of device time at 200 Hz: how many depends on the run's length)
    assert int(rows["ImuFd"]["frames"]) > 100 and not any(name.startswith("ImuClassic") for name in rows)
    assert "SeqUploadBegin" in rows and "unknown IDs: none" in report   # 0x081 passed its filter, 0x123 did not
    # the first send (RINS_BUS_ENV=1 with CAN_INTERFACE/CAN_CHANNEL, no bus option) and the second
    # (--bus-config FILE:SECTION) were answered on vcan0: test_send_accepted_rejected_and_unanswered
