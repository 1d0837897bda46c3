"""The node checks the type a publisher declares before decoding (no ROS needed)."""

from __future__ import annotations

import pytest

from evslip.ros.node import EVENTS_TYPE, WRENCH_TYPE, wrong_type


class _Msg:
    def __init__(self, header):
        self._connection_header = header


@pytest.mark.parametrize(("header", "expected", "wrong"), [
    ({"type": "dvs_msgs/EventArray"}, EVENTS_TYPE, None),
    ({"type": "geometry_msgs/WrenchStamped"}, WRENCH_TYPE, None),
    ({"type": "geometry_msgs/WrenchStamped"}, EVENTS_TYPE, "geometry_msgs/WrenchStamped"),
    ({"type": "std_msgs/String"}, WRENCH_TYPE, "std_msgs/String"),
    ({"type": "*"}, EVENTS_TYPE, None),   # a wildcard publisher: nothing to check
    ({}, EVENTS_TYPE, None),
    (None, EVENTS_TYPE, None),
])
def test_wrong_type(header, expected, wrong):
    assert wrong_type(_Msg(header), expected) == wrong
