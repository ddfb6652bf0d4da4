"""``hilctl run --live``: a real WebSocket client on loopback, during real runs.

The client speaks Foxglove's protocol with the ``websockets`` package (subprotocol
``foxglove.sdk.v1``): it waits for the server's ``advertise``, subscribes to every channel and
reads binary ``messageData`` frames (opcode 1, u32 subscription id, u64 log time, payload).
"""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from hilctl.recorder.live import decimate
from tests.daemon.conftest import summary_of

pytest.importorskip("foxglove")
sync_client = pytest.importorskip("websockets.sync.client")

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 1


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Client:
    """Connects as soon as the server is up, subscribes to everything; ``read=False`` stops
    reading after subscribing (a stalled client), ``vanish_after_s`` drops the socket mid-run."""

    port: int
    read: bool = True
    vanish_after_s: float | None = None
    topics: dict[int, str] = field(default_factory=dict)
    counts: Counter[str] = field(default_factory=Counter)
    stamps: dict[str, list[int]] = field(default_factory=dict)
    connected: threading.Event = field(default_factory=threading.Event)
    error: BaseException | None = None

    def start(self) -> threading.Thread:
        thread = threading.Thread(target=self._run, daemon=True)
        thread.start()
        return thread

    def _connect(self) -> object:
        deadline = time.monotonic() + 120
        while True:
            try:
                return sync_client.connect(
                    f"ws://127.0.0.1:{self.port}", subprotocols=[SUBPROTOCOL], open_timeout=2, max_queue=4
                )
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    def _run(self) -> None:
        try:
            ws = self._connect()
            with ws:  # type: ignore[attr-defined]
                self._subscribe(ws)
                self.connected.set()
                if not self.read:
                    time.sleep(600)  # never read again; the run ends and closes the socket
                t_end = None if self.vanish_after_s is None else time.monotonic() + self.vanish_after_s
                for frame in ws:  # type: ignore[attr-defined]
                    if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
                        sub, t_ns = struct.unpack_from("<IQ", frame, 1)
                        self.counts[self.topics[sub]] += 1
                        self.stamps.setdefault(self.topics[sub], []).append(t_ns)
                    if t_end is not None and time.monotonic() > t_end:
                        ws.socket.close()  # type: ignore[attr-defined]  # vanish: no close handshake
                        return
        except Exception as exc:
            if self.vanish_after_s is None:
                self.error = exc

    def _subscribe(self, ws: object) -> None:
        while not self.topics:
            msg = json.loads(ws.recv(timeout=30))  # type: ignore[attr-defined]
            if msg.get("op") == "advertise":
                subs = [{"id": i, "channelId": ch["id"]} for i, ch in enumerate(msg["channels"])]
                self.topics = {i: ch["topic"] for i, ch in enumerate(msg["channels"])}
                ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))  # type: ignore[attr-defined]


def run(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hilctl", "run", "--json", "--out", str(tmp_path), *args],
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )


def test_decimate_keeps_one_record_per_period_across_batches() -> None:
    t = np.arange(0, 100_000_000, 1_000_000, dtype=np.int64)  # 100 ms at 1 kHz
    kept, last = [], -1
    for batch in np.array_split(t, 7):
        keep, last = decimate(batch, 20_000_000, last)
        kept += batch[keep].tolist()
    assert kept == list(range(0, 100_000_000, 20_000_000))


def test_lockstep_run_streams_decimated_channels(tmp_path: Path) -> None:
    port = free_port()
    client = Client(port)
    thread = client.start()
    proc = run(tmp_path, "--lockstep", "--duration", "4", "--live", f"127.0.0.1:{port}")
    thread.join(30)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"live view on ws://127.0.0.1:{port}" in proc.stderr
    assert client.error is None
    assert client.connected.is_set()
    assert {"/hil/cycle", "/hil/joints", "/joint_states"} <= set(client.counts)
    # 50 Hz of log time: one cycle per 20 ms bin (the client joined after the start)
    stamps = np.array(client.stamps["/hil/cycle"])
    assert 5 <= len(stamps) <= 4 * 50 + 1, client.counts
    assert len(np.unique(stamps // 20_000_000)) == len(stamps)
    assert client.counts["/hil/joints"] == len(stamps)
    tf_stamps = np.array(client.stamps["/tf"])  # the arm moves in the live 3D panel too
    assert len(tf_stamps) >= 5 and len(np.unique(tf_stamps // 20_000_000)) == len(tf_stamps)
    assert summary_of(proc)["records_dropped"] == 0


def test_stalled_and_vanished_clients_do_not_change_the_run(tmp_path: Path) -> None:
    """Lock-step is deterministic: the same run with clients that stop reading or vanish gives
    the same records as one with no live view at all."""
    port = free_port()
    stalled, vanished = Client(port, read=False), Client(port, vanish_after_s=0.3)
    threads = [stalled.start(), vanished.start()]
    live = run(
        tmp_path / "live", "--lockstep", "--duration", "3", "--live", str(port), "--set", "recorder.live.rate_hz=1000"
    )
    plain = run(tmp_path / "plain", "--lockstep", "--duration", "3")
    for t in threads:
        t.join(1)
    assert live.returncode == plain.returncode == 0, live.stderr[-3000:]
    assert stalled.connected.is_set()
    a, b = summary_of(live), summary_of(plain)
    assert a["cycles"] == b["cycles"] == 3000
    assert a["records_dropped"] == 0
    for key in ("rmse_rad", "max_abs_error_rad", "max_abs_torque_nm", "watchdog", "faults"):
        assert a[key] == b[key], key
