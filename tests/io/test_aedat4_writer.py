"""Issue 17 item 3: the AEDAT4 writer, read back by dv-processing, the ``aedat`` decoder and
evslip; and files dv-processing writes (uncompressed and LZ4) read by evslip."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from evslip.cli.main import main
from evslip.core import DAVIS346, SensorGeometry, make_events
from evslip.errors import ConfigError
from evslip.io import read_events, write_events
from evslip.io.aedat_writer import MAGIC, write_aedat4

dv = pytest.importorskip("dv_processing", reason="dv-processing (evslip[dv]) is not installed")
aedat = pytest.importorskip("aedat", reason="the aedat decoder (evslip[aedat4]) is not installed")


def _events(n: int, seed: int = 3, t0: int = 1_600_000_000_000_000) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return make_events(np.cumsum(rng.integers(0, 40, n)) + t0, rng.integers(0, 346, n),
                       rng.integers(0, 260, n), rng.integers(0, 2, n))


def _dv_events(path) -> tuple[np.ndarray, tuple[int, int], tuple[int, int]]:
    rec = dv.io.MonoCameraRecording(str(path))
    batches = []
    while True:
        batch = rec.getNextEventBatch()
        if batch is None:
            break
        batches.append(batch.numpy())
    got = np.concatenate(batches)
    ev = make_events(got["timestamp"], got["x"], got["y"], got["polarity"])
    return ev, tuple(rec.getEventResolution()), tuple(rec.getTimeRange())


def _aedat_events(path) -> tuple[np.ndarray, list[int]]:
    packets = [p for p in aedat.Decoder(str(path)) if "events" in p]
    got = np.concatenate([p["events"] for p in packets])
    return (make_events(got["t"].astype(np.int64), got["x"], got["y"], got["on"].astype(np.int8)),
            [p["events"].shape[0] for p in packets])


@pytest.mark.parametrize("per_packet,chunks", [(10_000, 1), (1, 3), (777, 50)])
def test_three_readers_read_what_evslip_writes(tmp_path, per_packet, chunks):
    n = 2_345 if per_packet == 1 else 23_456
    ev = _events(n)
    f = tmp_path / "out.aedat4"
    write_events(f, np.array_split(ev, chunks), geometry=DAVIS346, events_per_packet=per_packet)
    assert f.read_bytes().startswith(MAGIC)
    assert not [p for p in tmp_path.iterdir() if p != f]  # no temporary left
    mine = read_events(f)
    np.testing.assert_array_equal(mine.events, ev)
    assert mine.geometry == DAVIS346
    theirs, size, time_range = _dv_events(f)
    np.testing.assert_array_equal(theirs, ev)
    assert size == (346, 260)
    assert time_range == (int(ev["t"][0]), int(ev["t"][-1]))  # from the file data table
    decoded, sizes = _aedat_events(f)
    np.testing.assert_array_equal(decoded, ev)
    assert sizes == [min(per_packet, n - k) for k in range(0, n, per_packet)]


def _flatbuffer_table(buf: bytes, table: int, n_fields: int) -> list[int]:
    vt = table - struct.unpack_from("<i", buf, table)[0]
    vt_size = struct.unpack_from("<H", buf, vt)[0]
    return [table + struct.unpack_from("<H", buf, vt + 4 + 2 * k)[0] if 4 + 2 * k < vt_size else 0
            for k in range(n_fields)]


def test_the_file_data_table_indexes_every_packet(tmp_path):
    """Read back the header and the FTAB with a generic flatbuffer walk: one entry per packet,
    pointing at its data, with its count and first / last time."""
    ev = _events(2_500)
    f = tmp_path / "out.aedat4"
    write_aedat4(f, [ev], geometry=DAVIS346, events_per_packet=1_000)
    data = f.read_bytes()
    hlen = struct.unpack_from("<I", data, len(MAGIC))[0]
    header = data[len(MAGIC) + 4:len(MAGIC) + 4 + hlen]
    comp_at, fdp_at, _ = _flatbuffer_table(header, struct.unpack_from("<I", header, 0)[0], 3)
    assert struct.unpack_from("<i", header, comp_at)[0] == 0  # NONE
    table_at = struct.unpack_from("<q", header, fdp_at)[0]
    pos, packets = len(MAGIC) + 4 + hlen, []
    while pos < table_at:
        sid, size = struct.unpack_from("<II", data, pos)
        packets.append((pos + 8, sid, size))
        pos += 8 + size
    assert pos == table_at and len(packets) == 3
    ftab = data[table_at + 4:]  # after the size prefix
    assert ftab[4:8] == b"FTAB"
    (vec_field,) = _flatbuffer_table(ftab, struct.unpack_from("<I", ftab, 0)[0], 1)
    vec = vec_field + struct.unpack_from("<I", ftab, vec_field)[0]
    assert struct.unpack_from("<I", ftab, vec)[0] == 3
    for i, (offset, sid, size) in enumerate(packets):
        at = vec + 4 + 4 * i
        entry = at + struct.unpack_from("<I", ftab, at)[0]
        fields = _flatbuffer_table(ftab, entry, 5)
        # int64 fields 8-aligned from the size prefix (where readers' buffers start)
        assert [(fields[k] + 4) % 8 for k in (0, 2, 3, 4)] == [0, 0, 0, 0]
        byte_offset, = struct.unpack_from("<q", ftab, fields[0])
        assert (byte_offset, *struct.unpack_from("<ii", ftab, fields[1])) == (offset, sid, size)
        count, t_start, t_end = (struct.unpack_from("<q", ftab, fields[k])[0] for k in (2, 3, 4))
        part = ev[1_000 * i:1_000 * (i + 1)]
        assert (count, t_start, t_end) == (part.shape[0], part["t"][0], part["t"][-1])


@pytest.mark.parametrize("compression", ["NONE", "LZ4"])
def test_evslip_reads_what_dv_processing_writes_and_back(tmp_path, compression):
    ev = _events(5_000, seed=9)
    f = tmp_path / "dv.aedat4"
    config = dv.io.MonoCameraWriter.Config("evslip-test")
    config.addEventStream((346, 260))
    config.compression = getattr(dv.CompressionType, compression)
    writer = dv.io.MonoCameraWriter(str(f), config)
    for part in np.array_split(ev, 7):
        store = dv.EventStore()
        for t, x, y, p in part[["t", "x", "y", "p"]].tolist():
            store.push_back(t, x, y, bool(p))
        writer.writeEvents(store)
    del writer  # closes the file (writes its data table)
    mine = read_events(f)
    np.testing.assert_array_equal(mine.events, ev)
    assert mine.geometry == DAVIS346
    # and back through evslip's writer: dv-processing reads the same events
    out = tmp_path / "again.aedat4"
    write_events(out, mine)
    np.testing.assert_array_equal(_dv_events(out)[0], ev)


def test_convert_writes_aedat4(tmp_path, capsys):
    ev = _events(3_000, seed=4)
    src = tmp_path / "in.h5"
    write_events(src, ev, geometry=DAVIS346)
    assert main(["convert", str(src), str(tmp_path / "out.aedat4"), "--chunk-size", "1000"]) == 0
    assert "wrote 3,000 events" in capsys.readouterr().err
    np.testing.assert_array_equal(_dv_events(tmp_path / "out.aedat4")[0], ev)
    assert main(["convert", str(src), str(tmp_path / "out.bin"), "--format", "aedat4"]) == 0
    np.testing.assert_array_equal(read_events(tmp_path / "out.bin", format="aedat4").events, ev)


def test_what_aedat4_cannot_hold_is_a_config_error_and_no_file(tmp_path):
    f = tmp_path / "out.aedat4"
    ev = _events(100)
    with pytest.raises(ConfigError, match="int16"):
        write_events(f, ev, geometry=SensorGeometry(40_000, 10))
    neg = ev.copy()
    neg["t"] = np.arange(100) - 50
    with pytest.raises(ConfigError, match=r"event 0 has t=-50 us"):
        write_events(f, neg, geometry=DAVIS346, events_per_packet=7)
    with pytest.raises(ConfigError, match="events_per_packet"):
        write_events(f, ev, geometry=DAVIS346, events_per_packet=0)
    with pytest.raises(ConfigError, match="needs the sensor geometry"):
        write_events(f, ev.copy())
    # a failure after some packets were written leaves no file either
    outside = ev.copy()
    outside["x"][60] = 400
    with pytest.raises(ConfigError, match="from index"):
        write_events(f, [outside[:50], outside[50:]], geometry=DAVIS346, events_per_packet=10)
    assert not list(tmp_path.iterdir())
