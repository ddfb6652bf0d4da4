"""A finished run's log rewritten at a lower rate: what a campaign keeps with ``--log decimated``.

Every ``every``-th cycle (cycle number % every == 0) of the per-cycle topics (``/hil/cycle``,
``/hil/joints``, the JointState topics) is kept; events, ``/tf`` (already 50 Hz), the robot
description, CAN frames, the attachments and the metadata records are copied whole, and a
``hilctl.decimation`` record says what was left out. The result is one ordinary hilctl MCAP, so
``hilctl info``/``analyze`` read it as they read any log (``summarize`` scales its counts by
``every``). The file replaces the run's first segment (the others are removed): written beside it,
then renamed over it, so a crash leaves the full log or the decimated one, never half of one.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
from mcap.well_known import Profile
from mcap.writer import CompressionType, Writer

import hilctl
from hilctl.exceptions import RecorderError
from hilctl.recorder import native, ros2
from hilctl.recorder.reader import _read_file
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
    kept = total = 0
    header = struct.Struct("<IQQ")  # a message record's sequence, log time, publish time
    with os.fdopen(fd, "wb") as out:
        w = Writer(out, chunk_size=_CHUNK_BYTES, compression=CompressionType.ZSTD)
        w.start(profile=Profile.ROS2, library=f"hilctl/{hilctl.__version__}")
        metadata: dict[str, dict[str, str]] = {}
        for index, path in enumerate(paths):
            content = _read_file(path)
            schemas = {sid: w.register_schema(sc.name, sc.encoding, sc.data) for sid, sc in content.schemas.items()}
            channels = {
                cid: w.register_channel(ch.topic, ch.message_encoding, schemas.get(ch.schema_id, 0), dict(ch.metadata))
                for cid, ch in content.channels.items()
            }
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
            "rule": f"per-cycle topics keep cycle % {every} == 0; events, /tf, CAN frames and attachments whole",
        }
        for name, record in metadata.items():
            w.add_metadata(name, record)
        w.finish()  # type: ignore[no-untyped-call]
    os.replace(tmp, target)
    for extra in paths[1:]:
        extra.unlink(missing_ok=True)
    return target
