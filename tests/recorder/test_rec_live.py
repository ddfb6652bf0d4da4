"""The live view's server side without a deployment: start, publish, refuse a taken port."""

from __future__ import annotations

import json
import socket
import time

import numpy as np
import pytest

from hilctl.recorder.live import LiveServer, open_live
from hilctl.recorder.options import LiveOptions
from hilctl.recorder.writer import CYCLE_TOPIC
from tests.recorder.helpers import random_records

pytest.importorskip("foxglove")


class _Source:
    """The writer's side of the contract: one topic, payloads are the records' cycle numbers."""

    def __init__(self) -> None:
        self.topics = {CYCLE_TOPIC: ("hilctl_msgs/msg/Cycle", "")}
        self.encoded: list[int] = []

    def schema_text(self, type_name: str) -> str:
        return "uint64 cycle"

    def encode_cycles(self, recs: np.ndarray) -> list[tuple[str, list[bool] | None, list[bytes]]]:
        self.encoded = recs["cycle"].tolist()
        return [(CYCLE_TOPIC, None, [bytes(8) for _ in recs])]


def test_publishes_one_record_per_period_and_closes() -> None:
    source = _Source()
    live = open_live(LiveOptions(enabled=True, port=0, rate_hz=100), source, "<robot/>")
    assert live is not None
    live.publish_cycles(random_records(2, 50))  # 50 ms at 1 kHz: 5 periods of 10 ms
    assert source.encoded == [0, 10, 20, 30, 40]
    live.close()
    live.close()  # idempotent


def test_a_taken_port_means_no_live_view(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert open_live(LiveOptions(enabled=True, port=port), _Source(), "") is None
    assert f"no live view on 127.0.0.1:{port}" in capsys.readouterr().err


def test_a_failing_server_stops_the_view_not_the_writer(capsys: pytest.CaptureFixture[str]) -> None:
    source = _Source()
    live = open_live(LiveOptions(enabled=True, port=0), source, "")
    assert live is not None

    def broken(recs: np.ndarray) -> list[tuple[str, list[bool] | None, list[bytes]]]:
        raise RuntimeError("boom")

    source.encode_cycles = broken  # type: ignore[method-assign]
    live.publish_cycles(random_records(2, 30))  # no exception
    assert "live view stopped" in capsys.readouterr().err
    live.publish_cycles(random_records(2, 30))  # stopped: nothing happens
    live.close()


def test_a_client_that_subscribes_and_disconnects_is_handled(capfd: pytest.CaptureFixture[str]) -> None:
    """foxglove.sdk.v1 client: subscribe, unsubscribe, disconnect; the server's listener handles each
    (it used to print ``AttributeError: ... 'on_unsubscribe'`` from the server's thread)."""
    from websockets.sync import client as sync_client

    live = LiveServer(LiveOptions(enabled=True, port=0, rate_hz=100), _Source(), "<robot/>")
    try:
        with sync_client.connect(
            f"ws://127.0.0.1:{live.port}", subprotocols=["foxglove.sdk.v1"], open_timeout=10
        ) as ws:
            assert ws.subprotocol == "foxglove.sdk.v1"
            channels: list[dict[str, object]] = []
            while not channels:
                msg = json.loads(ws.recv(timeout=10))
                channels = msg.get("channels", []) if msg.get("op") == "advertise" else []
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channels[0]["id"]}]}))
            ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [1]}))
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 2, "channelId": channels[0]["id"]}]}))
        listener = live._listener
        deadline = time.monotonic() + 10
        while listener.unsubscribed < 2 and time.monotonic() < deadline:  # the unsubscribe, then the disconnect
            time.sleep(0.02)
        assert listener.unsubscribed == 2
    finally:
        live.close()
    assert "AttributeError" not in capfd.readouterr().err
