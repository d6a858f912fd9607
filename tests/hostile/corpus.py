"""A generated corpus of damaged CAN logs, made from real recordings of the emulator.

``record_bases`` runs the emulator (in-process, virtual bus, the product's whole path:
``host_tools.emulation.cases.run_case``) for a few seconds of device time, classic and
CAN FD, and writes each recording in every log format python-can reads here. ``damaged``
derives the corpus from them, seeded so that a failure can be replayed:

truncated at many offsets, bit flips, random bytes over a span, garbage appended,
mixed and wrong suffixes (one format's bytes under another's name), random IDs and
payloads, frames reversed, shuffled, jumbled (each 6 in another order, as a starved SMP
kernel delivered vcan frames once) and doubled (a log appended to itself), CRLF line
ends, a UTF-8 byte-order mark, empty and header-only files.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from pathlib import Path

import can

BASE_SECONDS = 2.5                       # device time of each recording (the boot and the first motion)
FORMATS = (".log", ".blf", ".asc", ".csv", ".mf4")
TEXT_FORMATS = (".log", ".asc", ".csv")


@dataclass(frozen=True)
class Damaged:
    """One corpus entry: a name saying how it was made, and the file."""

    name: str
    path: Path


def record_bases(folder: Path) -> dict[str, Path]:
    """{"classic.blf": path, "classic.log": ..., "fd.blf": ...}: real recordings in every format."""
    from host_tools.emulation.cases import Case, run_case

    folder.mkdir(parents=True, exist_ok=True)
    bases: dict[str, Path] = {}
    for kind, fd in (("classic", False), ("fd", True)):
        result = run_case(Case(f"RINS OPT8 {kind}", "OPT8", kind), folder, None, BASE_SECONDS, fd=fd, seed=1)
        frames = list(can.LogReader(result.log_path))
        bases[f"{kind}.blf"] = result.log_path
        for suffix in FORMATS:
            if suffix == ".blf":
                continue
            path = folder / f"{kind}{suffix}"
            write_frames(path, frames)
            bases[f"{kind}{suffix}"] = path
    return bases


def write_frames(path: Path, frames: list[can.Message]) -> Path:
    """Write ``frames`` with python-can's writer for ``path``'s suffix."""
    with can.Logger(path) as writer:
        for msg in frames:
            writer.on_message_received(msg)
    return path


def _frames(path: Path) -> list[can.Message]:
    return list(can.LogReader(path))


def _bytes_variant(out: Path, name: str, data: bytes, suffix: str) -> Damaged:
    path = out / f"{name}{suffix}"
    path.write_bytes(data)
    return Damaged(name + suffix, path)


def damaged(bases: dict[str, Path], out: Path, *, large: bool = False, seed: int = 16) -> list[Damaged]:
    """The corpus (fast by default: a few of each kind; ``large``: many more offsets and seeds)."""
    rng = random.Random(seed)
    out.mkdir(parents=True, exist_ok=True)
    corpus: list[Damaged] = []
    kinds = ("classic", "fd")
    offsets = 24 if large else 2
    flips = (1, 4, 32, 256) if large else (8,)
    for kind in kinds:
        for suffix in FORMATS if large or kind == "classic" else (".log", ".blf"):
            base = bases[f"{kind}{suffix}"]
            data = base.read_bytes()
            stem = f"{kind}{suffix.replace('.', '_')}"
            # truncated at many offsets (never at 0 or the end)
            for i in range(1, offsets + 1):
                cut = max(1, min(len(data) - 1, int(len(data) * i / (offsets + 1)) + rng.randrange(-7, 8)))
                corpus.append(_bytes_variant(out, f"{stem}_cut{cut}", data[:cut], suffix))
            # bit flips
            for n in flips:
                flipped = bytearray(data)
                for _ in range(n):
                    bit = rng.randrange(len(flipped) * 8)
                    flipped[bit // 8] ^= 1 << (bit % 8)
                corpus.append(_bytes_variant(out, f"{stem}_flip{n}", bytes(flipped), suffix))
            # random bytes over a span
            span = bytearray(data)
            start = rng.randrange(len(span) // 4, len(span) // 2)
            span[start:start + 64] = rng.randbytes(64)
            corpus.append(_bytes_variant(out, f"{stem}_random_span", bytes(span), suffix))
            # garbage appended
            corpus.append(_bytes_variant(out, f"{stem}_garbage", data + rng.randbytes(1000), suffix))
            if suffix in TEXT_FORMATS:
                corpus.append(_bytes_variant(out, f"{stem}_crlf", data.replace(b"\n", b"\r\n"), suffix))
                corpus.append(_bytes_variant(out, f"{stem}_bom", b"\xef\xbb\xbf" + data, suffix))
                corpus.append(_bytes_variant(out, f"{stem}_textline", data + b"this is not a frame\n", suffix))
        # one format's bytes under every other name
        for real in (".blf", ".log") if not large else FORMATS:
            for named in FORMATS if large else (".log", ".asc", ".csv", ".blf"):
                if named != real and (large or kind == "classic"):
                    data = bases[f"{kind}{real}"].read_bytes()
                    corpus.append(_bytes_variant(out, f"{kind}{real.replace('.', '_')}_as", data, named))
        # frame-level damage, through python-can's writers
        frames = _frames(bases[f"{kind}.blf"])
        for suffix in (".log",) if not large else FORMATS:
            tag = f"{kind}{suffix.replace('.', '_')}"
            corpus.append(Damaged(f"{tag}_reversed", write_frames(out / f"{tag}_reversed{suffix}", frames[::-1])))
            shuffled = frames[:]
            rng.shuffle(shuffled)
            corpus.append(Damaged(f"{tag}_shuffled", write_frames(out / f"{tag}_shuffled{suffix}", shuffled)))
            jumbled = [m for start in range(0, len(frames), 6) for m in rng.sample(frames[start:start + 6],
                                                                                  len(frames[start:start + 6]))]
            corpus.append(Damaged(f"{tag}_jumbled", write_frames(out / f"{tag}_jumbled{suffix}", jumbled)))
            doubled = frames + [_shifted(m, frames[-1].timestamp + 0.01) for m in frames]
            corpus.append(Damaged(f"{tag}_doubled", write_frames(out / f"{tag}_doubled{suffix}", doubled)))
            noise = _random_frames(rng, 400 if large else 60, fd=(kind == "fd"), t0=frames[0].timestamp)
            mixed = sorted(frames + noise, key=lambda m: m.timestamp)
            corpus.append(Damaged(f"{tag}_random_frames", write_frames(out / f"{tag}_random_frames{suffix}", mixed)))
            corpus.append(Damaged(f"{tag}_only_random", write_frames(out / f"{tag}_only_random{suffix}", noise)))
    for suffix in FORMATS if large else (".log", ".blf", ".mf4"):
        corpus.append(_bytes_variant(out, "empty", b"", suffix))
        corpus.append(_bytes_variant(out, "random_bytes", rng.randbytes(3000), suffix))
    return corpus


def _shifted(msg: can.Message, t0: float) -> can.Message:
    """The same frame with its timestamp moved on by ``t0`` (a log appended to itself)."""
    return can.Message(timestamp=msg.timestamp + t0, arbitration_id=msg.arbitration_id, data=msg.data,
                       is_extended_id=msg.is_extended_id, is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch,
                       is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame, channel=msg.channel)


def _random_frames(rng: random.Random, n: int, *, fd: bool, t0: float) -> list[can.Message]:
    """Random IDs (half of them the DBC's) and payloads of random length."""
    known = (0x10, 0x11, 0x12, 0x13, 0x14, 0x18, 0x90, 0x100, 0x101, 0x102, 0x700)
    frames = []
    for i in range(n):
        frame_id = rng.choice(known) if rng.random() < 0.5 else rng.randrange(0x800)
        is_fd = fd and rng.random() < 0.5
        length = rng.choice((0, 1, 8, 12, 16, 20, 24, 32, 48, 64)) if is_fd else rng.randrange(9)
        frames.append(can.Message(timestamp=t0 + 0.001 * i, arbitration_id=frame_id, data=rng.randbytes(length),
                                  is_extended_id=False, is_fd=is_fd, bitrate_switch=is_fd))
    return frames
