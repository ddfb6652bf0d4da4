"""The live view: the log's channels, decimated, over Foxglove's WebSocket protocol (``run --live``).

The server (foxglove-sdk) speaks the WebSocket subprotocol ``foxglove.sdk.v1``: current Foxglove
and Lichtblick releases connect; older clients that offer only ``foxglove.websocket.v1`` get
HTTP 400.

It runs in the recorder's writer process, which already receives every record, so the control
loop does no work for it at all: the writer re-encodes one record per ``1/rate_hz`` of log time
(the same CDR payloads as the file) and hands them to the foxglove-sdk server, whose own threads
send them. Each client has a bounded queue (``client_backlog``) whose oldest messages are dropped
when it cannot keep up, so a client that connects, lags or vanishes costs the writer a queue push
at most; if the server fails, the recording goes on without it. Events (``/rosout``) are all sent;
raw CAN frames are not (4 per cycle, no meaningful decimation).
"""

from __future__ import annotations

import contextlib
import sys
import threading
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from hilctl.recorder.native import ROBOT_DESCRIPTION_TOPIC, encode_string
from hilctl.recorder.options import LiveOptions

if TYPE_CHECKING:
    import foxglove

    from hilctl.recorder.writer import Encoded

CAN_TOPICS = ("/hil/can", "/hil/can_fd")


class LiveSource(Protocol):
    """What the live view needs of the writer: its topics, schema texts and encoder."""

    topics: dict[str, tuple[str, str]]

    def schema_text(self, type_name: str) -> str: ...

    def encode_cycles(self, recs: np.ndarray) -> Encoded: ...


def decimate(t_ns: np.ndarray, period_ns: int, last_bin: int) -> tuple[np.ndarray, int]:
    """Rows that open a new ``period_ns`` bin of log time after ``last_bin``: one record per period
    whatever the batch boundaries; returns the row mask and the last bin seen."""
    bins = t_ns // period_ns
    keep = np.empty(len(bins), bool)
    keep[0] = bins[0] > last_bin
    keep[1:] = bins[1:] > bins[:-1]
    return keep, int(bins[-1]) if len(bins) else last_bin


class _Listener:
    """foxglove-sdk ``ServerListener``: notes a new subscriber to the (latched) robot description.
    It runs on the server's threads, so it only sets a flag the writer reads. The server calls
    ``on_subscribe`` and ``on_unsubscribe`` (a client that unsubscribes or disconnects) on any
    listener; the other callbacks need capabilities this server does not offer."""

    def __init__(self) -> None:
        self.description_wanted = threading.Event()
        self.unsubscribed = 0

    def on_subscribe(self, client: Any, channel: Any) -> None:
        if channel.topic == ROBOT_DESCRIPTION_TOPIC:
            self.description_wanted.set()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        """Nothing to undo: the description goes again to whoever subscribes next; counted only."""
        self.unsubscribed += 1


class LiveServer:
    """A started foxglove-sdk WebSocket server with one channel per topic of the log."""

    def __init__(self, options: LiveOptions, source: LiveSource, urdf: str) -> None:
        import foxglove  # the extra 'live'; only the writer process of a live run imports it

        self._source = source
        self._period_ns = max(1, round(1e9 / options.rate_hz))
        self._last_bin = -1
        self._urdf = encode_string(urdf) if urdf else b""
        self._listener = _Listener()
        self._context = foxglove.Context()
        self._channels: dict[str, foxglove.Channel] = {}
        for topic, (type_name, _qos) in source.topics.items():
            if topic in CAN_TOPICS:
                continue
            schema = foxglove.Schema(name=type_name, encoding="ros2msg", data=source.schema_text(type_name).encode())
            self._channels[topic] = foxglove.Channel(
                topic, schema=schema, message_encoding="cdr", context=self._context
            )
        self._server = foxglove.start_server(
            name="hilctl",
            host=options.host,
            port=options.port,
            context=self._context,
            server_listener=self._listener,  # type: ignore[arg-type]
            message_backlog_size=options.client_backlog,
        )
        self.port = self._server.port

    def publish_cycles(self, recs: np.ndarray) -> None:
        """The batch's records that open a new period, with every message the file has for them."""
        if self._listener.description_wanted.is_set() and self._urdf:
            self._listener.description_wanted.clear()
            self._channels[ROBOT_DESCRIPTION_TOPIC].log(self._urdf, log_time=int(recs["t_ns"][0]))
        keep, self._last_bin = decimate(recs["t_ns"], self._period_ns, self._last_bin)
        if not keep.any():
            return
        picked = recs[keep]
        stamps = picked["t_ns"].tolist()
        for topic, rows, payloads in self._source.encode_cycles(picked):
            times = stamps if rows is None else [t for t, r in zip(stamps, rows) if r]
            self.publish(topic, list(zip(times, payloads)))

    def publish(self, topic: str, messages: Sequence[tuple[int, bytes]]) -> None:
        channel = self._channels[topic]
        for t_ns, data in messages:
            channel.log(data, log_time=t_ns)

    def close(self) -> None:
        self._server.stop()


class LiveView:
    """The writer's handle on the live view: never raises; the first failure stops it, once."""

    def __init__(self, server: LiveServer) -> None:
        self._server: LiveServer | None = server

    def _guard(self, what: str, fn: Any, *args: Any) -> None:
        server = self._server
        if server is None:
            return
        try:
            fn(server, *args)
        except Exception as exc:  # the live view is a convenience: the recording must go on
            self._server = None
            print(f"hilctl recorder: live view stopped ({what}: {exc!r}); recording continues", file=sys.stderr)
            with contextlib.suppress(Exception):
                server.close()

    def publish_cycles(self, recs: np.ndarray) -> None:
        self._guard("cycles", LiveServer.publish_cycles, recs)

    def publish(self, topic: str, messages: Sequence[tuple[int, bytes]]) -> None:
        self._guard(topic, LiveServer.publish, topic, messages)

    def close(self) -> None:
        self._guard("close", LiveServer.close)
        self._server = None


def open_live(options: LiveOptions, source: LiveSource, urdf: str) -> LiveView | None:
    """Start the server and say where (stderr); None, with the reason, when it cannot start."""
    try:
        server = LiveServer(options, source, urdf)
    except ImportError:
        print("hilctl recorder: no live view: foxglove-sdk missing (pip install 'hilctl[live]')", file=sys.stderr)
        return None
    except Exception as exc:
        print(f"hilctl recorder: no live view on {options.host}:{options.port}: {exc}", file=sys.stderr)
        return None
    print(f"hilctl recorder: live view on ws://{options.host}:{server.port}", file=sys.stderr, flush=True)
    return LiveView(server)
