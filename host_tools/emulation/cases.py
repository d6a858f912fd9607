"""Record, decode and navigate one emulated run: the common path of ``demo`` and ``compare``.

A *case* is one run of the emulator on the same errors and seed: fixed (SINS: the
gimbal holds attitude A) or running a rotation sequence (RINS). Each case goes the
product's whole way, as a bench engineer's would:

    emulator (in-process, virtual bus, faster than real time)
      -> DeviceSession (host_tools.device.session: prepare, upload, start, watch, stop;
         the steps ``run`` takes on a bench) on a DeviceLink + LogRecorder  -> LOG
      -> host_tools.traffic.decode.decoder                                                   -> NPZ
      -> host_tools.nav strapdown (errors against the site's truth)

Cases are independent, so they run in worker processes (one per core, at most two
here), each reporting its progress in device seconds through a queue.
"""

from __future__ import annotations

import multiprocessing
import queue
import statistics
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
from tqdm import tqdm

from host_tools.canbus.logs import LogRecorder
from host_tools.contract.dbc import dbc_version_text, load_database
from host_tools.device.link import DeviceLink
from host_tools.device.session import DeviceSession
from host_tools.emulation.seam import load_emulator_config, running_emulator, unique_virtual_channel, with_vehicle
from host_tools.error_config import load_error_config
from host_tools.exceptions import CommandError, UsageError
from host_tools.nav import NavErrors
from host_tools.nav.align import METHODS, align, alignment_report
from host_tools.nav.inputs import load_stream
from host_tools.nav.navigate import run_strapdown
from host_tools.nav.report import TABLE_MARKS_H
from host_tools.nav.strapdown import load_truth
from host_tools.sequences.motions import resolve_sequence
from host_tools.traffic.decode.decoder import decode_log

#: Device time the host may lag behind the emulator (the host bus's receive queue holds
#: this much traffic). The lag does not starve the watchdog: it times the host's
#: silence on the wall clock too, and DeviceLink heartbeats at 10 Hz of wall time.
HOST_LAG_S = 0.2
NAV_OUTPUT_INTERVAL_S = 10.0
#: Row spacing of the truth the emulator records, s (divides NAV_OUTPUT_INTERVAL_S).
TRUTH_INTERVAL_S = 1.0
#: Marks of the position-error tables (compare, montecarlo), hours: the navigation report's.
MARKS_H = TABLE_MARKS_H
DEVICE_TIMEOUT_S = 5.0
PROGRESS_INTERVAL_S = 1.0


@dataclass(frozen=True)
class Case:
    """One run: ``sequence`` None for the fixed IMU, else a built-in name or steps."""

    label: str
    sequence: str | None
    slug: str


@dataclass
class CaseResult:
    case: Case
    log_path: Path
    decoded_path: Path
    wall_s: float
    frames: int
    executed_motions: list[tuple[str, float, float]]   # (motion, start_s, end_s) device time
    executed_dwells_s: list[float]
    sequence_length: int
    imu_gaps: int
    nav: NavErrors
    truth_path: Path | None = None
    config_path: str | None = None
    alignment: object | None = None      # nav.align.Alignment, None = perfect alignment

    def executed_period(self) -> str:
        """The first full period of motions the device reported (DeviceStatus)."""
        names = [m for m, _, _ in self.executed_motions[: self.sequence_length]]
        return " ".join(names)

    def measured_rate_dps(self) -> float | None:
        """Gimbal rate from the motion durations the device reported: 180 deg / duration."""
        durations = [end - start for _, start, end in self.executed_motions if end > start]
        return 180.0 / statistics.median(durations) if durations else None

    def measured_dwell_s(self) -> float | None:
        return statistics.median(self.executed_dwells_s) if self.executed_dwells_s else None


def host_queue_frames(rate_hz: int, fd: bool) -> int:
    """Receive-queue size of the host bus: HOST_LAG_S of the IMU stream (1 or 4 frames a sample)."""
    return int(HOST_LAG_S * rate_hz * (1 if fd else 4)) + 32


class RecordUntil:
    """A tap that records every frame until the first sample that ends at or after
    ``duration_s`` of device time is complete, so the log ends on a sample boundary
    (no half sample that decode would rightly mark as a gap)."""

    def __init__(self, recorder: LogRecorder, link: DeviceLink, duration_s: float):
        self.recorder, self.link, self.duration_s = recorder, link, duration_s
        db = link.db
        # the last frame of every sample: the encoder frame (classic) or the one FD frame
        self.closing_ids = {db.get_message_by_name(n).frame_id for n in ("ImuClassicGimbal", "ImuFd")}
        self.done = threading.Event()

    def __call__(self, msg: can.Message) -> None:
        if self.done.is_set():
            return
        self.recorder.on_message_received(msg)
        now_s = self.link.clock.time_s
        if msg.arbitration_id in self.closing_ids and now_s is not None and now_s >= self.duration_s:
            self.done.set()


def run_case(case: Case, out_dir: Path, config_path: str | None, duration_s: float, *,
             fd: bool, seed: int, imu_rate_hz: int | None = None, progress_queue=None,
             index: int = 0, vehicle_path: str | None = None, align_s: float | None = None,
             align_method: str = "kalman") -> CaseResult:
    """Run one case end to end (see the module docstring); files go to ``out_dir``.

    ``imu_rate_hz`` overrides the configuration's IMU output rate; ``vehicle_path`` a TOML
    whose ``[vehicle]`` replaces the configuration's. The emulator writes the true
    trajectory (``SLUG.truth.npz``), which the navigation is compared with. ``align_s``:
    the device runs ``align_s`` longer, the first ``align_s`` seconds self-align
    (``nav.align``, ``align_method``) and the navigation starts from that estimate, so it
    lasts ``duration_s``; None: perfect alignment.
    """
    db = load_database()
    config = load_emulator_config(config_path, **({} if imu_rate_hz is None else {"rate_hz": imu_rate_hz}))
    config = with_vehicle(config, vehicle_path)
    errors = load_error_config(config_path)
    record_s = duration_s + (align_s or 0.0)
    sequence_id, motions = (None, None) if case.sequence is None else resolve_sequence(case.sequence, db)
    log_path = out_dir / f"{case.slug}.blf"
    decoded_path = out_dir / f"{case.slug}.npz"

    def progress(device_s: float) -> None:
        if progress_queue is not None:
            progress_queue.put((index, min(device_s, record_s)))

    channel = unique_virtual_channel(case.slug)
    host_bus = can.Bus(interface="virtual", channel=channel,
                       rx_queue_size=host_queue_frames(config.imu.rate_hz, fd))
    recorder = LogRecorder(log_path)
    try:
        with running_emulator(channel, config, fd=fd, seed=seed, speed=None,
                              truth_interval_s=TRUTH_INTERVAL_S) as node:
            link = DeviceLink(host_bus, db, ack_timeout_s=DEVICE_TIMEOUT_S)
            until = RecordUntil(recorder, link, record_s)
            link.taps.append(until)
            link.attach()
            session = DeviceSession(link, timeout_s=DEVICE_TIMEOUT_S)
            try:
                session.prepare()
                if motions is not None:
                    session.upload([m.code for m in motions], motions[0].start)
                if sequence_id is not None:
                    session.start(sequence_id)
                wall0 = time.monotonic()
                if session.watch(until=until.done, progress=progress):
                    raise CommandError(f"the device reported {', '.join(session.faults)}")
                wall_s = time.monotonic() - wall0
                recorder.stop()          # the log ends at the duration; then the gimbal is stopped
                reported_length = _reported_length(link.timeline)   # before STOP (IDLE reports none)
                session.end()
                session.stop()
            finally:
                link.close()
    finally:
        recorder.stop()
        host_bus.shutdown()
    timeline = link.timeline
    executed = [(s.motion, s.start_s, s.end_s) for s in timeline.motions()
                if s.start_s is not None and s.end_s is not None]
    dwells = [s.duration_s for s in timeline.dwells() if s.duration_s is not None]
    truth_path = out_dir / f"{case.slug}.truth.npz"
    node.truth.write(truth_path)
    summary = decode_log(log_path, decoded_path, db)
    stream = load_stream(decoded_path, host_dbc_version=dbc_version_text(db))
    truth = load_truth(truth_path)
    alignment, first_row = None, 0
    if align_s is not None:
        alignment = align(stream, align_s, align_method, errors.site.latitude_rad, errors.site.height_m, errors)
        first_row = alignment.last_counter - int(stream.sample_counter[0])
    nav = run_strapdown(stream.slices(first=first_row), stream.rate_hz, truth,
                        output_interval_s=NAV_OUTPUT_INTERVAL_S, gap_reasons=stream.gap_reasons,
                        total_samples=len(stream) - first_row, progress=False, alignment=alignment)
    nav.model = case.label
    return CaseResult(
        case=case, log_path=log_path, decoded_path=decoded_path, wall_s=wall_s,
        frames=recorder.frames_written, executed_motions=executed, executed_dwells_s=dwells,
        sequence_length=reported_length, imu_gaps=summary.gaps, nav=nav,
        truth_path=truth_path, config_path=config_path, alignment=alignment,
    )


def _reported_length(timeline) -> int:
    """SequenceLength of the latest DeviceStatus (0 before any)."""
    return 0 if timeline.last_status is None else int(timeline.last_status["SequenceLength"])


def check_case_duration(duration_s: float, flag: str = "--duration") -> float:
    """A case must last at least one navigation output interval (else there is nothing to compare)."""
    if duration_s < NAV_OUTPUT_INTERVAL_S:
        raise UsageError(f"{flag} {duration_s:g} s: a run must last at least {NAV_OUTPUT_INTERVAL_S:g} s "
                         "(one navigation output interval)")
    return duration_s


def run_cases(cases: list[Case], out_dir: Path, config_path: str | None, duration_s: float, *,
              fd: bool, seed: int, imu_rate_hz: int | None = None, workers: int = 2,
              show_progress: bool = True, vehicle_path: str | None = None, align_s: float | None = None,
              align_method: str = "kalman") -> list[CaseResult]:
    """Run ``cases`` in up to ``workers`` processes, with one progress bar in device hours."""
    out_dir.mkdir(parents=True, exist_ok=True)
    context = multiprocessing.get_context("spawn")
    manager = context.Manager()
    updates = manager.Queue()
    done_s = [0.0] * len(cases)
    total_h = len(cases) * (duration_s + (align_s or 0.0)) / 3600.0
    with ProcessPoolExecutor(max_workers=max(1, min(workers, len(cases))), mp_context=context) as pool, \
            tqdm(total=round(total_h, 3), unit="h", desc="emulated device time", disable=not show_progress,
                 bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} h [{elapsed}<{remaining}]") as bar:
        futures = [pool.submit(run_case, case, out_dir, config_path, duration_s, fd=fd, seed=seed,
                               imu_rate_hz=imu_rate_hz, progress_queue=updates, index=i,
                               vehicle_path=vehicle_path, align_s=align_s, align_method=align_method)
                   for i, case in enumerate(cases)]
        last_draw = time.monotonic()
        while not all(f.done() for f in futures):
            try:
                index, device_s = updates.get(timeout=0.2)
            except queue.Empty:
                continue
            done_s[index] = device_s
            if time.monotonic() - last_draw >= PROGRESS_INTERVAL_S:
                bar.n = round(sum(done_s) / 3600.0, 3)
                bar.refresh()
                last_draw = time.monotonic()
        results = [f.result() for f in futures]
        bar.n = round(total_h, 3)
        bar.refresh()
    manager.shutdown()
    return results



def add_vehicle_and_align_arguments(parser) -> None:
    """``--vehicle FILE``, ``--align S|none`` and ``--align-method`` of ``demo`` and ``compare``."""
    parser.add_argument("--vehicle", metavar="FILE",
                        help="a TOML whose [vehicle] table moves the vehicle (docs/config.md); "
                             "default: the --errors file's [vehicle], else static")
    parser.add_argument("--align", default="none", metavar="S|none",
                        help="self-align over the first S s of every run (the device runs S longer) and "
                             "navigate from the estimate; 'none' (default): perfect alignment")
    parser.add_argument("--align-method", default="kalman", choices=METHODS,
                        help="analytic or kalman (default) alignment")


def alignment_summary(result: CaseResult) -> dict | None:
    """The alignment report of a case (``nav.align.alignment_report``), None without alignment."""
    if result.alignment is None:
        return None
    errors = load_error_config(result.config_path)
    with np.load(result.decoded_path) as data:
        outer0, inner0 = float(data["gimbal_outer_deg"][0]), float(data["gimbal_inner_deg"][0])
    return alignment_report(result.alignment, load_truth(result.truth_path), errors, outer0, inner0)
