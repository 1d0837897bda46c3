"""What the iniVation sources need from ``dv-processing`` 2.x (``pip install 'evslip[dv]'``),
kept apart from :mod:`evslip.runtime.sources` (which holds the source classes
:class:`~evslip.runtime.sources.DvCameraSource` and
:class:`~evslip.runtime.sources.DvNetworkSource`): importing the package, reducing its errors to
a line, converting its event stores, choosing a camera among ``dv.io.camera.discover()``'s, and,
for DV network streams (``dv+tcp://HOST:PORT``), parsing the address, resolving the host and
probing the writer before ``dv.io.NetworkReader`` connects (see :func:`probe_dv_stream` for
why). Nothing here imports dv-processing at import time.
"""

from __future__ import annotations

import socket
import time
from typing import Any
from urllib.parse import parse_qs, urlsplit

import numpy as np

from evslip.core import EVENT_DTYPE
from evslip.errors import ConfigError, MissingDependencyError, SourceError

#: Sleep between two empty polls of the reader thread (seconds): short next to a 500 us window
#: (it bounds the delay a batch waits in dv-processing's buffer), long enough that an idle
#: stream costs a few thousand cheap calls a second.
POLL_S = 0.0002

#: Time allowed to reach a DV network writer and receive its stream header (seconds): DV
#: answers a connection within milliseconds on a LAN; a host that drops packets or a port that
#: accepts but never speaks (not a DV stream) is reported after this instead of hanging.
CONNECT_TIMEOUT_S = 5.0

#: How long :meth:`evslip.runtime.sources.DvInputSource.close` waits for the reader thread (seconds): it checks the
#: closed flag every :data:`POLL_S`, so this only matters if the library call itself hangs.
JOIN_S = 2.0

#: The dv-processing IO header every ``NetworkWriter`` sends first to a new client: a 4-byte
#: size prefix, the flatbuffer root offset, then this file identifier.
_HEADER_ID = b"IOHE"
_HEADER_PROBE_BYTES = 12


def import_dv() -> Any:
    """``dv_processing`` (the module name of the ``dv-processing`` package), or a
    :class:`~evslip.errors.MissingDependencyError` saying what to install."""
    try:
        import dv_processing as dv
    except ImportError as exc:
        raise MissingDependencyError("iniVation cameras and DV network streams", "dv",
                                     "dv-processing") from exc
    return dv


def dv_message(exc: BaseException) -> str:
    """The useful line of a dv-processing exception: its C++ messages carry the source
    location first and a stack trace after (``Stacktrace:``), neither of which tells a user
    anything."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    if "Stacktrace:" in lines:
        lines = lines[:lines.index("Stacktrace:")]
    text = next((line.split(":", 1)[1].strip() for line in lines
                 if line.startswith("RuntimeError:")), lines[-1] if lines else "")
    # boost's "[system:111 at /vcpkg/.../reactive_socket_service.hpp:590 in function ...]"
    return text.split(" [system:", 1)[0] or type(exc).__name__


def dv_events(raw: np.ndarray) -> np.ndarray:
    """An ``EventStore.numpy()`` array (``timestamp`` int64 us, ``x``/``y`` int16,
    ``polarity`` int8) as :data:`~evslip.core.EVENT_DTYPE` (a copy: the store's memory is the
    library's). A negative coordinate (never valid) wraps to >= 32768, outside every sensor, so
    the pipeline drops and counts it instead of moving it."""
    events = np.empty(raw.shape[0], dtype=EVENT_DTYPE)
    events["t"] = raw["timestamp"]
    events["x"] = raw["x"].astype(np.uint16)
    events["y"] = raw["y"].astype(np.uint16)
    events["p"] = raw["polarity"] != 0
    return events


def camera_label(descriptor: Any) -> str:
    """DV's name of a discovered camera, ``MODEL_SERIAL`` (e.g. ``DAVIS_00000499``)."""
    model = str(getattr(descriptor, "cameraModel", "")).rsplit(".", 1)[-1]
    return f"{model}_{descriptor.serialNumber}" if model else str(descriptor.serialNumber)


def pick_dv_camera(descriptors: list[Any], name: str = "") -> Any:
    """The camera to open among ``dv.io.camera.discover()``'s descriptors: the first one, or the
    one whose serial number is ``name`` (or ends ``name``, as in DV's ``DAVIS346_00000499``).
    :class:`~evslip.errors.SourceError` when there is none."""
    if not descriptors:
        raise SourceError("no iniVation camera found: dv-processing's camera discovery lists "
                          "none (is one plugged in, and does this user have USB access to it: "
                          "iniVation's udev rules on Linux?)")
    if not name:
        return descriptors[0]
    for d in descriptors:
        serial = str(d.serialNumber)
        if name == serial or name.endswith("_" + serial):
            return d
    found = ", ".join(camera_label(d) for d in descriptors)
    raise SourceError(f"no iniVation camera with serial number {name!r} found (found: {found})")


def parse_dv_address(spec: str) -> tuple[str, int, dict[str, str]]:
    """``dv+tcp://HOST:PORT[?stall_timeout_s=S|none]`` -> ``(host, port, options)``.

    ``HOST`` is a name, an IPv4 address or a bracketed IPv6 address (``[::1]``). The port is
    required: DV's network output has no fixed port (each output module is set its own).
    """
    parts = urlsplit(spec)
    if parts.scheme != "dv+tcp":
        raise ConfigError(f"a DV network stream is dv+tcp://HOST:PORT, got {spec!r}")
    try:
        port = parts.port
    except ValueError:
        raise ConfigError(f"bad port in {spec!r}: a DV network stream is dv+tcp://HOST:PORT "
                          "with PORT in 1..65535") from None
    host = parts.hostname
    if not host or port is None or port == 0:
        raise ConfigError(f"a DV network stream is dv+tcp://HOST:PORT (the port of DV's network "
                          f"output), got {spec!r}")
    if parts.path not in ("", "/") or parts.fragment:
        raise ConfigError(f"a DV network stream has no path: dv+tcp://HOST:PORT, got {spec!r}")
    options = {}
    for key, values in parse_qs(parts.query, keep_blank_values=True, strict_parsing=False).items():
        if key != "stall_timeout_s":
            raise ConfigError(f"unknown option {key!r} in {spec!r} (known: stall_timeout_s)")
        options[key] = values[-1]
    return host, port, options


def format_address(host: str, port: int) -> str:
    """``host:port``, an IPv6 address in brackets (``[::1]:7777``)."""
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


def resolve_host(host: str, port: int) -> str:
    """The IP address of ``host`` (``dv.io.NetworkReader`` takes addresses only: given a name
    such as ``localhost`` it fails with 'Invalid argument')."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise SourceError(f"DV network stream {format_address(host, port)}: unknown host {host!r} "
                          f"({exc.strerror})") from None
    # IPv4 first: DV listens on IPv4 unless told otherwise
    infos.sort(key=lambda info: info[0] != socket.AF_INET)
    return infos[0][4][0]


def probe_dv_stream(address: str, port: int, *, timeout_s: float = CONNECT_TIMEOUT_S,
                    where: str | None = None) -> None:
    """Check, within ``timeout_s``, that a dv-processing network writer answers at
    ``address:port`` with its stream header; :class:`~evslip.errors.SourceError` otherwise.

    Why: ``dv.io.NetworkReader``'s constructor blocks, holding Python's global lock, until the
    header arrives; on a host that drops packets, or a port where something else listens, it
    would freeze the whole process (the ctrl-C handler included). This probe connection is closed
    at once; the writer sees a client come and go.
    """
    where = where or format_address(address, port)
    try:
        with socket.create_connection((address, port), timeout=timeout_s) as sock:
            head = b""
            deadline = time.monotonic() + timeout_s
            while len(head) < _HEADER_PROBE_BYTES:
                sock.settimeout(max(1e-3, deadline - time.monotonic()))
                chunk = sock.recv(_HEADER_PROBE_BYTES - len(head))
                if not chunk:
                    break
                head += chunk
    except ConnectionRefusedError:
        raise SourceError(f"DV network stream {where}: connection refused (nothing listens "
                          "there: is DV's network output running, on this port?)") from None
    except TimeoutError:
        raise SourceError(f"DV network stream {where}: no answer within {timeout_s:g} s (host "
                          "unreachable, a firewall, or not a DV stream)") from None
    except OSError as exc:
        raise SourceError(f"DV network stream {where}: {exc.strerror or exc}") from None
    if not head:
        raise SourceError(f"DV network stream {where}: the server closed the connection without "
                          "a stream header (a DV output already serving its maximum number of "
                          "clients?)")
    if head[8:12] != _HEADER_ID:
        raise SourceError(f"DV network stream {where}: the server there does not speak DV's "
                          f"protocol (no dv-processing stream header; got {len(head)} bytes)")


def stall_option(text: str) -> float | None:
    """The ``stall_timeout_s`` of a ``dv+tcp://`` address: seconds, or ``none`` (never)."""
    if text.strip().lower() in ("none", "off", "never"):
        return None
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"stall_timeout_s must be seconds or 'none', got {text!r}") from None
    return value
