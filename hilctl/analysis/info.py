"""``hilctl info``: what a log holds, the way ``ros2 bag info`` says it, from the summary section.

The counts, channels, schemas and attachments come from each file's summary (statistics, channel
and attachment indexes); the metadata records and attachments are read by their offsets, and the
only messages decoded are the events on ``/rosout`` (a handful per run, in the chunks the chunk
index names). The cycle records are never decoded, so a long log answers about as fast as a
short one. A file without a summary (a run cut short) is read by the recovering reader instead.
"""

from __future__ import annotations

import json
import os
import struct
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.well_known import MessageEncoding
from mcap_ros2.decoder import DecoderFactory

from hilctl.analysis.profiles import profile_hash, stored_text
from hilctl.analysis.summary import link_event_counts
from hilctl.exceptions import RecorderError
from hilctl.recorder import ros2
from hilctl.recorder.decimate import decimation_of
from hilctl.recorder.reader import read_log, resolve_segments
from hilctl.recorder.writer import CYCLE_TOPIC, EVENTS_TOPIC, LEGACY_EVENTS_TOPIC, META_RESULT, META_RUN


def _events(reader: SeekingReader) -> list[dict[str, Any]]:
    """hilctl's events (JSON in ``rcl_interfaces/msg/Log.msg``) through the chunk index."""
    decoders = DecoderFactory()
    out: list[dict[str, Any]] = []
    for schema, channel, message in reader.iter_messages(topics=[EVENTS_TOPIC, LEGACY_EVENTS_TOPIC]):
        text: str | bytes = message.data
        if channel.topic == EVENTS_TOPIC:
            if schema is None or schema.name != ros2.LOG:
                continue
            decode = decoders.decoder_for(MessageEncoding.CDR, schema)
            log = decode(message.data) if decode is not None else None
            if log is None or not log.name.startswith("hilctl."):
                continue
            text = log.msg
        try:
            event = json.loads(text)
        except ValueError:
            continue
        if isinstance(event, dict):
            out.append(event)
    return out


class _NoSummary(Exception):
    """The file has no usable summary section: fall back to the recovering reader."""


def _file_info(path: Path, acc: dict[str, Any]) -> None:
    """Add one file's summary to ``acc`` (channels, counts, time span, metadata, attachments, events)."""
    with open(path, "rb") as f:
        if not os.path.isfile(path):
            raise RecorderError(f"{path}: not a regular file")
        try:
            reader = SeekingReader(f, validate_crcs=False)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise _NoSummary
            stats = summary.statistics
            for ch_id, ch in summary.channels.items():
                schema = summary.schemas.get(ch.schema_id)
                row = acc["channels"].setdefault(
                    ch.topic,
                    {
                        "messages": 0,
                        "schema": schema.name if schema is not None else "",
                        "schema_encoding": schema.encoding if schema is not None else "",
                        "message_encoding": ch.message_encoding,
                    },
                )
                row["messages"] += stats.channel_message_counts.get(ch_id, 0)
            if stats.message_count:
                acc["start_ns"] = min(acc.get("start_ns", stats.message_start_time), stats.message_start_time)
                acc["end_ns"] = max(acc.get("end_ns", stats.message_end_time), stats.message_end_time)
            acc["chunks"] += stats.chunk_count
            for md in reader.iter_metadata():
                acc["metadata"].setdefault(md.name, {}).update(md.metadata)
            for att in reader.iter_attachments():
                acc["attachments"].setdefault(att.name, {"media_type": att.media_type, "bytes": len(att.data)})
                acc["attachment_data"].setdefault(att.name, att.data)
            acc["events"] += _events(reader)
        except (McapError, ValueError, EOFError, struct.error) as exc:
            raise _NoSummary from exc
    acc["bytes"] += path.stat().st_size


def _from_recovery(paths: list[Path], acc: dict[str, Any]) -> None:
    """What the recovering reader finds in files without a summary (it decodes the cycles)."""
    log = read_log(paths)
    acc["recovered"] = True
    acc["recovery"] = log.truncated_reason
    acc["metadata"], acc["events"] = log.metadata, log.events
    acc["attachment_data"] = log.attachments
    acc["attachments"] = {k: {"media_type": "", "bytes": len(v)} for k, v in log.attachments.items()}
    acc["channels"] = {
        CYCLE_TOPIC: {"messages": len(log.cycles), "schema": "", "schema_encoding": "", "message_encoding": "cdr"}
    }
    if len(log.cycles):
        acc["start_ns"], acc["end_ns"] = int(log.cycles["t_ns"][0]), int(log.cycles["t_ns"][-1])
    acc["bytes"] = sum(p.stat().st_size for p in paths)


def _iso(t_ns: int | None) -> str | None:
    return datetime.fromtimestamp(t_ns / 1e9, UTC).isoformat() if t_ns is not None else None


def log_info(path: Path) -> dict[str, Any]:
    """The info report (JSON-ready) of a log, or of every segment of a rotated run."""
    paths = resolve_segments(Path(path))
    acc: dict[str, Any] = {
        "channels": {},
        "metadata": {},
        "attachments": {},
        "attachment_data": {},
        "events": [],
        "chunks": 0,
        "bytes": 0,
        "recovered": False,
        "recovery": None,
    }
    try:
        for p in paths:
            _file_info(p, acc)
    except _NoSummary:
        _from_recovery(paths, acc)
    except OSError as exc:
        raise RecorderError(f"cannot read {path}: {exc}") from exc
    run, result = acc["metadata"].get(META_RUN, {}), acc["metadata"].get(META_RESULT, {})
    start, end = acc.get("start_ns"), acc.get("end_ns")
    span_s = (end - start) / 1e9 if start is not None and end is not None else 0.0
    cycles = acc["channels"].get(CYCLE_TOPIC, {}).get("messages", 0)
    rate = float(run["rate_hz"]) if "rate_hz" in run else None
    text = stored_text(acc["attachment_data"])
    states = [e["state"] for e in acc["events"] if e.get("kind") == "state" and "state" in e]
    every = decimation_of(acc["metadata"])  # a decimated log's cycle stands for N
    duration = cycles * every / rate if rate else span_s
    for row in acc["channels"].values():
        row["rate_hz"] = row["messages"] / duration if duration > 0 else None
    if not result:
        acc["recovered"] = True
    return {
        "files": [str(p) for p in paths],
        "bytes": acc["bytes"],
        "profile": run.get("profile_name"),
        "profile_sha256": profile_hash(text) if text is not None else None,
        "deployment_id": run.get("deployment_id"),
        "controller": run.get("controller"),
        "clock": run.get("clock"),
        "link": run.get("link"),
        "version": run.get("version"),
        "start": _iso(start),
        "end": _iso(end),
        "duration_s": duration,
        "cycles": cycles,
        "rate_hz": rate,
        "decimation": every,
        "chunks": acc["chunks"],
        "channels": dict(sorted(acc["channels"].items())),
        "attachments": acc["attachments"],
        "exit": {
            "clean": result.get("clean") == "true" if result else None,
            "reason": result.get("reason"),
            "final_state": states[-1] if states else None,
            "states": states,
        },
        "faults": [e for e in acc["events"] if e.get("kind") == "fault"],
        "link_events": link_event_counts(acc["events"]),
        "records_dropped": int(result["records_dropped"]) if "records_dropped" in result else None,
        "recovered": bool(acc["recovered"]),
        "recovery": acc["recovery"],
    }


def _size(n: int) -> str:
    size = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if size < 1024 or unit == "GiB":
            return f"{size:.1f} {unit}" if unit != "B" else f"{n} B"
        size /= 1024
    return f"{n} B"


def format_info(info: dict[str, Any]) -> list[str]:
    """``ros2 bag info``-style lines."""
    ex = info["exit"]
    sha = info["profile_sha256"]
    rate = f" at {info['rate_hz']:g} Hz" if info["rate_hz"] else ""
    dropped = info["records_dropped"]
    lines = [
        f"Files:        {', '.join(info['files'])}",
        f"Size:         {_size(info['bytes'])} ({info['chunks']} chunks)",
        f"Profile:      {info['profile']}" + (f" (sha256 {sha[:16]})" if sha else ""),
        f"Deployment:   {info['deployment_id']} ({info['controller']}, {info['clock']}, link {info['link']})",
        f"Start:        {info['start']}",
        f"End:          {info['end']}",
        f"Duration:     {info['duration_s']:.3f} s",
        f"Cycles:       {info['cycles']}{rate}"
        + (f" (decimated: 1 cycle in {info['decimation']} kept)" if info.get("decimation", 1) > 1 else "")
        + (f", {dropped} dropped" if dropped is not None else ", dropped: unknown"),
        f"Exit:         {ex['reason'] or 'no final record'}"
        + (f", final state {ex['final_state']}" if ex["final_state"] else ""),
        f"Faults:       {len(info['faults'])}"
        + "".join(f"\n  {f.get('cause') or f.get('message') or json.dumps(f)}" for f in info["faults"]),
        "Link events:  "
        + (", ".join(f"{k} {v}" for k, v in info["link_events"].items()) if info["link_events"] else "none"),
        "Recovered:    "
        + (
            f"yes ({info['recovery']})"
            if info["recovered"] and info["recovery"]
            else "yes (no final record)"
            if info["recovered"]
            else "no"
        ),
        f"Messages:     {sum(c['messages'] for c in info['channels'].values())}",
        "Channels:",
    ]
    width = max((len(t) for t in info["channels"]), default=0)
    for topic, c in info["channels"].items():
        hz = f"{c['rate_hz']:8.1f} Hz" if c["rate_hz"] is not None else "       - Hz"
        lines.append(f"  {topic:<{width}}  {c['messages']:>8} msgs {hz}  {c['schema']} ({c['schema_encoding']})")
    lines.append("Attachments:")
    for name, a in info["attachments"].items():
        lines.append(f"  {name} ({a['media_type']}, {_size(a['bytes'])})")
    return lines
