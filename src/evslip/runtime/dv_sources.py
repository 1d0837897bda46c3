"""iniVation sources through ``dv-processing`` 2.x (``pip install 'evslip[dv]'``).

- :class:`DvCameraSource`: a camera on this machine's USB (``dv.io.camera.discover`` /
  ``dv.io.camera.open``; the 1.x ``dv.io.CameraCapture`` is gone from dv-processing 2.0).
- :class:`DvNetworkSource`: the TCP event stream of the DV software's network output, or of any
  ``dv.io.NetworkWriter`` (``evslip run dv+tcp://HOST:PORT``), read with ``dv.io.NetworkReader``.

Both are :class:`~evslip.runtime.sources.QueueSource` objects fed by one reader thread that polls
``getNextEventBatch()`` (non-blocking in dv-processing: it returns ``None`` when nothing is
buffered). Event times are kept as the camera gives them (microseconds, DV's clock: Unix time),
as in the AEDAT4 files DV records, so a live run and a run on the recording of the same stream
have the same windows. The geometry is the stream's own event resolution.

The stream ends (the iterator stops, :attr:`~evslip.runtime.sources.QueueSource.end_reason`
says why) when the input stops running: a camera unplugged, the network writer gone. While it
runs but sends nothing, the stall clock of :class:`~evslip.runtime.sources.QueueSource` keeps
windows closing. A failure of the library while reading is raised by the iterator as a
:class:`~evslip.errors.SourceError` after the events received before it.
"""

from __future__ import annotations

import socket
import threading
import time
from typing import Any
from urllib.parse import parse_qs, urlsplit

import numpy as np

from evslip.core import EVENT_DTYPE, SensorGeometry
from evslip.errors import ConfigError, MissingDependencyError, SourceError
from evslip.runtime.sources import QueueSource

#: Sleep between two empty polls of the reader thread (seconds): short next to a 500 us window
#: (it bounds the delay a batch waits in dv-processing's buffer), long enough that an idle
#: stream costs a few thousand cheap calls a second.
POLL_S = 0.0002

#: Time allowed to reach a DV network writer and receive its stream header (seconds): DV
#: answers a connection within milliseconds on a LAN; a host that drops packets or a port that
#: accepts but never speaks (not a DV stream) is reported after this instead of hanging.
CONNECT_TIMEOUT_S = 5.0

#: How long :meth:`DvInputSource.close` waits for the reader thread (seconds): it checks the
#: closed flag every :data:`POLL_S`, so this only matters if the library call itself hangs.
_JOIN_S = 2.0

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


class DvInputSource(QueueSource):
    """A :class:`~evslip.runtime.sources.QueueSource` fed from a dv-processing input (camera or
    network reader) by a reader thread; see the module docstring for when it ends."""

    def __init__(self, dv_input: Any, *, what: str, stall_timeout_s: float | None,
                 metadata: dict, poll_s: float = POLL_S) -> None:
        resolution = dv_input.getEventResolution()
        if resolution is None:
            raise SourceError(f"{what} does not say its event resolution")
        width, height = (int(v) for v in resolution)
        super().__init__(SensorGeometry(width, height), stall_timeout_s=stall_timeout_s,
                         metadata=metadata)
        self.what = what
        self.poll_s = float(poll_s)
        self.n_received = 0
        self._input = dv_input
        self._error: SourceError | None = None
        self._thread = threading.Thread(target=self._read, daemon=True, name="evslip-dv-reader")
        self._thread.start()

    def _read(self) -> None:
        dv_input = self._input
        reason = None
        try:
            while not self.closed:
                batch = dv_input.getNextEventBatch()
                if batch is None:
                    if not dv_input.isRunning():
                        # the input stopped; take what it still buffers, then end
                        while (batch := dv_input.getNextEventBatch()) is not None:
                            self._deliver(batch)
                        reason = self._stopped_reason()
                        break
                    time.sleep(self.poll_s)
                    continue
                self._deliver(batch)
        except Exception as exc:  # the library's own RuntimeErrors: a corrupt packet, USB
            self._error = SourceError(f"{self.what} failed after {self.n_received} events: "
                                      f"{dv_message(exc)}")
            reason = str(self._error)
        finally:
            if reason is None:
                reason = f"{self.what}: closed after {self.n_received} events"
            if self.end_reason is None:
                self.end_reason = reason
            QueueSource.close(self)

    def _deliver(self, batch: Any) -> None:
        if batch.size():
            events = dv_events(batch.numpy())
            self.n_received += events.shape[0]
            self.put(events)

    def _stopped_reason(self) -> str:
        return f"{self.what} stopped after {self.n_received} events"

    def __iter__(self):
        yield from super().__iter__()
        if self._error is not None:
            raise self._error

    def close(self) -> None:
        """Stop reading and release the input (the camera, the network connection)."""
        if self.end_reason is None and not self.closed:
            self.end_reason = f"{self.what}: closed after {self.n_received} events"
        QueueSource.close(self)
        if threading.current_thread() is not self._thread:
            self._thread.join(_JOIN_S)
            if not self._thread.is_alive():
                self._input = None  # the library object goes: camera released, socket closed


def _camera_label(descriptor: Any) -> str:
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
    found = ", ".join(_camera_label(d) for d in descriptors)
    raise SourceError(f"no iniVation camera with serial number {name!r} found (found: {found})")


class DvCameraSource(DvInputSource):
    """A live iniVation camera (DAVIS, DVXplorer...) through dv-processing 2.x.

    Parameters
    ----------
    camera_name:
        Serial number (``00000499``) or DV camera name (``DAVIS346_00000499``); empty: the
        first camera found.
    stall_timeout_s:
        See :class:`~evslip.runtime.sources.QueueSource` (a camera that stops sending).
    """

    def __init__(self, camera_name: str = "", *, stall_timeout_s: float | None = 0.05) -> None:
        dv = import_dv()
        try:
            descriptors = list(dv.io.camera.discover())
        except Exception as exc:
            raise SourceError(f"no iniVation camera found: listing USB cameras failed "
                              f"({dv_message(exc)})") from exc
        descriptor = pick_dv_camera(descriptors, camera_name)
        try:
            camera = dv.io.camera.open(descriptor)
        except Exception as exc:
            raise SourceError(f"the iniVation camera {_camera_label(descriptor)} was found but "
                              f"could not be opened: {dv_message(exc)} (in use by another "
                              f"program?)") from exc
        if not camera.isEventStreamAvailable():
            raise SourceError(f"the iniVation camera {camera.getCameraName()} gives no event "
                              "stream")
        name = camera.getCameraName()
        super().__init__(camera, what=f"the iniVation camera {name}",
                         stall_timeout_s=stall_timeout_s,
                         metadata={"format": "dv-camera", "camera": name})

    def _stopped_reason(self) -> str:
        return f"{self.what} stopped after {self.n_received} events (unplugged?)"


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


def _where(host: str, port: int) -> str:
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


def resolve_host(host: str, port: int) -> str:
    """The IP address of ``host`` (``dv.io.NetworkReader`` takes addresses only: given a name
    such as ``localhost`` it fails with 'Invalid argument')."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise SourceError(f"DV network stream {_where(host, port)}: unknown host {host!r} "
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
    where = where or _where(address, port)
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
    if head[8:12] != _HEADER_ID:
        raise SourceError(f"DV network stream {where}: the server there does not speak DV's "
                          f"protocol (no dv-processing stream header; got {len(head)} bytes)")


def _stall_option(text: str) -> float | None:
    if text.strip().lower() in ("none", "off", "never"):
        return None
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"stall_timeout_s must be seconds or 'none', got {text!r}") from None
    return value


class DvNetworkSource(DvInputSource):
    """The event stream of a DV network output (TCP), e.g. DV's *Network TCP server* output
    module, or a ``dv.io.NetworkWriter`` of another program.

    Parameters
    ----------
    host, port:
        Where the writer listens (a name or an address).
    stall_timeout_s:
        See :class:`~evslip.runtime.sources.QueueSource`: the writer is connected but silent.
        Over a network, raise it above the link's worst hiccup, or windows close ahead of
        late events, which are then dropped (``none``: only the stream closes windows).
    connect_timeout_s:
        Limit on reaching the writer and receiving its stream header.

    Only plain TCP streams: DV's encrypted (TLS) output needs certificates this source does not
    take.
    """

    def __init__(self, host: str, port: int, *, stall_timeout_s: float | None = 0.05,
                 connect_timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        if not isinstance(port, int) or not 0 < port < 65536:
            raise ConfigError(f"the port of a DV network stream is 1..65535, got {port!r}")
        if not float(connect_timeout_s) > 0:
            raise ConfigError(f"connect_timeout_s must be positive, got {connect_timeout_s!r}")
        if stall_timeout_s is not None and not float(stall_timeout_s) > 0:  # before connecting
            raise ConfigError(f"stall_timeout_s must be positive (or None: never), got "
                              f"{stall_timeout_s!r}")
        dv = import_dv()
        where = _where(host, port)
        address = resolve_host(host, port)
        probe_dv_stream(address, port, timeout_s=float(connect_timeout_s), where=where)
        try:
            reader = dv.io.NetworkReader(address, port)
        except Exception as exc:
            raise SourceError(f"DV network stream {where}: {dv_message(exc)}") from exc
        if not reader.isEventStreamAvailable():
            raise SourceError(f"DV network stream {where} carries no events (an output of "
                              "another kind: frames, IMU...?)")
        camera = reader.getCameraName()
        super().__init__(reader, what=f"the DV network stream {where}",
                         stall_timeout_s=stall_timeout_s,
                         metadata={"format": "dv-network", "address": where, "camera": camera})
        self.host, self.port = host, port

    @classmethod
    def from_url(cls, spec: str, **kwargs: Any) -> DvNetworkSource:
        """From ``dv+tcp://HOST:PORT[?stall_timeout_s=S|none]`` (``evslip run``'s SOURCE)."""
        host, port, options = parse_dv_address(spec)
        if "stall_timeout_s" in options:
            kwargs.setdefault("stall_timeout_s", _stall_option(options["stall_timeout_s"]))
        return cls(host, port, **kwargs)

    def _stopped_reason(self) -> str:
        return (f"{self.what} ended: the writer closed the connection after "
                f"{self.n_received} events")
