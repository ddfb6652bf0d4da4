"""A finished run's log rewritten at a lower rate: what a campaign keeps with ``--log decimated``.

Every ``every``-th cycle (cycle number % every == 0) of the per-cycle topics (``/hil/cycle``,
``/hil/joints``, the JointState topics) is kept; events, ``/tf`` (already 50 Hz), the robot
description, CAN frames, the attachments and the metadata records are copied whole, and a
``hilctl.decimation`` record says what was left out and holds the full run's cycle, overrun and
watchdog counts. The result is one ordinary hilctl MCAP, so ``hilctl info``/``analyze`` read it
as they read any log (``summarize`` scales its time counts by ``every`` and takes those counts
from the record). The file replaces the run's first segment (the others are removed): written
beside it, then renamed over it, so a crash leaves the full log or the decimated one, never half
of one.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path
from typing import BinaryIO

import numpy as np
from mcap.well_known import Profile
from mcap.writer import CompressionType, Writer

import hilctl
from hilctl.exceptions import RecorderError
from hilctl.recorder import native, ros2
from hilctl.recorder.reader import _cycles, _read_file
from hilctl.recorder.writer import CYCLE_TOPIC, LOG_FILE_MODE

#: the metadata record a decimated log carries
META_DECIMATION = "hilctl.decimation"
#: topics with one message per cycle (sequence = the cycle number): the ones decimated
PER_CYCLE_TOPICS = frozenset({CYCLE_TOPIC, native.JOINTS_TOPIC, *ros2.JOINT_STATE_TOPICS})
_CHUNK_BYTES = 64 * 1024


def decimation_of(metadata: dict[str, dict[str, str]]) -> int:
    """The kept-one-in-N factor of a log's metadata (1: not decimated)."""
    return int(metadata.get(META_DECIMATION, {}).get("every", "1"))


def decimate_log(paths: list[Path], every: int) -> Path:
    """Rewrite a finished run (its segment files, in order) keeping one cycle in ``every``.

    Through the reader's chunk walk (``_read_file``: every message's channel and payload offset
    in one pass) and a numpy pick of the kept sequence numbers: ~0.2 s for 30 s at 1 kHz, where
    the mcap library's per-message iteration took 2.3 s.
    """
    if every < 1:
        raise RecorderError(f"decimation factor must be >= 1, got {every}")
    target = paths[0]
    tmp = target.with_name(target.name + ".decimating")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW | os.O_CLOEXEC, LOG_FILE_MODE)
    try:
        with os.fdopen(fd, "wb") as out:
            _write(out, paths, every)
        os.replace(tmp, target)
    except BaseException:  # a half-written file must not stay beside the log
        tmp.unlink(missing_ok=True)
        raise
    for extra in paths[1:]:
        extra.unlink(missing_ok=True)
    return target


def _write(out: BinaryIO, paths: list[Path], every: int) -> None:
    """The decimated log of ``paths`` into ``out``."""
    kept = total = overruns = 0
    fired = np.zeros(32, np.int64)  # cycles in which each bit of watchdog_flags was set
    header = struct.Struct("<IQQ")  # a message record's sequence, log time, publish time
    w = Writer(out, chunk_size=_CHUNK_BYTES, compression=CompressionType.ZSTD)
    w.start(profile=Profile.ROS2, library=f"hilctl/{hilctl.__version__}")
    metadata: dict[str, dict[str, str]] = {}
    known: dict[tuple[object, ...], int] = {}  # output schema and channel ids by what they declare
    for index, path in enumerate(paths):
        content = _read_file(path)
        cycles = _cycles(content, path)
        if cycles is not None:  # the full run's counts, which the kept cycles cannot give
            bits = (cycles["watchdog_flags"][:, None] >> np.arange(32, dtype=np.uint32)) & 1
            fired += bits.sum(axis=0, dtype=np.int64)
            overruns += int(np.count_nonzero(cycles["overrun"]))
        # each segment declares the run's schemas and channels again: the output has one of each
        schemas: dict[int, int] = {}
        for sid, sc in content.schemas.items():
            key: tuple[object, ...] = ("schema", sc.name, sc.encoding, sc.data)
            if key not in known:
                known[key] = w.register_schema(sc.name, sc.encoding, sc.data)
            schemas[sid] = known[key]
        channels: dict[int, int] = {}
        for cid, ch in content.channels.items():
            schema = schemas.get(ch.schema_id, 0)
            key = ("channel", ch.topic, ch.message_encoding, schema)
            if key not in known:
                known[key] = w.register_channel(ch.topic, ch.message_encoding, schema, dict(ch.metadata))
            channels[cid] = known[key]
        per_cycle = [cid for cid, ch in content.channels.items() if ch.topic in PER_CYCLE_TOPICS]
        cycle_ids = [cid for cid, ch in content.channels.items() if ch.topic == CYCLE_TOPIC]
        for data, rows in content.chunks:
            buf = np.frombuffer(data, np.uint8)
            seq = buf[(rows[:, 1:2] - 20) + np.arange(4)].copy().view("<u4").ravel()
            decimated = np.isin(rows[:, 0], per_cycle)
            keep = ~decimated | (seq % every == 0)
            is_cycle = np.isin(rows[:, 0], cycle_ids)
            total += int(is_cycle.sum())
            kept += int((is_cycle & keep).sum())
            for cid, off, length in rows[keep].tolist():
                sequence, log_time, publish_time = header.unpack_from(data, off - 20)
                w.add_message(
                    channels[cid],
                    log_time=log_time,
                    data=data[off : off + length],
                    publish_time=publish_time,
                    sequence=sequence,
                )
        for md in content.metadata:
            metadata.setdefault(md.name, {}).update(md.metadata)
        if index == 0:
            for att in content.attachments:
                w.add_attachment(att.create_time, att.log_time, att.name, att.media_type, att.data)
    metadata.get("hilctl", {}).pop("segment", None)
    metadata[META_DECIMATION] = {
        "every": str(every),
        "cycles_kept": str(kept),
        "cycles_recorded": str(total),
        # counts over every recorded cycle (summarize prefers them): overruns and, per set
        # bit of watchdog_flags (its value, as text), the cycles in which it was set
        "overruns": str(overruns),
        "watchdog_bits": json.dumps({str(1 << b): int(fired[b]) for b in np.flatnonzero(fired)}),
        "rule": f"per-cycle topics keep cycle % {every} == 0; events, /tf, CAN frames and attachments whole",
    }
    for name, record in metadata.items():
        w.add_metadata(name, record)
    w.finish()  # type: ignore[no-untyped-call]
