"""The event model: dtype, geometry, container, validation."""

import numpy as np
import pytest

from evslip.core import (
    DAVIS240C,
    EVENT_DTYPE,
    MAX_COORD,
    MAX_SENSOR_SIZE,
    ColumnError,
    EventArray,
    SensorGeometry,
    check_events,
    column_dtype_problem,
    coordinate_column,
    geometry_from_values,
    make_events,
    polarity_column,
    time_column_us,
    validate_events,
)


def test_dtype_fields_and_units():
    assert EVENT_DTYPE.names == ("t", "x", "y", "p")
    assert EVENT_DTYPE["t"] == np.dtype("<i8")
    assert EVENT_DTYPE["x"] == np.dtype("<u2") and EVENT_DTYPE["y"] == np.dtype("<u2")
    assert EVENT_DTYPE["p"] == np.dtype("i1")


def test_make_events_maps_signed_polarity_and_checks_lengths():
    ev = make_events([1, 2, 3], [0, 1, 2], [3, 4, 5], [-1, 1, 0])
    assert ev["p"].tolist() == [0, 1, 0]
    with pytest.raises(ValueError, match="'y' has 2 elements"):
        make_events([1, 2, 3], [0, 1, 2], [3, 4], [1, 1, 1])


def test_geometry_shape_and_bad_values():
    assert DAVIS240C.shape == (180, 240)
    assert str(DAVIS240C) == "240x180"
    for bad in (0, -3, 1.5, True, 70000, 65537):
        with pytest.raises(ValueError):
            SensorGeometry(bad, 10)


def test_geometry_contains_far_edges():
    g = SensorGeometry(4, 3)
    assert g.contains(np.array([3, 4, 0]), np.array([2, 0, 3])).tolist() == [True, False, False]


def test_check_events_reports_first_problem():
    ev = make_events([5, 4], [0, 0], [0, 0], [1, 1])
    assert "not sorted" in check_events(ev)
    ev = make_events([1, 2], [0, 240], [0, 0], [1, 1])
    assert "outside" in check_events(ev, DAVIS240C)
    assert check_events(ev) is None  # without geometry, coordinates are not judged
    bad_p = make_events([1], [0], [0], [1])
    bad_p["p"] = 3
    assert "polarity 3" in check_events(bad_p)
    assert "dtype" in check_events(np.zeros(3))
    with pytest.raises(ValueError):
        validate_events(make_events([2, 1], [0, 0], [0, 0], [0, 0]))


def test_eventarray_slicing_is_half_open_and_concatenation_checks_geometry():
    ev = make_events([10, 20, 20, 30], [1, 2, 3, 4], [0, 0, 0, 0], [1, 0, 1, 0])
    ea = EventArray(ev, DAVIS240C, {"path": "x"})
    assert len(ea.slice_time(20, 30)) == 2
    assert len(ea.slice_time(None, 20)) == 1
    assert len(ea.slice_time(40, 10)) == 0
    assert (ea.num_on, ea.num_off, ea.t_start_us, ea.t_end_us) == (2, 2, 10, 30)
    joined = EventArray.concatenate([ea.slice_time(None, 20), ea.slice_time(20, None)])
    assert np.array_equal(joined.events, ev)
    with pytest.raises(ValueError, match="cannot concatenate"):
        EventArray.concatenate([ea, EventArray.empty(SensorGeometry(10, 10))])
    with pytest.raises(TypeError):
        ea.metadata["path"] = "y"  # read-only


def test_eventarray_rejects_invalid_events():
    with pytest.raises(ValueError, match="outside"):
        EventArray(make_events([1], [300], [0], [1]), DAVIS240C)
    empty = EventArray.empty(DAVIS240C)
    assert len(empty) == 0 and empty.t_start_us is None and empty.duration_us == 0


def test_the_coordinate_range_and_the_geometry_agree():
    """Every uint16 coordinate fits a sensor (x = 65535 needs width 65536), none beyond."""
    assert MAX_COORD == np.iinfo(EVENT_DTYPE["x"]).max == 65535
    assert MAX_SENSOR_SIZE == MAX_COORD + 1
    g = SensorGeometry(MAX_SENSOR_SIZE, MAX_SENSOR_SIZE)
    assert g.contains(np.array([MAX_COORD]), np.array([MAX_COORD])).all()
    with pytest.raises(ValueError, match="more than 65536"):
        SensorGeometry(MAX_SENSOR_SIZE + 1, 1)


def test_columns_are_checked_not_cast():
    assert coordinate_column(np.array([0.0, 65535.0])).tolist() == [0, 65535]
    for bad, index in ((np.array([1, 65536]), 1), (np.array([-1.0]), 0), (np.array([2.5]), 0),
                       (np.array([np.nan]), 0), (np.array([1, 2**64 - 1], np.uint64), 1)):
        with pytest.raises(ColumnError) as info:
            coordinate_column(bad, "y")
        assert info.value.index == index and info.value.reason.startswith("y=")
    assert polarity_column(np.array([1, 0, -1])).tolist() == [1, 0, 0]
    assert polarity_column(np.array([True, False])).tolist() == [1, 0]
    corrupt = np.array([1, 2], np.uint8).view(np.bool_)  # a bool stored as byte 2
    with pytest.raises(ColumnError, match="stored as byte 2"):
        polarity_column(corrupt)
    for bad in (np.array([2]), np.array([0.5]), np.array([np.nan])):
        with pytest.raises(ColumnError, match="polarity"):
            polarity_column(bad)
    for dtype, role in ((np.dtype("S3"), "t"), (np.dtype("?"), "t"), (np.dtype("c16"), "x"),
                        (np.dtype([("a", "i8")]), "x"), (np.dtype("O"), "p"),
                        (np.dtype("M8[us]"), "t")):
        assert column_dtype_problem(dtype, role) is not None
        with pytest.raises(ColumnError, match="has dtype") as info:
            coordinate_column(np.zeros(1, dtype)) if role == "x" else time_column_us(
                np.zeros(1, dtype)) if role == "t" else polarity_column(np.zeros(1, dtype))
        assert info.value.index is None
    assert "compound, array" in column_dtype_problem(np.dtype(("i8", (2,))), "t")  # a field


def test_time_columns_round_to_the_nearest_microsecond_and_never_overflow():
    t = time_column_us(np.array([-1501, -1500, -1499, 1499, 1500]), "ns")
    assert t.tolist() == [-2, -1, -1, 1, 2]  # halves upward: floor(t + 1/2)
    assert time_column_us(np.array([49.007117999, 0.0000005]), "s").tolist() == [49007118, 1]
    assert time_column_us(np.array([2**63 - 1], np.uint64)).tolist() == [2**63 - 1]
    assert time_column_us(np.array([3.0])).tolist() == [3]
    for values, unit, match in ((np.array([2**63], np.uint64), None, "does not fit"),
                                (np.array([2**62]), "ms", "does not fit"),
                                (np.array([1e13]), "s", "does not fit"),
                                (np.array([np.inf]), "s", "not a finite"),
                                (np.array([1.5]), None, "not an integral number")):
        with pytest.raises(ColumnError, match=match):
            time_column_us(values, unit)


def test_geometry_from_values():
    assert geometry_from_values(np.int64(240), "180") == DAVIS240C
    assert geometry_from_values(240.0, np.array([180])) == DAVIS240C
    for w in (240.5, True, "240px", np.nan, 0, 65537, [240, 1]):
        with pytest.raises(ValueError, match="width="):
            geometry_from_values(w, 180)
