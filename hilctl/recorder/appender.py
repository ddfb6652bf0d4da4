"""``mcap.Writer.add_message`` for a chunked writer in a few Python operations: the same bytes.

The writer adds five messages or more per cycle record (the cycle, ``/hil/joints``, the
JointStates, ``/tf``), and mcap's ``add_message`` spends about 9 us on each (a ``Message`` object,
seven small writes and a seek in its record builder, the chunk's index, the file's statistics):
about 44 us of writer CPU per cycle record, most of a lock-step cycle's own length, on a host of
two cores (and in the control process itself with ``writer: thread``). ``MessageAppender.add``
keeps the same books and writes the record with one pack, so the file is byte for byte what
``add_message`` writes (``tests/recorder/test_rec_appender.py``). It reaches into the writer's
private state, so it looks for that state once and uses ``add_message`` where it is not there
(another mcap release than ``MCAP_VERSION``, or a writer without chunks).
"""

from __future__ import annotations

import struct
from importlib.metadata import version
from typing import Any

from mcap.records import MessageIndex
from mcap.writer import Writer

#: the mcap release whose private writer state ``_add`` follows step for step (constraints.txt pins it)
MCAP_VERSION = "1.6.0"
#: a Message record's opcode, length and fixed fields (channel id, sequence, log and publish time)
_HEADER = struct.Struct("<BQHIQQ")
_OPCODE_MESSAGE = 0x05
_FIXED_BYTES = 22


class MessageAppender:
    """Adds messages to one ``Writer``: ``add(channel_id, log_time, data, publish_time, sequence)``."""

    def __init__(self, writer: Writer) -> None:
        self._chunk: Any = getattr(writer, "_Writer__chunk_builder", None)
        self._stats: Any = getattr(writer, "_Writer__statistics", None)
        self._chunk_size: int = getattr(writer, "_Writer__chunk_size", 0)
        self._finalize: Any = getattr(writer, "_Writer__finalize_chunk", None)
        known = (
            version("mcap") == MCAP_VERSION
            and self._chunk is not None
            and self._stats is not None
            and self._finalize is not None
            and hasattr(self._chunk, "record_writer")
            and hasattr(self._chunk.record_writer, "_buffer")
        )
        self.fast = known
        self.add = self._add if known else self._library(writer)

    @staticmethod
    def _library(writer: Writer) -> Any:
        def add(channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
            writer.add_message(channel_id, log_time, data, publish_time, sequence)

        return add

    def _add(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        """``Writer.add_message`` with chunking on, step for step (mcap 1.6 ``writer.py``, ``_chunk_builder.py``)."""
        stats, chunk = self._stats, self._chunk
        if stats.message_count == 0 or log_time < stats.message_start_time:
            stats.message_start_time = log_time
        if log_time > stats.message_end_time:
            stats.message_end_time = log_time
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1
        if chunk.num_messages == 0 or log_time < chunk.message_start_time:
            chunk.message_start_time = log_time
        if log_time > chunk.message_end_time:
            chunk.message_end_time = log_time
        index = chunk.message_indices.get(channel_id)
        if index is None:
            index = chunk.message_indices[channel_id] = MessageIndex(channel_id=channel_id, records=[])
        buf = chunk.record_writer._buffer
        index.records.append((log_time, buf.tell()))
        chunk.num_messages += 1
        buf.write(_HEADER.pack(_OPCODE_MESSAGE, _FIXED_BYTES + len(data), channel_id, sequence, log_time, publish_time))
        buf.write(data)
        if buf.tell() > self._chunk_size:
            self._finalize()
