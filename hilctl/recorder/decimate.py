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
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from hilctl.exceptions import RecorderError
from hilctl.recorder import native, ros2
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
    """Rewrite a finished run (its segment files, in order) keeping one cycle in ``every``."""
    if every < 1:
        raise RecorderError(f"decimation factor must be >= 1, got {every}")
    target = paths[0]
    tmp = target.with_name(target.name + ".decimating")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW | os.O_CLOEXEC, LOG_FILE_MODE)
    kept = total = 0
    with os.fdopen(fd, "wb") as out:
        w = Writer(out, chunk_size=_CHUNK_BYTES, compression=CompressionType.ZSTD)
        schemas: dict[int, int] = {}
        channels: dict[tuple[int, int], int] = {}  # (file index, channel id) -> new id
        metadata: dict[str, dict[str, str]] = {}
        started = False
        for index, path in enumerate(paths):
            with open(path, "rb") as f:
                reader = make_reader(f)
                header = reader.get_header()
                if not started:
                    w.start(profile=header.profile, library=header.library)
                    started = True
                for schema, channel, message in reader.iter_messages(log_time_order=False):
                    if channel.topic in PER_CYCLE_TOPICS:
                        total += channel.topic == CYCLE_TOPIC
                        if message.sequence % every:
                            continue
                        kept += channel.topic == CYCLE_TOPIC
                    key = (index, channel.id)
                    if key not in channels:
                        sid = 0
                        if schema is not None:
                            if schema.id not in schemas:
                                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
                            sid = schemas[schema.id]
                        channels[key] = w.register_channel(
                            channel.topic, channel.message_encoding, sid, dict(channel.metadata)
                        )
                    w.add_message(
                        channels[key],
                        log_time=message.log_time,
                        data=message.data,
                        publish_time=message.publish_time,
                        sequence=message.sequence,
                    )
                for md in reader.iter_metadata():
                    metadata.setdefault(md.name, {}).update(md.metadata)
                if index == 0:
                    for att in reader.iter_attachments():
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
