"""The shipped Foxglove layout names only topics and fields the recorder writes."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from hilctl.recorder import native, ros2
from hilctl.recorder.record import cycle_dtype
from hilctl.recorder.writer import CYCLE_TOPIC, EVENTS_TOPIC

LAYOUT = Path(__file__).resolve().parents[2] / "configs" / "foxglove" / "hilctl-layout.json"
TOPIC_KEYS = ("value", "topic", "topicToRender", "jointStatesTopic")


def _objects(node: Any) -> Iterator[dict[str, Any]]:
    """Every JSON object in the tree."""
    if isinstance(node, dict):
        yield node
        node = list(node.values())
    if isinstance(node, list):
        for item in node:
            yield from _objects(item)


def test_layout_topics_and_cycle_fields_exist() -> None:
    layout = json.loads(LAYOUT.read_text())
    assert layout["version"] == 1
    written = {CYCLE_TOPIC, EVENTS_TOPIC, native.JOINTS_TOPIC, native.ROBOT_DESCRIPTION_TOPIC, *ros2.JOINT_STATE_TOPICS}
    fields = set(cycle_dtype(2).names or ())
    objects = list(_objects(layout["content"]))
    paths = [o[k] for o in objects for k in TOPIC_KEYS if isinstance(o.get(k), str)]
    assert len(paths) > 10
    for path in paths:
        topic = re.match(r"/[A-Za-z0-9_/]+", path)
        assert topic and topic.group() in written, path
        if topic.group() == CYCLE_TOPIC:
            assert re.match(r"/hil/cycle\.([a-z_]+)", path).group(1) in fields, path  # type: ignore[union-attr]
    panels = {o["panelType"] for o in objects if o.get("type") == "panel"}
    assert panels == {"Plot", "ThreeDee", "Log"}
