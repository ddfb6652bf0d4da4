"""Synthetic cycle records shared by the recorder and analysis tests."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hilctl.recorder.options import RecorderOptions
from hilctl.recorder.process import Recorder
from hilctl.recorder.record import cycle_dtype
from hilctl.recorder.ring import ShmRing


def random_records(n_joints: int, count: int, seed: int = 0, start_ns: int = 1_700_000_000_000_000_000) -> np.ndarray:
    """``count`` records with every field random (integers in range, floats incl. NaN in truth)."""
    rng = np.random.default_rng(seed)
    dt = cycle_dtype(n_joints)
    recs = np.zeros(count, dt)
    for name in dt.names or ():
        sub = recs[name]
        if sub.dtype.kind == "f":
            recs[name] = rng.normal(size=sub.shape)
        elif sub.dtype.kind in "ui":
            recs[name] = rng.integers(0, 200, size=sub.shape)
    recs["cycle"] = np.arange(count)
    recs["t_ns"] = start_ns + np.arange(count) * 1_000_000
    recs["t_s"] = np.arange(count) * 1e-3
    recs["q_true"][::7] = np.nan
    recs["watchdog_flags"] = rng.integers(0, 1 << 9, size=count)
    recs["overrun"] = rng.integers(0, 2, size=count)
    return recs


def ring_consumer(name: str, n_expected: int, out: Any) -> None:
    """Child-process body: attach to a ring and pop until ``n_expected`` records arrived."""
    ring = ShmRing.attach(name, cycle_dtype(2))
    got: list[int] = []
    while len(got) < n_expected:
        got += ring.pop_many(64)["cycle"].tolist()
    ring.close()
    out.put(got)


def record_run(
    out_dir: Path,
    count: int = 500,
    *,
    joints: Sequence[str] = ("shoulder", "elbow"),
    can: bool = True,
    urdf: str = "",
) -> tuple[Path, np.ndarray]:
    """A log written through the real Recorder: ``count`` random records (``q_true`` NaN in every
    7th), with ``can`` one classic frame per cycle (rx on even cycles) plus a 12-byte extended
    CAN FD frame and a watchdog event every 100 cycles."""
    recs = random_records(len(joints), count)
    rec = Recorder(
        out_dir,
        "run",
        len(joints),
        metadata={"rate_hz": "1000", "joints": json.dumps(list(joints))},
        profile_yaml="",
        options=RecorderOptions(can=can),
        urdf=urdf,
    )
    with rec:
        for i, r in enumerate(recs):
            rec.record(r)
            t = int(r["t_ns"])
            rec.can_frame(t, 0x181, bytes([i % 256, 1, 2]), rx=i % 2 == 0)
            if i % 100 == 0:
                rec.can_frame(t, 0x18FF0001, bytes(range(12)), is_extended=True, is_fd=True)
                rec.event("watchdog", t_ns=t, cycle=i, check="lateness", value=1e-3)
    return rec.log_path, recs


# ---- hostile files (tests/recorder/test_rec_hostile.py and bench/bench_recorder.py --hostile)

MCAP_MAGIC = b"\x89MCAP0\r\n"


def chunk_record(records: bytes, declared: int, compression: str = "zstd") -> bytes:
    """One MCAP chunk record holding ``records`` (compressed), declaring ``declared`` bytes inflated."""
    import struct

    import zstandard

    data = zstandard.ZstdCompressor().compress(records) if compression == "zstd" else records
    comp = compression.encode()
    body = struct.pack("<QQQI", 0, 0, declared, 0) + struct.pack("<I", len(comp)) + comp
    body += struct.pack("<Q", len(data)) + data
    return bytes([0x06]) + struct.pack("<Q", len(body)) + body


def hostile_logs(folder: Path, size: int = 1 << 20) -> dict[str, Path]:
    """Files of about ``size`` bytes built to make a reader work hard, by what they attack.

    - ``chunk-opcodes``: the chunk opcode byte over and over (every byte a resync candidate);
    - ``many-bombs``: small chunks of one 64 KiB record of zeros, each within the per-chunk ratio,
      adding up to far more than the file;
    - ``tiny-records``: chunks of empty records of an unknown opcode (the most records per byte);
    - ``schema-storm``: chunks of nothing but schema and channel records (each parsed by mcap);
    - ``random``: random bytes after the magic.
    """
    import struct

    rng = np.random.default_rng(0)
    out: dict[str, Path] = {}

    def fill(name: str, unit: bytes) -> None:
        path = folder / f"{name}.mcap"
        path.write_bytes(MCAP_MAGIC + unit * max(1, (size - len(MCAP_MAGIC)) // len(unit)))
        out[name] = path

    fill("chunk-opcodes", b"\x06")
    big = b"\x7f" + struct.pack("<Q", 65536 - 9) + bytes(65536 - 9)  # one 64 KiB record of zeros
    fill("many-bombs", chunk_record(big, len(big)))
    fill("tiny-records", chunk_record(b"\x7f" + bytes(8), 9, compression=""))
    name = b"s"
    schema = bytes([0x03]) + struct.pack("<Q", 2 + 4 + 1 + 4 + 3 + 4) + struct.pack("<HI", 1, 1) + name
    schema += struct.pack("<I", 3) + b"ros" + struct.pack("<I", 0)
    channel = bytes([0x04]) + struct.pack("<Q", 2 + 2 + 4 + 1 + 4 + 3 + 4)
    channel += struct.pack("<HHI", 1, 1, 1) + b"t" + struct.pack("<I", 3) + b"cdr" + struct.pack("<I", 0)
    storm = (schema + channel) * 200
    fill("schema-storm", chunk_record(storm, len(storm)))
    path = folder / "random.mcap"
    path.write_bytes(MCAP_MAGIC + rng.integers(0, 256, size, dtype=np.uint8).tobytes())
    out["random"] = path
    return out
