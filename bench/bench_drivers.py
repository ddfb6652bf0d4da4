"""Driver benchmark: codec cost per frame, one full 2-joint cycle in-process (lock-step) and over
Zenoh to an arm subprocess, and the worst-case bus load table. Prints figures; asserts nothing.

Run: python bench/bench_drivers.py [--frames N] [--cycles N]
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from hilctl.drivers.base import DriveState
from hilctl.drivers.busload import bus_load, bus_load_breakdown
from hilctl.drivers.can_driver import CanArmDriver
from hilctl.drivers.codec import Command, Decoder, Feedback, Sync
from hilctl.drivers.zenoh_bus import ZenohBus, free_loopback_endpoint
from hilctl.sim.link import InProcessSimLink
from hilctl.sim.virtual_arm import VirtualArmConfig


def _stats(us: np.ndarray) -> str:
    return f"median {np.median(us):8.1f} us   p99 {np.percentile(us, 99):8.1f} us   max {us.max():9.1f} us"


def _per_call_us(fn: Callable[[], object], n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def bench_codec(n: int) -> None:
    fb = Feedback(1, DriveState.ENABLED, 3, 0.123456, -1.234, 5.67)
    cmd = Command(1, 3.21, True, False, 7, 0.5)
    fb_data, cmd_data = fb.encode(), cmd.encode()
    dec = Decoder()

    def decode_cmd() -> None:
        dec.reset_seq(1)  # every iteration is a fresh seq, as on the bus
        dec.decode(0x201, cmd_data)

    print("codec (per frame):")
    print(
        f"  FEEDBACK encode {_per_call_us(fb.encode, n):6.2f} us   decode "
        f"{_per_call_us(lambda: dec.decode(0x181, fb_data), n):6.2f} us"
    )
    print(
        f"  COMMAND  encode {_per_call_us(cmd.encode, n):6.2f} us   decode "
        f"{_per_call_us(decode_cmd, n):6.2f} us  (with CRC-8)"
    )
    print(f"  SYNC     encode {_per_call_us(Sync(1).encode, n):6.2f} us")


def _cycle_times(
    drv: CanArmDriver, cycles: int, pace_s: float | None, after: Callable[[], object] | None = None
) -> np.ndarray:
    drv.open()
    drv.enable()
    out = np.empty(cycles)
    tau = np.array([0.5, -0.5])
    deadline = time.monotonic()
    for k in range(cycles):
        if pace_s is not None:
            deadline += pace_s
            if (pause := deadline - time.monotonic()) > 0:
                time.sleep(pause)
        t0 = time.perf_counter()
        drv.read()
        drv.write(tau)
        if after is not None:
            after()
        out[k] = (time.perf_counter() - t0) * 1e6
    drv.close()
    return out


def bench_lockstep(cycles: int) -> None:
    link = InProcessSimLink(VirtualArmConfig())
    drv = CanArmDriver(link.bus, link.arm.config.joint_infos(), clock_ns=link.clock_ns)
    timer = link.timer(link.arm.config.period_s)
    us = _cycle_times(drv, cycles, None, after=timer.wait)
    # the arm's physics and firmware for one period alone: the rest is the bus, codec and driver
    t_advance = _per_call_us(link.arm.advance, cycles)
    link.close()
    print(f"\n2-joint cycle in-process lock-step (SYNC + 2 FEEDBACK + 2 COMMAND + arm step), {cycles} cycles:")
    print(f"  {_stats(us)}   (arm.advance alone: {t_advance:.1f} us)")


def bench_zenoh(cycles: int) -> None:
    endpoint = free_loopback_endpoint()
    with tempfile.TemporaryDirectory() as tmp:
        cfg = VirtualArmConfig(drive={"watchdog_timeout_s": 0.2})
        cfg_file = Path(tmp) / "arm.json"
        cfg_file.write_text(cfg.model_dump_json())
        proc = subprocess.Popen(
            [sys.executable, "-m", "hilctl.sim.arm_process", "--config", str(cfg_file), "--zenoh-listen", endpoint],
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
            bus = ZenohBus("hil0", connect=[endpoint])
            deadline = time.monotonic() + 20
            while bus.recv(0.1) is None and time.monotonic() < deadline:
                pass
            drv = CanArmDriver(bus, cfg.joint_infos(), feedback_timeout_s=0.1, own_bus=True)
            us = _cycle_times(drv, cycles, 1e-3)
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.wait(20)
    print(f"\n2-joint cycle over Zenoh loopback to the arm process (1 kHz paced), {cycles} cycles:")
    print(f"  {_stats(us)}")


def bench_bus_load() -> None:
    print("\nworst-case bus load (classic CAN 1 Mbit/s | CAN FD 1/5 Mbit/s, broadcast command):")
    print("  joints  rate_hz   classic      FD")
    for n in (2, 7):
        for rate in (100, 500, 1000):
            c, f = bus_load(n, rate), bus_load(n, rate, fd=True)
            flag = "  <- does not fit classic CAN" if c > 1.0 else ""
            print(f"  {n:6d}  {rate:7d}   {c:6.1%}  {f:6.1%}{flag}")
    print("  breakdown, 2 joints at 1 kHz, classic:")
    for m in bus_load_breakdown(2, 1000):
        us = m.bit_time_s * 1e6
        print(f"    {m.name:10s} {m.payload_bytes} B  {m.frames_per_s:7.0f}/s  {us:6.1f} us  {m.load:6.1%}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=100_000)
    p.add_argument("--cycles", type=int, default=3000)
    args = p.parse_args()
    bench_codec(args.frames)
    bench_lockstep(args.cycles)
    bench_zenoh(args.cycles)
    bench_bus_load()


if __name__ == "__main__":
    main()
