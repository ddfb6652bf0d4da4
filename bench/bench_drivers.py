"""Driver benchmark: codec cost per frame, one full 2-joint cycle in-process (lock-step) and over
Zenoh to an arm subprocess, and the worst-case bus load table. Prints figures; asserts nothing.

Run: python bench/bench_drivers.py [--frames N] [--cycles N]
"""

from __future__ import annotations

import argparse
import contextlib
import queue
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import mujoco
import numpy as np
import zenoh

from hilctl_drivers.base import DriveState
from hilctl_drivers.busload import bus_load, bus_load_breakdown
from hilctl_drivers.can_driver import CanArmDriver
from hilctl_drivers.codec import Command, Decoder, Feedback, Sync
from hilctl_drivers.inproc_bus import InProcessBus
from hilctl_drivers.timer import LockstepTimer
from hilctl_drivers.tls import TlsFiles, create_deployment_credentials, tls_arguments
from hilctl_drivers.zenoh_bus import ZenohBus, bus_key, free_loopback_endpoint, unpack_frames
from hilctl_sim.link import InProcessSimLink
from hilctl_sim.virtual_arm import VirtualArmConfig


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
    """The 2-joint cycle in-process, and the arm's share of it: its answer to the SYNC (taken inside
    the host's ``recv``: the bus's pump) and its physics step with the drives' firmware."""
    link = InProcessSimLink(VirtualArmConfig(q0_rad=(0.0, 1.0)))
    arm, spent = link.arm, {"answer": 0.0, "step": 0.0}

    def timed(name: str, fn: Callable[[], None]) -> Callable[[], None]:
        def run() -> None:
            t0 = time.perf_counter()
            fn()
            spent[name] += time.perf_counter() - t0

        return run

    assert isinstance(link.bus, InProcessBus)
    link.bus.pump = timed("answer", arm.handle_frames)
    timer = LockstepTimer(arm.config.period_s, advance=timed("step", arm.advance))
    drv = CanArmDriver(link.bus, arm.config.joint_infos(), clock_ns=link.clock_ns, coalesce_commands=True)
    us = _cycle_times(drv, cycles, None, after=timer.wait)
    spent = {k: v / cycles * 1e6 for k, v in spent.items()}  # the enable handshake's few cycles included
    step = _per_call_us(lambda: mujoco.mj_step(arm.arm.model, arm.arm.data), cycles)
    link.close()
    print(f"\n2-joint cycle in-process lock-step (SYNC + 2 FEEDBACK + 2 COMMAND + arm step), {cycles} cycles:")
    print(f"  {_stats(us)}")
    print(f"  of it the arm: answer {spent['answer']:.1f} us, step {spent['step']:.1f} us (bare mj_step {step:.1f} us)")


def bench_zenoh(cycles: int) -> None:
    endpoint = free_loopback_endpoint()
    cfg = VirtualArmConfig(drive={"watchdog_timeout_s": 0.2})
    with tempfile.TemporaryDirectory() as tmp, _arm(Path(tmp), cfg, endpoint, None):
        bus = ZenohBus("hil0", connect=[endpoint])
        deadline = time.monotonic() + 20
        while bus.recv(0.1) is None and time.monotonic() < deadline:
            pass
        drv = CanArmDriver(bus, cfg.joint_infos(), feedback_timeout_s=0.1, own_bus=True)
        us = _cycle_times(drv, cycles, 1e-3)
    print(f"\n2-joint cycle over Zenoh loopback to the arm process (1 kHz paced), {cycles} cycles:")
    print(f"  {_stats(us)}")


class _CallbackQueueBus(ZenohBus):
    """The receive path before RingChannel: a Python callback on Zenoh's thread into a queue.Queue."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self._sub.undeclare()  # type: ignore[no-untyped-call]
        self._queue: queue.Queue[can.Message] = queue.Queue()
        assert self._session is not None
        self._sub = self._session.declare_subscriber(
            bus_key(self.channel, "drives"), zenoh.handlers.Callback(self._on_sample, indirect=False)
        )

    def _on_sample(self, sample: zenoh.Sample) -> None:
        for msg in unpack_frames(sample.payload.to_bytes(), self.channel, time.time()):
            self._queue.put(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            if timeout is not None and timeout <= 0:
                return self._queue.get_nowait(), False
            return self._queue.get(timeout=timeout), False
        except queue.Empty:
            return None, False


@contextlib.contextmanager
def _arm(tmp: Path, cfg: VirtualArmConfig, endpoint: str, tls: TlsFiles | None) -> Iterator[None]:
    cfg_file = tmp / f"arm-{endpoint.rsplit(':', 1)[1]}.json"
    cfg_file.write_text(cfg.model_dump_json())
    argv = [
        sys.executable,
        "-m",
        "hilctl_sim.arm_process",
        "--config",
        str(cfg_file),
        "--zenoh-listen",
        endpoint,
        *(tls_arguments(tls) if tls else ["--no-auth"]),
    ]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        yield
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(20)


def bench_zenoh_receive(cycles: int, rounds: int = 6) -> dict[str, np.ndarray]:
    """The 1 kHz cycle over Zenoh with the host's receive path before (callback + queue.Queue) and
    after (RingChannel polled by recv), and after over mutual TLS + ACL: interleaved blocks of
    ``cycles`` in one run, so the machine's load hits every variant alike."""
    cfg = VirtualArmConfig(drive={"watchdog_timeout_s": 0.2})
    plain, secure = free_loopback_endpoint(), free_loopback_endpoint().replace("tcp/", "tls/")
    out: dict[str, list[np.ndarray]] = {"callback+queue (before)": [], "ring (after)": [], "ring, mTLS+ACL": []}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        creds = create_deployment_credentials(Path(tmp) / "tls")
        creds_ms = (time.perf_counter() - t0) * 1e3
        with _arm(Path(tmp), cfg, plain, None), _arm(Path(tmp), cfg, secure, creds.drives):
            buses: dict[str, Callable[[], ZenohBus]] = {
                "callback+queue (before)": lambda: _CallbackQueueBus("hil0", connect=[plain]),
                "ring (after)": lambda: ZenohBus("hil0", connect=[plain]),
                "ring, mTLS+ACL": lambda: ZenohBus("hil0", connect=[secure], tls=creds.host),
            }
            for _ in range(rounds):
                for name, make in buses.items():
                    bus = make()
                    deadline = time.monotonic() + 20
                    while bus.recv(0.1) is None and time.monotonic() < deadline:
                        pass
                    drv = CanArmDriver(bus, cfg.joint_infos(), feedback_timeout_s=0.1, own_bus=True)
                    out[name].append(_cycle_times(drv, cycles, 1e-3))
    print(f"\nZenoh receive path, 2-joint cycle at 1 kHz, {rounds} interleaved blocks of {cycles} cycles:")
    result = {name: np.concatenate(v) for name, v in out.items()}
    for name, us in result.items():
        print(f"  {name:24s} {_stats(us)}")
    print(f"  deployment CA + 2 leaf certificates: {creds_ms:.1f} ms")
    return result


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
    bench_zenoh_receive(max(args.cycles // 6, 100))
    bench_bus_load()


if __name__ == "__main__":
    main()
