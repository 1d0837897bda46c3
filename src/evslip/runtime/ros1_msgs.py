"""ROS 1 message and service definitions evslip speaks, as text, and classes built from them.

Debian ships no ``dvs_msgs``, ``baxter_core_msgs`` or (by default) ``std_srvs`` Python package,
so the classes are generated at run time from their definitions with ``genpy.dynamic``. The
MD5 sums ROS computes from these texts are those of the original packages (checked by the
tests: ``dvs_msgs/EventArray`` ``5e8beee5...``, ``event_camera_msgs/EventPacket`` ``8a6101b3...``, ``baxter_core_msgs/EndEffectorCommand``
``c003234e...``, ``std_srvs/Trigger`` ``937c9679...``), so the node talks to the real drivers,
Baxter's gripper and ``rosservice call`` unchanged.

This module imports nothing from evslip nor numpy, only the standard library and, inside the
functions, ``genpy``/``genmsg``: a system-Python tool (the ROS test's player) can load it by file
path with :func:`importlib.util.spec_from_file_location`.
"""

from __future__ import annotations

from typing import Any

#: rpg_dvs_ros ``dvs_msgs/Event``: one DVS event (``ts`` a ROS time, ``polarity`` True = ON).
DVS_EVENT = """\
uint16 x
uint16 y
time ts
bool polarity
"""

#: rpg_dvs_ros ``dvs_msgs/EventArray`` (with its dependencies, as ``gendeps --cat`` prints it).
DVS_EVENT_ARRAY = """\
Header header
uint32 height
uint32 width
Event[] events
================================================================================
MSG: std_msgs/Header
uint32 seq
time stamp
string frame_id
================================================================================
MSG: dvs_msgs/Event
""" + DVS_EVENT

#: ros-event-camera ``event_camera_msgs/EventPacket`` (metavision_driver, libcaer_driver; ROS 1).
EVENT_PACKET = """\
Header header
uint32 height
uint32 width
uint64 seq
uint64 time_base
string encoding
bool is_bigendian
uint8[] events
================================================================================
MSG: std_msgs/Header
uint32 seq
time stamp
string frame_id
"""

#: ``baxter_core_msgs/EndEffectorCommand`` (baxter_common), the gripper command topic's type.
BAXTER_END_EFFECTOR_COMMAND = """\
uint32 id
string command
string CMD_NO_OP=no_op
string CMD_SET=set
string CMD_CONFIGURE=configure
string CMD_REBOOT=reboot
string CMD_RESET=reset
string CMD_CALIBRATE=calibrate
string CMD_CLEAR_CALIBRATION=clear_calibration
string CMD_PREPARE_TO_GRIP=prepare_to_grip
string CMD_GRIP=grip
string CMD_RELEASE=release
string CMD_GO=go
string CMD_STOP=stop
string args
string sender
uint32 sequence
"""

#: evslip's per-window result (published on ``~window``). ``header.stamp`` is the window end in
#: event time; ``stage`` is :class:`evslip.runtime.stages.Stage` (0 idle ... 4 done).
EVSLIP_SLIP_WINDOW = """\
Header header
int64 start_us
int64 end_us
uint8 stage
bool slip
int64 raw
int64 edge
int64 corner
int64 on
int64 off
float64 force_pct
float64 processing_us
================================================================================
MSG: std_msgs/Header
uint32 seq
time stamp
string frame_id
"""

#: ``std_srvs/Trigger``: request empty, response ``success`` + ``message``.
STD_SRVS_TRIGGER_REQUEST = ""
STD_SRVS_TRIGGER_RESPONSE = """\
bool success
string message
"""

_CACHE: dict[str, Any] = {}


def message_class(name: str) -> type:
    """The genpy class of one of the message types above (``"dvs_msgs/EventArray"``...)."""
    texts = {
        "dvs_msgs/EventArray": DVS_EVENT_ARRAY,
        "dvs_msgs/Event": DVS_EVENT,
        "event_camera_msgs/EventPacket": EVENT_PACKET,
        "baxter_core_msgs/EndEffectorCommand": BAXTER_END_EFFECTOR_COMMAND,
        "evslip_msgs/SlipWindow": EVSLIP_SLIP_WINDOW,
    }
    if name not in texts:
        raise KeyError(f"unknown message type {name!r}; known: {sorted(texts)}")
    if name not in _CACHE:
        import genpy.dynamic

        generated = genpy.dynamic.generate_dynamic(name, texts[name])
        _CACHE.update({k: v for k, v in generated.items() if k not in _CACHE})
    return _CACHE[name]


def trigger_service_class() -> type:
    """A ``std_srvs/Trigger`` service class (the Debian package when installed, else generated)."""
    if "std_srvs/Trigger" in _CACHE:
        return _CACHE["std_srvs/Trigger"]
    try:
        from std_srvs.srv import Trigger  # python3-std-srvs, when installed

        _CACHE["std_srvs/Trigger"] = Trigger
        return Trigger
    except ImportError:
        pass
    import genmsg
    import genmsg.gentools
    import genmsg.msg_loader
    import genpy.dynamic

    request = genpy.dynamic.generate_dynamic("std_srvs/TriggerRequest",
                                             STD_SRVS_TRIGGER_REQUEST)["std_srvs/TriggerRequest"]
    response = genpy.dynamic.generate_dynamic(
        "std_srvs/TriggerResponse", STD_SRVS_TRIGGER_RESPONSE)["std_srvs/TriggerResponse"]
    context = genmsg.MsgContext.create_default()
    spec = genmsg.msg_loader.load_srv_from_string(
        context, STD_SRVS_TRIGGER_REQUEST + "---\n" + STD_SRVS_TRIGGER_RESPONSE,
        "std_srvs/Trigger")
    md5 = genmsg.gentools.compute_md5(context, spec)
    request._md5sum = md5  # rospy checks the service's md5 on the request/response too
    response._md5sum = md5
    service = type("Trigger", (object,), {
        "_type": "std_srvs/Trigger", "_md5sum": md5,
        "_request_class": request, "_response_class": response,
    })
    request._response_class = response
    _CACHE["std_srvs/Trigger"] = service
    return service
