"""Make Debian's ROS 1 Python packages importable from evslip's virtual environment.

Debian installs ``rospy``, ``rosbag``, ``genpy`` and the message packages into the system
Python's ``/usr/lib/python3/dist-packages``; a venv (here Python 3.11, the same minor version as
Debian 12's python3) does not see that folder. :func:`import_rospy` appends it (or the folders in
``EVSLIP_ROS_PYTHONPATH``, ``os.pathsep``-separated) to the *end* of ``sys.path``, so the venv's
own numpy, h5py... keep precedence and only what the venv lacks comes from the system. The same
effect from outside: ``PYTHONPATH=/usr/lib/python3/dist-packages`` is *not* the same (it would
come first); append instead, or use the ```evslip-ros`` launcher, which calls this.
"""

from __future__ import annotations

import http.client
import importlib.util
import os
import sys
import xmlrpc.client
from pathlib import Path
from types import ModuleType
from typing import Any

from evslip.errors import ConfigError, MissingDependencyError, SourceError

#: Where Debian (and a ROS Noetic install) put the ROS 1 Python packages.
DEFAULT_ROS_PATHS = ("/usr/lib/python3/dist-packages", "/opt/ros/noetic/lib/python3/dist-packages")


def ros_paths() -> list[str]:
    """The folders :func:`import_rospy` may append to ``sys.path``."""
    env = os.environ.get("EVSLIP_ROS_PYTHONPATH")
    candidates = env.split(os.pathsep) if env else list(DEFAULT_ROS_PATHS)
    return [p for p in candidates if p and Path(p, "rospy").is_dir()]


def import_rospy() -> ModuleType:
    """Import ``rospy``, appending the system ROS folders to ``sys.path`` if needed.

    Raises
    ------
    MissingDependencyError
        ROS 1 is not installed (Debian: ``apt-get install ros-core python3-rospy``).
    """
    try:
        import rospy

        return rospy
    except ImportError:
        pass
    paths = ros_paths()
    for path in paths:
        if path not in sys.path:
            sys.path.append(path)
    _prefer_ros1_interfaces(paths)
    try:
        import rospy
    except ImportError as exc:
        err = MissingDependencyError("the ROS 1 node and ROS gripper sinks", "ros", "rospy")
        err.args = (f"{err.args[0]} -- on Debian: apt-get install ros-core python3-rospy "
                    f"python3-genpy python3-std-msgs (looked in {list(DEFAULT_ROS_PATHS)}; set "
                    "EVSLIP_ROS_PYTHONPATH to point elsewhere)",)
        raise err from exc
    return rospy


def _prefer_ros1_interfaces(paths: list[str]) -> None:
    """Import the ROS 1 message / service packages of ``paths`` under their names when the venv
    has packages of the same names: the ROS 2 wheels of ``evslip[ros2]`` install ``std_msgs``,
    ``geometry_msgs``, ``rosgraph_msgs``, ``std_srvs``... (ROS 2 interfaces) into the venv,
    which comes first on ``sys.path`` and would shadow Debian's ROS 1 ones (rospy itself imports
    ``rosgraph_msgs.msg.Log``). A ROS 1 process needs only the ROS 1 ones."""
    for path in paths:
        for folder in sorted(Path(path).glob("*_msgs")) + sorted(Path(path).glob("*_srvs")):
            name = folder.name
            init = folder / "__init__.py"
            if name in sys.modules or not init.is_file():
                continue
            found = importlib.util.find_spec(name)
            if found is None or found.origin == str(init):
                continue  # nothing shadows it
            spec = importlib.util.spec_from_file_location(
                name, init, submodule_search_locations=[str(folder)])
            if spec is None or spec.loader is None:
                continue
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module
            try:
                spec.loader.exec_module(module)
            except Exception:  # noqa: BLE001 - leave the name to the normal import
                del sys.modules[name]


def rospy_available() -> bool:
    """True when :func:`import_rospy` would succeed (without raising)."""
    try:
        import_rospy()
    except MissingDependencyError:
        return False
    return True


#: Seconds :func:`check_master` waits for the master's answer (``EVSLIP_ROS_MASTER_TIMEOUT_S``).
DEFAULT_MASTER_TIMEOUT_S = 2.5


def master_uri(argv: list[str] | None = None) -> str:
    """The ROS master URI rospy would use: a ``__master:=URI`` argument, else ``ROS_MASTER_URI``
    (else rospy's default ``http://localhost:11311``)."""
    for arg in sys.argv if argv is None else argv:
        if arg.startswith("__master:="):
            return arg.split(":=", 1)[1]
    return os.environ.get("ROS_MASTER_URI") or "http://localhost:11311"


class _TimeoutTransport(xmlrpc.client.Transport):
    """xmlrpc transport whose connection has a socket timeout (the default one has none)."""

    def __init__(self, timeout_s: float) -> None:
        super().__init__()
        self.timeout_s = timeout_s

    def make_connection(self, host: Any) -> http.client.HTTPConnection:
        conn = super().make_connection(host)
        conn.timeout = self.timeout_s
        return conn


def check_master(uri: str | None = None, *, timeout_s: float | None = None,
                 argv: list[str] | None = None) -> str:
    """Fail fast when no ROS master answers at ``uri`` (default: :func:`master_uri`).

    ``rospy.init_node`` without a master does not fail: it logs "Unable to register with master
    node ... Will keep trying" and blocks forever. This asks the master for its PID (the XML-RPC
    ``getPid`` call ``rosnode``/``rostopic`` use) with a socket timeout first.

    Parameters
    ----------
    timeout_s:
        How long to wait for the answer; default ``EVSLIP_ROS_MASTER_TIMEOUT_S`` or 2.5 s.

    Returns
    -------
    str
        The URI that answered.

    Raises
    ------
    SourceError
        Nothing answered (refused, unreachable, timed out, or not a ROS master).
    """
    uri = master_uri(argv) if uri is None else uri
    if timeout_s is None:
        text = os.environ.get("EVSLIP_ROS_MASTER_TIMEOUT_S", "")
        try:
            timeout_s = float(text) if text else DEFAULT_MASTER_TIMEOUT_S
        except ValueError:
            raise ConfigError(f"EVSLIP_ROS_MASTER_TIMEOUT_S={text!r} is not a number") from None
    if not uri.startswith(("http://", "https://")):
        raise SourceError(f"ROS_MASTER_URI={uri!r} is not an http:// URI")
    proxy = xmlrpc.client.ServerProxy(uri, transport=_TimeoutTransport(timeout_s))
    try:
        code, message, _pid = proxy.getPid("/evslip_master_check")
    except (OSError, xmlrpc.client.Error, http.client.HTTPException, ValueError) as exc:
        raise SourceError(
            f"no ROS master answers at ROS_MASTER_URI={uri} within {timeout_s:g} s "
            f"({type(exc).__name__}: {exc}); start roscore, or set ROS_MASTER_URI to the "
            "running master") from None
    if code != 1:
        raise SourceError(f"the ROS master at ROS_MASTER_URI={uri} refused getPid: {message}")
    return uri


_NODE_STARTED = False


def ensure_node(name: str = "evslip", *, anonymous: bool = True) -> ModuleType:
    """Import rospy and initialise a node once per process (the ROS sinks of ``evslip run``).

    Raises :class:`~evslip.errors.SourceError` within a few seconds when no master runs
    (:func:`check_master`), instead of rospy's endless retry.
    """
    global _NODE_STARTED
    rospy = import_rospy()
    if not _NODE_STARTED and not rospy.core.is_initialized():
        check_master()
        rospy.init_node(name, anonymous=anonymous, disable_signals=True)
    _NODE_STARTED = True
    return rospy
