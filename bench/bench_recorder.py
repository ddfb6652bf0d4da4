"""Recorder costs: ring push (the only part on the control loop's hot path), CDR encode, the
JointState encoder against mcap_ros2's serializer, writer process throughput (every channel:
cycle + three JointState messages per record), file size, and bulk decode speed. Prints figures;
asserts nothing.

Run: python bench/bench_recorder.py [--records N] [--joints N] [--chunks | --hostile]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap_ros2._dynamic import serialize_dynamic

from hilctl.recorder import ros2
from hilctl.recorder.msgdefs import full_text
from hilctl.recorder.options import RecorderOptions
from hilctl.recorder.process import Recorder
from hilctl.recorder.reader import read_log
from hilctl.recorder.record import cycle_layout, record_buffer
from hilctl.recorder.ring import ShmRing


def _ns_stats(samples: np.ndarray) -> str:
    return f"median {np.median(samples):6.0f} ns   p99 {np.percentile(samples, 99):6.0f} ns"


def _realistic(n: int, count: int) -> np.ndarray:
    """Smooth signals like a tracking run (compresses like a real log, unlike white noise)."""
    recs = np.zeros(count, cycle_layout(n).dtype)
    t = np.arange(count) * 1e-3
    recs["cycle"], recs["t_s"] = np.arange(count), t
    recs["t_ns"] = 1_700_000_000_000_000_000 + np.arange(count) * 1_000_000
    rng = np.random.default_rng(0)
    for name in (
        "q",
        "q_filt",
        "q_d",
        "qdot_d",
        "e",
        "r",
        "chi",
        "tau_cmd",
        "tau_applied",
        "tau_meas",
        "q_true",
        "qdot_true",
    ):
        recs[name] = np.sin(t[:, None] * (1 + np.arange(n))) + 1e-4 * rng.normal(size=(count, n))
    recs["xhat"] = np.repeat(recs["q"], 3, axis=1)
    recs["nn_norm"] = np.sqrt(t)
    recs["lateness_s"] = np.abs(rng.normal(2e-5, 1e-5, count))
    recs["compute_s"] = np.abs(rng.normal(1e-4, 2e-5, count))
    return recs


def _joint_state_ratio(recs: np.ndarray, rounds: int = 7, batch: int = 2000) -> str:
    """mcap_ros2's dynamic serializer vs ours on the same records, rounds interleaved so both
    see the same machine load; the ratio is the median of the per-round ratios."""
    names = tuple(f"joint{i + 1}" for i in range(recs["q"].shape[1]))
    layout = ros2.joint_state_layout(names)
    encode = serialize_dynamic(ros2.JOINT_STATE, full_text(ros2.JOINT_STATE))[ros2.JOINT_STATE]

    def ours(part: np.ndarray) -> None:
        layout.encode_many(len(part), ros2.joint_state_columns(part)[ros2.JOINT_STATES_TOPIC][0])

    def theirs(part: np.ndarray) -> None:
        for r in part:
            t = int(r["t_ns"])
            encode(
                {
                    "header": {"stamp": {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000}, "frame_id": ""},
                    "name": list(names),
                    "position": r["q"].tolist(),
                    "velocity": r["xhat"][1::3].tolist(),
                    "effort": r["tau_meas"].tolist(),
                }
            )

    ratios, per = [], {"ours": [], "mcap_ros2": []}
    for k in range(rounds):
        part = recs[(k * batch) % max(1, len(recs) - batch) :][:batch]
        times = {}
        for name, fn in (("ours", ours), ("mcap_ros2", theirs)):
            t0 = time.perf_counter_ns()
            fn(part)
            times[name] = (time.perf_counter_ns() - t0) / len(part)
            per[name].append(times[name])
        ratios.append(times["mcap_ros2"] / times["ours"])
    return (
        f"{np.median(per['ours']):6.0f} ns/msg vs mcap_ros2 {np.median(per['mcap_ros2']):6.0f} "
        f"ns/msg: {np.median(ratios):.0f}x faster (median of {rounds} interleaved rounds)"
    )


def _chunk_sizes(recs: np.ndarray, flips: int = 15) -> None:
    """What the chunk size costs and buys: file size per 10k records, writer time, and the cycles
    one flipped bit (at a random place in the data section) takes with it, for the default
    time-based flush (``flush_interval_s``) at 1 kHz."""
    import random

    with tempfile.TemporaryDirectory() as tmp:
        for size in (4096, 16384, 65536, 262144, 1 << 20):
            opts = RecorderOptions(ring_capacity=len(recs) + 16, chunk_size_bytes=size)
            rec = Recorder(Path(tmp), f"chunk{size}", recs["q"].shape[1], metadata={}, profile_yaml="", options=opts)
            rec.start()
            t0 = time.perf_counter()
            for r in recs:
                rec.record(r)
            path = rec.finish().paths[0]
            t_total = time.perf_counter() - t0
            data = path.read_bytes()
            rng = random.Random(0)
            lost = []
            for k in range(flips):
                flipped = bytearray(data)
                pos = rng.randrange(len(flipped) // 10, len(flipped) * 9 // 10)
                flipped[pos] ^= 1 << rng.randrange(8)
                bad = Path(tmp) / f"flip{k}.mcap"
                bad.write_bytes(flipped)
                lost.append(len(recs) - len(read_log(bad).cycles))
            print(
                f"chunk {size // 1024:5d} KiB     : {len(data) / len(recs) * 1e4 / 1024:7.1f} KiB per 10k records, "
                f"{t_total:5.2f} s for {len(recs)}; one flipped bit loses median {np.median(lost):.0f}, "
                f"max {max(lost)} cycles of {len(recs)}"
            )


def _hostile() -> None:
    """``read_log`` on each hostile 1 MB file of tests/recorder/helpers.py: time and outcome."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from hilctl.exceptions import RecorderError
    from tests.recorder.helpers import hostile_logs

    with tempfile.TemporaryDirectory() as tmp:
        for name, path in hostile_logs(Path(tmp)).items():
            t0 = time.perf_counter()
            try:
                log = read_log(path)
                outcome = f"read, {len(log.cycles)} cycles, {log.damaged_records} damaged records"
            except RecorderError as exc:
                outcome = f"refused: {str(exc).split(': ', 1)[1][:60]}"
            print(f"hostile {name:14s}: {time.perf_counter() - t0:6.2f} s  {outcome}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--records", type=int, default=50_000)
    ap.add_argument("--joints", type=int, default=2)
    ap.add_argument("--chunks", action="store_true", help="only the chunk-size measurement (20k records)")
    ap.add_argument("--hostile", action="store_true", help="only the hostile 1 MB files: read time and outcome")
    args = ap.parse_args()
    if args.hostile:
        _hostile()
        return
    if args.chunks:
        _chunk_sizes(_realistic(args.joints, 20_000))
        return
    n, count = args.joints, args.records
    layout = cycle_layout(n)
    recs = _realistic(n, count)
    print(f"record: {n} joints, {layout.dtype.itemsize} bytes in memory, {layout.payload_size} bytes CDR")

    buf = record_buffer(n)
    with ShmRing.create(layout.dtype, 1 << 16) as ring:
        samples = np.empty(20_000)
        for i in range(len(samples)):
            t0 = time.perf_counter_ns()
            ring.push(buf)
            samples[i] = time.perf_counter_ns() - t0
            if i % 4096 == 4095:
                ring.pop_many(1 << 16)
    print(f"ring push          : {_ns_stats(samples)}")

    samples = np.empty(20_000)
    for i in range(len(samples)):
        t0 = time.perf_counter_ns()
        layout.encode(buf)
        samples[i] = time.perf_counter_ns() - t0
    print(f"CDR encode (single): {_ns_stats(samples)}")
    t0 = time.perf_counter_ns()
    payloads = layout.encode_many(recs)
    print(f"CDR encode (batch) : {(time.perf_counter_ns() - t0) / count:6.0f} ns/record")
    print(f"JointState encode  : {_joint_state_ratio(recs)}")

    with tempfile.TemporaryDirectory() as tmp:
        rec = Recorder(
            Path(tmp), "bench", n, metadata={}, profile_yaml="", options=RecorderOptions(ring_capacity=count + 16)
        )
        rec.start()
        t0 = time.perf_counter()
        for r in recs:
            rec.record(r)
        t_push = time.perf_counter() - t0
        result = rec.finish()
        t_total = time.perf_counter() - t0
        size = result.paths[0].stat().st_size
        print(f"Recorder.record    : {t_push / count * 1e9:6.0f} ns/record from Python (incl. loop)")
        print(
            f"writer throughput  : {count / t_total:8.0f} records/s (push + drain + close, "
            f"{result.records_dropped} dropped)"
        )
        print(
            f"file size          : {size / count * 1e4 / 1024:8.1f} KiB per 10k records "
            f"(raw CDR {len(payloads[0]) * 1e4 / 1024:.1f} KiB, zstd)"
        )
        t0 = time.perf_counter()
        log = read_log(result.paths[0])
        t_read = time.perf_counter() - t0
        assert len(log.cycles) == count
        print(f"read_log (bulk)    : {count / t_read:8.0f} records/s ({t_read * 1e3:.0f} ms for {count})")
    t0 = time.perf_counter()
    layout.decode_many(b"".join(payloads), count)
    print(f"decode_many only   : {count / (time.perf_counter() - t0):8.0f} records/s")


if __name__ == "__main__":
    main()
