"""Prophesee RAW (EVT 3.0 / 2.0) and DAT readers: real samples, headers, chunking, bad bytes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from evslip.core import EVENT_DTYPE, SensorGeometry, check_events
from evslip.errors import ConfigError, EventFormatError
from evslip.io.prophesee import evt3_package, open_dat, open_raw

EVT3_HEADER = (b"% Date 2020-09-25 07:48:29\n% evt 3.0\n% plugin_name hal_plugin_gen41_evk3\n")
SETTINGS = settings(max_examples=15, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow,
                                           HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def samples(shared_data):
    out = {}
    for name in ("evt3_sample.raw", "evt2_sample.raw"):
        with open_raw(shared_data / "prophesee" / name) as stream:
            out[name] = (stream.read_all(), stream)
    return out


def test_evt3_sample(samples):
    ea, stream = samples["evt3_sample.raw"]
    assert stream.format_name == "evt3" and ea.metadata["format"] == "evt3"
    assert ea.geometry == SensorGeometry(1280, 720)  # from the Gen4.1 plugin name
    assert check_events(ea.events, ea.geometry) is None
    assert (len(ea), ea.num_on, ea.num_off) == (219_596, 115_532, 104_064)
    assert (ea.t_start_us, ea.t_end_us) == (11_718_656, 11_727_457)
    assert stream.decoder.triggers == 0 and stream.decoder.skipped_before_time == 0


def test_evt2_sample(samples):
    ea, stream = samples["evt2_sample.raw"]
    assert stream.format_name == "evt2"
    assert ea.geometry == SensorGeometry(640, 480)  # Gen3 plugin
    assert check_events(ea.events, ea.geometry) is None
    assert (len(ea), ea.num_on, ea.num_off) == (539_481, 367_855, 171_626)
    assert (ea.t_start_us, ea.t_end_us) == (1_317_888, 1_367_888)


def test_evt3_reader_matches_the_evt3_package(shared_data, samples):
    evt3 = pytest.importorskip("evt3", reason="the optional MIT 'evt3' decoder is not installed")
    other = evt3.decode_file(str(shared_data / "prophesee" / "evt3_sample.raw"))
    ev = samples["evt3_sample.raw"][0].events
    assert samples["evt3_sample.raw"][1].decoder_used == "evslip"  # "auto": evslip's kernel
    np.testing.assert_array_equal(ev["t"], other.timestamp.astype(np.int64))
    np.testing.assert_array_equal(ev["x"], other.x)
    np.testing.assert_array_equal(ev["y"], other.y)
    np.testing.assert_array_equal(ev["p"], other.polarity)


@settings(max_examples=10, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(chunk_size=st.integers(1, 300_000),
       name_decoder=st.sampled_from([("evt3_sample.raw", "evslip"), ("evt2_sample.raw", "auto"),
                                     ("evt3_sample.raw", "evt3")]))
def test_any_chunk_size_and_read_block_gives_the_same_events(shared_data, samples, monkeypatch,
                                                            tmp_path_factory, chunk_size,
                                                            name_decoder):
    import evslip.io.prophesee as pro

    name, decoder = name_decoder
    if decoder == "evt3":
        pytest.importorskip("evt3", reason="the optional MIT 'evt3' decoder is not installed")
    if chunk_size < 50:  # tiny chunks: a slice of the file, or the test would take long
        monkeypatch.setattr(pro, "READ_WORDS", 1001)
        monkeypatch.setattr(pro, "CHECK_WORDS", 517)
        path = shared_data / "prophesee" / name
        raw = path.read_bytes()[:open_raw(path).data_offset + 8000]
        tmp = tmp_path_factory.mktemp("slice") / name
        tmp.write_bytes(raw)
        whole = open_raw(tmp, decoder="evslip").read_all().events
        chunks = list(open_raw(tmp, chunk_size=chunk_size, decoder=decoder))
        assert all(len(c) == chunk_size for c in chunks[:-1])
        np.testing.assert_array_equal(np.concatenate(chunks), whole)
        return
    monkeypatch.setattr(pro, "READ_WORDS", 4099)  # many reads: state must cross them
    monkeypatch.setattr(pro, "CHECK_WORDS", 3001)
    whole = samples[name][0].events
    chunks = list(open_raw(shared_data / "prophesee" / name, chunk_size=chunk_size,
                           decoder=decoder))
    assert all(len(c) == chunk_size for c in chunks[:-1])
    np.testing.assert_array_equal(np.concatenate(chunks), whole)


def _raw_file(tmp_path, header: bytes, words: list[int], dtype="<u2", name="f.raw"):
    p = tmp_path / name
    p.write_bytes(header + np.array(words, dtype=dtype).tobytes())
    return p


def test_header_variants(tmp_path):
    words = [0x8001, 0x6002, 0x0009, 0x2805]
    p = _raw_file(tmp_path, b"% format EVT3;height=20;width=30\n% end\n", words)
    ea = open_raw(p).read_all()
    assert ea.geometry == SensorGeometry(30, 20)
    assert ea.events.tolist() == [(4098, 5, 9, 1)]
    p = _raw_file(tmp_path, b"% evt 3.0\n% geometry 64x48\n", words, name="g.raw")
    assert open_raw(p).geometry == SensorGeometry(64, 48)
    assert open_raw(p, geometry=SensorGeometry(16, 16)).geometry == SensorGeometry(16, 16)
    # "% end" ends the header even when the data starts with a '%' byte (0x25)
    p = _raw_file(tmp_path, b"% evt 3.0\n% geometry 64x48\n% end\n", [0x0025, *words],
                  name="pct.raw")
    assert len(open_raw(p).read_all()) == 1
    p = _raw_file(tmp_path, b"% evt 3.0\n", words, name="nosize.raw")
    with pytest.raises(EventFormatError, match="sensor size"):
        open_raw(p)
    assert len(open_raw(p, width=10, height=10).read_all()) == 1
    p = _raw_file(tmp_path, b"% evt 2.1\n% geometry 64x48\n", words, name="e21.raw")
    with pytest.raises(EventFormatError, match="not supported"):
        open_raw(p)
    p = _raw_file(tmp_path, b"% Date today\n", words, name="nofmt.raw")
    with pytest.raises(EventFormatError, match="event format"):
        open_raw(p)
    p = tmp_path / "nohdr.raw"
    p.write_bytes(np.array(words, "<u2").tobytes())
    with pytest.raises(EventFormatError, match="no '%' header"):
        open_raw(p)
    with pytest.raises(ConfigError):
        open_raw(tmp_path / "g.raw", on_unsorted="sort")


def test_evt3_wrap_and_unsorted_policy(tmp_path):
    words = [0x8FFF, 0x6FF0, 0x0001, 0x2002,   # t = 2**24 - 16
             0x8000, 0x6001, 0x2003,           # wrapped: t = 2**24 + 1
             0x8000, 0x6000, 0x2004]           # 1 us back in time
    p = _raw_file(tmp_path, EVT3_HEADER, words)
    with pytest.raises(EventFormatError, match="not sorted") as info:
        open_raw(p).read_all()
    assert info.value.offset == len(EVT3_HEADER) + 2 * 9
    stream = open_raw(p, on_unsorted="drop")
    assert stream.read_all().events["t"].tolist() == [2**24 - 16, 2**24 + 1]
    assert stream.decoder.dropped == 1


@SETTINGS
@given(data=st.data())
def test_corrupt_or_truncated_raw_gives_format_error_or_valid_events(shared_data, tmp_path_factory,
                                                                    data):
    name = data.draw(st.sampled_from(["evt3_sample.raw", "evt2_sample.raw"]))
    raw = bytearray((shared_data / "prophesee" / name).read_bytes()[:40_000])
    for _ in range(data.draw(st.integers(0, 5))):
        pos = data.draw(st.integers(0, len(raw) - 1))
        raw[pos] ^= data.draw(st.integers(1, 255))
    cut = data.draw(st.integers(0, len(raw)))
    p = tmp_path_factory.mktemp("raw") / "c.raw"
    p.write_bytes(bytes(raw[:cut]))
    decoder = "auto"
    if name == "evt3_sample.raw" and evt3_package() is not None:
        decoder = data.draw(st.sampled_from(["auto", "evt3"]))
    try:
        ea = open_raw(p, chunk_size=data.draw(st.integers(1, 5000)), decoder=decoder).read_all()
    except EventFormatError:
        return
    assert check_events(ea.events, ea.geometry) is None


def test_truncated_word_is_an_error_with_offset(shared_data, tmp_path):
    raw = (shared_data / "prophesee" / "evt2_sample.raw").read_bytes()
    p = tmp_path / "t.raw"
    p.write_bytes(raw[:-3])
    with pytest.raises(EventFormatError, match="truncated") as info:
        open_raw(p).read_all()
    assert info.value.offset == len(raw) - 4


# --------------------------------------------------------------------------- DAT
def _dat(tmp_path, t, x, y, p, header=b"% Data file containing CD events.\n% Width 304\n% Height 240\n",
         name="f.dat", type_size=b"\x0c\x08"):
    data = (np.asarray(x, np.uint32) | (np.asarray(y, np.uint32) << 14)
            | (np.asarray(p, np.uint32) << 28))
    rec = np.empty((len(t), 2), "<u4")
    rec[:, 0] = np.asarray(t, np.uint64) & 0xFFFFFFFF
    rec[:, 1] = data
    path = tmp_path / name
    path.write_bytes(header + type_size + rec.tobytes())
    return path


def test_dat_round_trip_with_32_bit_wrap(tmp_path):
    rng = np.random.default_rng(3)
    n = 5000
    t = np.sort(rng.integers(2**32 - 1_000_000, 2**32 + 1_000_000, n))
    x, y, p = rng.integers(0, 304, n), rng.integers(0, 240, n), rng.integers(0, 2, n)
    path = _dat(tmp_path, t, x, y, p)
    for chunk_size in (7, 777, n):
        chunks = list(open_dat(path, chunk_size=chunk_size))
        ev = np.concatenate(chunks)
        assert ev.dtype == EVENT_DTYPE
        assert ev["t"].tolist() == t.tolist()
        assert ev["x"].tolist() == x.tolist() and ev["y"].tolist() == y.tolist()
        assert ev["p"].tolist() == p.tolist()
    assert open_dat(path).geometry == SensorGeometry(304, 240)


def test_dat_bad_input(tmp_path):
    good = _dat(tmp_path, [1, 2, 3], [1, 2, 3], [1, 2, 3], [0, 1, 0])
    raw = good.read_bytes()
    (tmp_path / "trunc.dat").write_bytes(raw[:-3])
    with pytest.raises(EventFormatError, match="truncated"):
        open_dat(tmp_path / "trunc.dat")
    bad_p = _dat(tmp_path, [1, 2], [1, 2], [1, 2], [0, 5], name="p.dat")
    with pytest.raises(EventFormatError, match="polarity") as info:
        open_dat(bad_p).read_all()
    assert info.value.offset is not None
    back = _dat(tmp_path, [5, 3], [1, 2], [1, 2], [0, 1], name="b.dat")
    with pytest.raises(EventFormatError, match="not sorted"):
        open_dat(back).read_all()
    assert open_dat(back, on_unsorted="drop").read_all().events["t"].tolist() == [5]
    outside = _dat(tmp_path, [1], [400], [1], [0], name="o.dat")
    with pytest.raises(EventFormatError, match="outside"):
        open_dat(outside).read_all()
    size16 = _dat(tmp_path, [1], [1], [1], [0], name="s.dat", type_size=b"\x0c\x10")
    with pytest.raises(EventFormatError, match="size 16"):
        open_dat(size16)
    nosize = _dat(tmp_path, [1], [1], [1], [0], header=b"% Data file containing CD events.\n",
                  name="n.dat")
    with pytest.raises(EventFormatError, match="sensor size"):
        open_dat(nosize)
    assert len(open_dat(nosize, geometry=SensorGeometry(8, 8)).read_all()) == 1


# --------------------------------------------------------------------------- decoder="evt3"
def _evt3_words(n_groups: int, t0: int = 0) -> list[int]:
    """Valid EVT 3.0 words: per group a TIME_HIGH, TIME_LOW, ADDR_Y and two ADDR_X (ON, OFF)."""
    words = []
    for k in range(n_groups):
        t = t0 + 3 * k
        words += [0x8000 | ((t >> 12) & 0xFFF), 0x6000 | (t & 0xFFF), 0x0000 | (k % 48),
                  0x2800 | (k % 64), 0x2000 | ((k + 1) % 64)]
    return words


def test_evt3_package_decoder_agrees_and_relocates_errors(tmp_path, monkeypatch):
    pytest.importorskip("evt3", reason="the optional MIT 'evt3' decoder is not installed")
    import evslip.io.prophesee as pro

    monkeypatch.setattr(pro, "CHECK_WORDS", 1000)
    monkeypatch.setattr(pro, "READ_WORDS", 3000)
    header = b"% evt 3.0\n% geometry 64x48\n"
    good = _evt3_words(2000)
    p = _raw_file(tmp_path, header, good, name="good.raw")
    stream = open_raw(p, decoder="evt3")
    ev = stream.read_all().events
    assert stream.decoder_used == "evt3" and len(ev) == 4000
    np.testing.assert_array_equal(ev, open_raw(p, decoder="evslip").read_all().events)
    # defects after the cross-checked words: the package ignores or accepts them, evslip's
    # checks catch them, and evslip's decoder names the exact byte offset
    at = 6001
    for name, word, match, bad_at in (("outside", 0x2000 | 64, "outside", at),
                                      ("code", 0xB123, "unknown word type", at),
                                      ("back", 0x6000, "not sorted", at + 2)):  # a TIME_LOW
        words = list(good)
        words[at] = word
        q = _raw_file(tmp_path, header, words, name=f"{name}.raw")
        with pytest.raises(EventFormatError, match=match) as ours:
            open_raw(q, decoder="evslip").read_all()
        with pytest.raises(EventFormatError, match=match) as theirs:
            open_raw(q, decoder="evt3").read_all()
        assert theirs.value.offset == ours.value.offset == len(header) + 2 * bad_at
    # a jump back of the time-high counter evslip counts as a wrap and the package does not
    words = good[:6000] + [0x8000 | 0xFFF, 0x6000, 0x2001, 0x8100, 0x6000, 0x2002]
    q = _raw_file(tmp_path, header, words, name="jump.raw")
    assert len(open_raw(q, decoder="evslip").read_all()) == 2402
    with pytest.raises(EventFormatError, match="disagree"):
        open_raw(q, decoder="evt3").read_all()
    # an event between the first TIME_HIGH and any TIME_LOW (faery leaves out a TIME_LOW of
    # 0): both decoders keep it at the time high (was: evslip dropped it, the package kept it)
    q = _raw_file(tmp_path, header, [0x8000, 0x0002, 0x2803] + good, name="start.raw")
    stream = open_raw(q, decoder="evt3")
    ev = stream.read_all().events
    assert stream.decoder_used == "evt3" and stream.decoder_fallback is None
    assert ev[0].tolist() == (0, 3, 2, 1) and len(ev) == 4001
    np.testing.assert_array_equal(ev, open_raw(q, decoder="evslip").read_all().events)
    q = _raw_file(tmp_path, header, good[:3001], name="odd.raw")
    q.write_bytes(q.read_bytes() + b"\x01")
    with pytest.raises(EventFormatError, match="truncated") as info:
        open_raw(q, decoder="evt3").read_all()
    assert info.value.offset == len(header) + 2 * 3001


def test_a_decoder_fallback_is_reported(tmp_path, monkeypatch):
    """decoder='evt3' quietly read with evslip's kernel when the package's first events
    differed (issue 17 item 5): now a DecoderFallbackWarning, decoder_fallback, metadata."""
    pytest.importorskip("evt3", reason="the optional MIT 'evt3' decoder is not installed")
    import evslip.io.prophesee as pro

    monkeypatch.setattr(pro, "CHECK_WORDS", 1000)
    # a time-high step back of 0xEFF that evslip takes for a 24-bit wrap, the package not
    start = [0x8FFF, 0x6000, 0x2001, 0x8100, 0x6000, 0x2002]
    words = start + _evt3_words(300, t0=(1 << 24) + 0x100000 + 10)
    q = _raw_file(tmp_path, b"% evt 3.0\n% geometry 64x48\n", words, name="wrap.raw")
    stream = open_raw(q, decoder="evt3")
    with pytest.warns(pro.DecoderFallbackWarning, match="evt3 package was not used"):
        ea = stream.read_all()
    assert stream.decoder_used == "evslip" and "differ" in stream.decoder_fallback
    assert ea.metadata["decoder_fallback"] == stream.decoder_fallback
    assert ea.events["t"][:2].tolist() == [0xFFF000, (1 << 24) + 0x100000]
    np.testing.assert_array_equal(ea.events, open_raw(q, decoder="evslip").read_all().events)


def test_decoder_option(shared_data, tmp_path):
    with pytest.raises(ConfigError, match="decoder must be"):
        open_raw(shared_data / "prophesee" / "evt3_sample.raw", decoder="rust")
    with pytest.raises(ConfigError, match="EVT 3.0"):
        open_raw(shared_data / "prophesee" / "evt2_sample.raw", decoder="evt3")


# ---------------------------------------------------------------- issue 15, item 10
@pytest.mark.parametrize("decoder", ["evslip", "evt3"])
def test_a_raw_file_without_events_is_an_error(tmp_path, capsys, decoder):
    """Was: 0 events, and `evslip convert` wrote a file evslip then refused."""
    from evslip.cli.main import main

    if decoder == "evt3" and evt3_package() is None:
        pytest.skip("the optional evt3 package is not installed")
    header = b"% evt 3.0\n% geometry 64x48\n% end\n"
    for words, match in (([], r"no events$"),
                         ([0x8001, 0x6002, 0xA001, 0xA000], r"no events \(the data holds 2 "
                                                            r"trigger\(s\)"),
                         ([0x0009, 0x2805], r"no events \(the data holds 0 trigger\(s\) and 1 "
                                            "event")):
        p = _raw_file(tmp_path, header, words)
        with pytest.raises(EventFormatError, match=match):
            open_raw(p, decoder=decoder).read_all()
    out = tmp_path / "out.npz"
    assert main(["convert", str(p), str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "no events" in err and "Traceback" not in err
    assert not out.exists()


def test_a_dat_file_without_events_is_an_error(tmp_path):
    p = _dat(tmp_path, [], [], [], [])
    with pytest.raises(EventFormatError, match="no events"):
        open_dat(p).read_all()
    assert len(open_dat(_dat(tmp_path, [5], [1], [2], [1], name="one.dat")).read_all()) == 1
