"""The one `pkg/msg/Name` -> class lookup (recorder, replay, live): every contract type resolves to the
generated ROS class, which serialises (a rosidl class, not a look-alike)."""

from __future__ import annotations

import pytest
from rclpy.serialization import deserialize_message, serialize_message

from pam_interfaces import topics
from pam_ros.endpoints import message_class


@pytest.mark.parametrize("msg_type", sorted({entry.msg_type for entry in topics.GRAPH} | {topics.CLOCK_TYPE}))
def test_every_contract_type_resolves_to_its_generated_class(msg_type: str) -> None:
    package, _, name = msg_type.split("/")
    cls = message_class(msg_type)
    assert cls.__name__ == name and cls.__module__.split(".")[:2] == [package, "msg"]
    data = serialize_message(cls())
    assert len(data) >= 4 and isinstance(deserialize_message(data, cls), cls)
