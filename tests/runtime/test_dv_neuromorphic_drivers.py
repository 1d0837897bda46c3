"""The neuromorphic-drivers source against the installed package: every call it makes, the
device choice on the library's own records, the event conversion, the camera-less open."""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np
import pytest

from evslip.errors import SourceError
from evslip.runtime.sources import (
    ND_EVENT_FIELDS,
    NeuromorphicDriversSource,
    make_source,
    nd_events,
    pick_nd_device,
)

nd = pytest.importorskip("neuromorphic_drivers")


def _listed(serial, error=None, name="INIVATION_DAVIS346"):
    return nd.ListedDevice(name=nd.Name[name], connection=nd.Connection.USB_HIGH, address="",
                           serial=serial, error=error)


def test_neuromorphic_drivers_has_the_calls_the_source_makes():
    params = inspect.signature(nd.open).parameters
    assert {"serial", "iterator_timeout"} <= set(params)
    assert params["serial"].default is None and params["iterator_timeout"].default is None
    assert not inspect.signature(nd.list_devices).parameters
    assert {"name", "serial", "error"} <= {f.name for f in dataclasses.fields(nd.ListedDevice)}
    for name in ("properties", "serial", "close", "__iter__", "__next__"):
        assert callable(getattr(nd.device.Device, name)), name
    # every packet kind has the polarity events (and their overflow indices) the source reads
    for packet in (nd.Davis346Packet, nd.DvxplorerPacket, nd.Evt3Packet):
        assert {"polarity_events", "polarity_events_overflow_indices"} <= \
            set(packet.__annotations__), packet
    # each device's geometry (properties() of an open device is name_to_properties(name))
    sizes = {n: (int(nd.name_to_properties(n).width), int(nd.name_to_properties(n).height))
             for n in nd.Name}
    assert sizes[nd.Name.INIVATION_DAVIS346] == (346, 260)
    assert sizes[nd.Name.PROPHESEE_EVK4] == (1280, 720)
    assert all(w > 0 and h > 0 for w, h in sizes.values())


def test_no_camera_says_no_neuromorphic_drivers_camera_was_found():
    try:
        listed = nd.list_devices()
    except RuntimeError:  # no USB bus in this process (a container): what the source reports
        listed = []
    if listed:  # pragma: no cover - a camera is attached
        pytest.skip("a neuromorphic-drivers camera is attached")
    for make in (NeuromorphicDriversSource, lambda: make_source("nd:"),
                 lambda: make_source("nd:00050423")):
        with pytest.raises(SourceError, match="no neuromorphic-drivers camera found"):
            make()


def test_device_choice_on_the_library_records():
    first, second = _listed("00000499"), _listed("00050423", name="PROPHESEE_EVK4")
    assert pick_nd_device([first, second], None) is first
    assert pick_nd_device([first, second], "00050423") is second
    with pytest.raises(SourceError, match=r"'123'.*iniVation DAVIS 346 00000499, Prophesee EVK4 00050423"):
        pick_nd_device([first, second], "123")
    with pytest.raises(SourceError, match="no neuromorphic-drivers camera found"):
        pick_nd_device([], None)
    # a device the driver lists with an error (no permission) is named, with that error
    denied = _listed("00000499", error="Access denied (insufficient permissions)")
    with pytest.raises(SourceError, match="cannot be used: Access denied"):
        pick_nd_device([denied], None)
    assert pick_nd_device([denied, second], None) is second


def test_polarity_events_conversion():
    raw = np.zeros(3, dtype=[("t", "<u8"), ("x", "<u2"), ("y", "<u2"), ("on", "?")])
    raw["t"], raw["x"], raw["y"], raw["on"] = [5, 9, 9], [0, 345, 7], [259, 0, 3], [1, 0, 1]
    events = nd_events(raw)
    assert events["t"].tolist() == [5, 9, 9] and events["x"].tolist() == [0, 345, 7]
    assert events["y"].tolist() == [259, 0, 3] and events["p"].tolist() == [1, 0, 1]
    assert ND_EVENT_FIELDS == ("t", "x", "y", "on")
    with pytest.raises(SourceError, match=r"lack the fields \['on'\]"):
        nd_events(np.zeros(2, dtype=[("t", "<u8"), ("x", "<u2"), ("y", "<u2"), ("p", "u1")]))
