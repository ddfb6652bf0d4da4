"""Senders on the kernel-socket bus that are not its members, and its frames as the kernel lays
them out: shared by the bus's tests and the compiled arm's (``tests/sim/test_serve_rows.py``)."""

from __future__ import annotations

import struct
import subprocess
import sys
import textwrap


def raw_frame(can_id: int, data: bytes) -> bytes:
    """``struct can_frame`` as the kernel lays it out: id, len, pad, res, len8_dlc, data[8]."""
    return struct.pack("=IBBBB8s", can_id, len(data), 0, 0, 0, data)


def stranger(
    target: str, *, bind: str | None = None, uid: int | None = None, payload: bytes, autobind: bool = False
) -> None:
    """Another process sends ``payload`` to ``target``: from a socket bound at ``bind`` (PID: its pid)
    or none (with ``autobind``, SO_PASSCRED makes the kernel bind it an abstract name), connected
    first and then (as root) switched to ``uid``, so the kernel stamps that uid."""
    code = textwrap.dedent(
        f"""
        import os, socket
        s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        if {autobind!r}:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
        if {bind!r} is not None:
            s.bind({bind!r}.replace("PID", str(os.getpid())))
        s.connect({target!r})
        if {uid!r} is not None:
            os.setuid({uid!r})
        s.send({payload!r})
        """
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=30)
