"""The URDF generated from the plant's parameters, and its place in a recorded log."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from hilctl.config.loader import load_profile
from hilctl.control.model import TwoLinkParams
from hilctl_sim.urdf import JointLimits, profile_urdf, two_link_urdf
from tests.recorder.helpers import record_run

LIMITS = [JointLimits("shoulder", -3.0, 3.0, 40.0, 10.0), JointLimits("elbow", -2.0, 2.5, 20.0, 8.0)]


def _joints(root: ET.Element) -> dict[str, ET.Element]:
    return {j.attrib["name"]: j for j in root.iter("joint")}


def test_urdf_has_the_plants_joints_links_and_limits() -> None:
    p = TwoLinkParams(m1_kg=1.7, m2_kg=2.0, l1_m=0.41, l2_m=0.55)
    root = ET.fromstring(two_link_urdf(p, LIMITS))
    assert root.tag == "robot"
    joints = _joints(root)
    assert list(joints) == ["shoulder", "elbow"]
    shoulder, elbow = joints["shoulder"], joints["elbow"]
    assert [(j.find("parent").attrib["link"], j.find("child").attrib["link"]) for j in (shoulder, elbow)] == [  # type: ignore[union-attr]
        ("base_link", "link1"),
        ("link1", "link2"),
    ]
    assert elbow.find("origin").attrib["xyz"] == "0.41 0 0"  # type: ignore[union-attr]  # link 1's length
    assert shoulder.find("axis").attrib["xyz"] == "0 -1 0"  # type: ignore[union-attr]  # as the MJCF
    limit = elbow.find("limit").attrib  # type: ignore[union-attr]
    assert (float(limit["lower"]), float(limit["upper"]), float(limit["effort"])) == (-2.0, 2.5, 20.0)
    links = {link.attrib["name"]: link for link in root.iter("link")}
    length = float(links["link2"].find("visual/geometry/cylinder").attrib["length"])  # type: ignore[union-attr]
    mass = float(links["link2"].find("inertial/mass").attrib["value"])  # type: ignore[union-attr]
    inertia = float(links["link2"].find("inertial/inertia").attrib["ixx"])  # type: ignore[union-attr]
    assert (length, mass) == (0.55, 2.0) and math.isclose(inertia, p.i2)


def test_profile_urdf_uses_the_simulated_plant() -> None:
    loaded = load_profile("sim-uncertain")  # lengths x1.5 in the true plant
    root = ET.fromstring(profile_urdf(loaded.profile))
    model = loaded.profile.arm.model
    assert list(_joints(root)) == [j.name for j in loaded.profile.arm.joints]
    x = float(_joints(root)["elbow"].find("origin").attrib["xyz"].split()[0])  # type: ignore[union-attr]
    assert math.isclose(x, model.l1_m * 1.5)


def test_urdf_needs_two_joints() -> None:
    with pytest.raises(ValueError, match="2 joints"):
        two_link_urdf(TwoLinkParams(), LIMITS[:1])


def test_log_carries_the_urdf_as_attachment_and_robot_description(tmp_path: Path) -> None:
    urdf = two_link_urdf(TwoLinkParams(), LIMITS)
    path, _ = record_run(tmp_path, 50, can=False, urdf=urdf)
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        attachments = {a.name: a for a in reader.iter_attachments()}
        assert attachments["robot.urdf"].data.decode() == urdf
        assert attachments["robot.urdf"].media_type == "application/xml"
        messages = list(reader.iter_decoded_messages(topics=["/robot_description"]))
    assert [m.decoded_message.data for m in messages] == [urdf]
    assert messages[0].schema.name == "std_msgs/msg/String"  # type: ignore[union-attr]
