"""Every shipped simulation profile's log is a ROS 2 bag that ``rosbags`` opens and decodes whole."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from hilctl.config.loader import list_profiles, load_profile
from tests.daemon.conftest import hilctl, summary_of

SIM_PROFILES = sorted(name for name, _ in list_profiles() if load_profile(name).profile.sim is not None)


@pytest.mark.parametrize("name", SIM_PROFILES)
def test_rosbags_decodes_each_channel_of_a_shipped_profile(name: str, tmp_path: Path, hil_env: dict[str, str]) -> None:
    proc = hilctl(
        "run",
        name,
        "--lockstep",
        "--duration",
        "2",
        "--out",
        str(tmp_path),
        "--json",
        "--set",
        "recorder.can=true",
        env=hil_env,
    )
    assert proc.returncode in (0, 3), proc.stderr[-2000:]  # a paper case may trip: its log is still whole
    summary = summary_of(proc)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    counts: dict[str, int] = {}
    joint_names: list[str] = []
    with Reader(Path(str(summary["log"]))) as reader:
        for conn in reader.connections:
            typestore.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        for conn, _, raw in reader.messages():
            msg = typestore.deserialize_cdr(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/joint_states" and not joint_names:
                joint_names = list(msg.name)
                assert np.all(np.isfinite(msg.position))
    profile = load_profile(name).profile
    assert joint_names == [j.name for j in profile.arm.joints]
    cycles = int(summary["cycles"])
    assert counts["/hil/cycle"] == counts["/joint_states"] == counts["/hil/joint_states/desired"] == cycles
    assert counts["/hil/joint_states/true"] == cycles  # lock-step: the truth of every cycle is known
    assert counts["/hil/can"] > 4 * cycles and counts["/rosout"] >= 2
