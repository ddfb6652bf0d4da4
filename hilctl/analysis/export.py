"""``hilctl export``: a log in the formats the field's tools already read.

The cycle records become one table (CSV, or Parquet with the ``export`` extra) whose column names
carry the joint and the unit (``q_shoulder_rad``, ``tau_cmd_elbow_nm``), so a spreadsheet or
pandas needs no schema. Columns follow the record's fields by name and shape, so fields added to
``cycle_dtype`` export without changes here. CAN frames go through python-can's own writers
(candump log, Vector ASC, BLF): whatever replays or plots those files reads ours.
"""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Sequence
from pathlib import Path

import can
import numpy as np

from hilctl.exceptions import ExportError
from hilctl.recorder.reader import RunLog, read_log
from hilctl.recorder.ros2 import joint_names
from hilctl.recorder.writer import CAN_FD_TOPIC, CAN_TOPIC, CYCLE_TOPIC, EVENTS_TOPIC

#: file suffix per format (the default output is the log's path with it)
SUFFIXES = {"csv": ".csv", "parquet": ".parquet", "candump": ".log", "asc": ".asc", "blf": ".blf"}
#: python-can writer per CAN format
_CAN_WRITERS: dict[str, type[can.io.generic.MessageWriter]] = {
    "candump": can.CanutilsLogWriter,
    "asc": can.ASCWriter,
    "blf": can.BLFWriter,
}
#: unit suffix of per-joint fields (fields not listed are unitless or carry the unit already)
UNITS = {
    "q": "rad",
    "q_filt": "rad",
    "q_d": "rad",
    "qdot_d": "rad_s",
    "e": "rad",
    "r": "rad_s",
    "tau_cmd": "nm",
    "tau_applied": "nm",
    "tau_meas": "nm",
    "q_true": "rad",
    "qdot_true": "rad_s",
}
#: per-joint state vectors stored joint-major: the unit of each component
STATE_UNITS = {"xhat": ("rad", "rad_s", "")}  # observer position, velocity, scaled disturbance
_UNSAFE = re.compile(r"[^A-Za-z0-9_]+")


def _column(*parts: str) -> str:
    return "_".join(p for p in parts if p)


def cycle_table(log: RunLog) -> dict[str, np.ndarray]:
    """The cycle records as named 1-D columns, in record field order."""
    c = log.cycles
    n = log.n_joints
    joints = [_UNSAFE.sub("_", j) for j in joint_names(log.metadata.get("hilctl", {}), n)]
    table: dict[str, np.ndarray] = {}
    for name in c.dtype.names or ():
        col = c[name]
        width = int(np.prod(col.shape[1:]))
        if col.ndim == 1:
            table[name] = col
        elif width == n:
            for j, joint in enumerate(joints):
                table[_column(name, joint, UNITS.get(name, ""))] = col[:, j]
        elif width % n == 0:  # joint-major: component k of joint j at j * (width // n) + k
            per = width // n
            units = STATE_UNITS.get(name, ("",) * per)
            for j, joint in enumerate(joints):
                for k in range(per):
                    table[_column(f"{name}{k + 1}", joint, units[k])] = col[:, j * per + k]
        else:
            for i in range(width):
                table[f"{name}_{i}"] = col.reshape(len(c), -1)[:, i]
    return table


def events_table(log: RunLog) -> dict[str, np.ndarray]:
    """The events: log time, cycle, kind, and the remaining fields as JSON text."""
    rest = [{k: v for k, v in e.items() if k not in ("t_ns", "cycle", "kind")} for e in log.events]
    return {
        "t_ns": np.array([e["t_ns"] for e in log.events], np.int64),
        "cycle": np.array([e["cycle"] for e in log.events], np.uint64),
        "kind": np.array([e["kind"] for e in log.events], object),
        "fields_json": np.array([json.dumps(r, separators=(",", ":")) for r in rest], object),
    }


def write_csv(table: dict[str, np.ndarray], path: Path) -> None:
    """One header row of column names, then one row per record (floats round-trip exactly)."""
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(table)
        out.writerows(zip(*(col.tolist() for col in table.values())))


def write_parquet(table: dict[str, np.ndarray], path: Path) -> None:
    """A zstd-compressed Parquet file (needs pyarrow: the ``export`` extra)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ExportError("Parquet export needs pyarrow: pip install 'hilctl[export]'") from None
    pq.write_table(pa.table(table), path, compression="zstd")


def write_can(frames: np.ndarray, path: Path, fmt: str) -> None:
    """Frames of ``can_dtype()`` through python-can's writer for ``fmt``."""
    writer = _CAN_WRITERS[fmt](path)
    try:
        for t_ns, ident, ext, fd, rx, length, data in zip(
            frames["t_ns"].tolist(),
            frames["arbitration_id"].tolist(),
            frames["is_extended"].tolist(),
            frames["is_fd"].tolist(),
            frames["is_rx"].tolist(),
            frames["length"].tolist(),
            frames["data"],
        ):
            writer.on_message_received(
                can.Message(
                    timestamp=t_ns / 1e9,
                    arbitration_id=ident,
                    is_extended_id=bool(ext),
                    is_fd=bool(fd),
                    is_rx=bool(rx),
                    dlc=length,
                    data=data[:length].tobytes(),
                )
            )
    finally:
        writer.stop()


def _one_table(log: RunLog, topics: Sequence[str]) -> dict[str, np.ndarray]:
    tables = {CYCLE_TOPIC: cycle_table, EVENTS_TOPIC: events_table}
    if len(topics) != 1 or topics[0] not in tables:
        raise ExportError(f"a table holds one topic: {CYCLE_TOPIC} (default) or {EVENTS_TOPIC}")
    return tables[topics[0]](log)


def _selected_frames(log: RunLog, topics: Sequence[str]) -> np.ndarray:
    if log.can_frames is None:
        raise ExportError(f"{log.path}: no {CAN_TOPIC} channel (CAN frames are recorded only with recorder.can: true)")
    wanted = {CAN_TOPIC: 0, CAN_FD_TOPIC: 1}
    unknown = set(topics) - wanted.keys()
    if unknown:
        raise ExportError(f"CAN formats take {CAN_TOPIC} and/or {CAN_FD_TOPIC}, not {sorted(unknown)}")
    frames = log.can_frames
    return frames[np.isin(frames["is_fd"], [wanted[t] for t in topics])]


def export(log_path: Path, fmt: str, *, out: Path | None = None, topics: Sequence[str] | None = None) -> Path:
    """Write ``log_path`` (a file or a rotated run) as ``fmt``; returns the file written."""
    if fmt not in SUFFIXES:
        raise ValueError(f"format {fmt!r}: expected one of {', '.join(SUFFIXES)}")
    log = read_log(log_path)
    out = out if out is not None else Path(log_path).with_suffix(SUFFIXES[fmt])
    if fmt in _CAN_WRITERS:
        write_can(_selected_frames(log, topics or (CAN_TOPIC, CAN_FD_TOPIC)), out, fmt)
        return out
    table = _one_table(log, topics or (CYCLE_TOPIC,))
    (write_csv if fmt == "csv" else write_parquet)(table, out)
    return out
