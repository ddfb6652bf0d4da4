"""The log as ROS 2 tools see it: rosbags opens a real recording and decodes every channel."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2._dynamic import serialize_dynamic
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from hilctl.recorder import ros2
from hilctl.recorder.msgdefs import full_text
from hilctl.recorder.reader import read_log
from tests.recorder.helpers import random_records, record_run

JOINTS = ["shoulder", "elbow"]
N = 500


def test_rosbags_decodes_every_channel(tmp_path: Path) -> None:
    path, recs = record_run(tmp_path, N, joints=JOINTS)
    typestore = get_typestore(Stores.ROS2_JAZZY)  # a file type differing from Jazzy's would raise
    decoded: dict[str, list[object]] = {}
    with Reader(path) as reader:
        for conn in reader.connections:
            assert conn.ext.offered_qos_profiles, conn.topic  # type: ignore[union-attr]
            typestore.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        for conn, _, raw in reader.messages():
            decoded.setdefault(conn.topic, []).append(typestore.deserialize_cdr(raw, conn.msgtype))
    known = ~np.isnan(recs["q_true"]).any(axis=1)
    counts = {topic: len(msgs) for topic, msgs in decoded.items()}
    assert counts == {
        "/hil/cycle": N,
        "/joint_states": N,
        "/hil/joint_states/desired": N,
        "/hil/joint_states/true": int(known.sum()),
        "/hil/joints": N,
        "/hil/can": N,
        "/hil/can_fd": 5,
        "/rosout": 5,
    }
    js = decoded["/joint_states"][42]
    assert js.name == JOINTS and js.header.frame_id == ""  # type: ignore[attr-defined]
    t = int(recs["t_ns"][42])
    assert (js.header.stamp.sec, js.header.stamp.nanosec) == divmod(t, 1_000_000_000)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(js.position, recs["q"][42])  # type: ignore[attr-defined]
    np.testing.assert_array_equal(js.velocity, recs["xhat"][42, 1::3])  # type: ignore[attr-defined]
    named = decoded["/hil/joints"][42].joints  # type: ignore[attr-defined]
    assert [j.name for j in named] == list(JOINTS)
    assert [j.position for j in named] == recs["q"][42].tolist()
    assert [j.effort for j in named] == recs["tau_meas"][42].tolist()
    truth = decoded["/hil/joint_states/true"][0]
    np.testing.assert_array_equal(truth.position, recs["q_true"][known][0])  # type: ignore[attr-defined]
    np.testing.assert_array_equal(decoded["/hil/cycle"][7].q, recs["q"][7])  # type: ignore[attr-defined]
    frame = decoded["/hil/can"][3]
    assert (frame.id, frame.dlc, frame.header.frame_id) == (0x181, 3, "tx")  # type: ignore[attr-defined]
    fd = decoded["/hil/can_fd"][0]
    assert (fd.len, fd.is_extended, bytes(fd.data)) == (12, True, bytes(range(12)))  # type: ignore[attr-defined]
    log = decoded["/rosout"][1]
    assert (log.level, log.name) == (30, "hilctl.watchdog")  # type: ignore[attr-defined]
    assert json.loads(log.msg)["check"] == "lateness"  # type: ignore[attr-defined]


def test_header_profile_and_hilctl_reader_round_trip(tmp_path: Path) -> None:
    path, _ = record_run(tmp_path, N, joints=JOINTS)
    with open(path, "rb") as f:
        assert make_reader(f).get_header().profile == "ros2"
    log = read_log(path)
    frames = log.can_frames
    assert frames is not None and len(frames) == N + 5
    classic = frames[frames["is_fd"] == 0]
    assert classic["is_rx"].tolist() == [i % 2 == 0 for i in range(N)]
    assert classic["data"][5, :3].tolist() == [5, 1, 2]
    fd = frames[frames["is_fd"] == 1]
    assert fd["length"].tolist() == [12] * 5 and fd["data"][0, :12].tolist() == list(range(12))
    assert [e["kind"] for e in log.events] == ["watchdog"] * 5


def test_joint_state_encoder_matches_mcap_ros2() -> None:
    recs = random_records(3, 4)
    names = ("a", "bc", "def")
    columns, _ = ros2.joint_state_columns(recs)[ros2.JOINT_STATES_TOPIC]
    ours = ros2.joint_state_layout(names).encode_many(len(recs), columns)
    encode = serialize_dynamic(ros2.JOINT_STATE, full_text(ros2.JOINT_STATE))[ros2.JOINT_STATE]
    for r, payload in zip(recs, ours):
        t = int(r["t_ns"])
        stamp = {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000}
        assert payload == encode(
            {
                "header": {"stamp": stamp, "frame_id": ""},
                "name": list(names),
                "position": r["q"].tolist(),
                "velocity": r["xhat"][1::3].tolist(),
                "effort": r["tau_meas"].tolist(),
            }
        )


def test_full_text_follows_rosbag2() -> None:
    text = full_text(ros2.CAN_FRAME)
    delimiter = "\n" + "=" * 80 + "\n"
    parts = text.split(delimiter)
    assert parts[0].startswith("std_msgs/Header header\nuint32 id\n")
    assert [p.splitlines()[0] for p in parts[1:]] == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    assert full_text(ros2.LOG).count("MSG: builtin_interfaces/Time") == 1
