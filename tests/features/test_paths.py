"""A feature detector takes the path of a recording where it takes events (issue 19 item 4):
the same labels as for the events read by hand, and the reader's typed errors."""

import numpy as np
import pytest

from evslip.errors import ConfigError, EventFormatError
from evslip.events import as_events
from evslip.features import make_detector
from evslip.io import read_events


@pytest.mark.parametrize("name", ["harris", "arcstar"])
def test_process_of_a_path_equals_process_of_its_events(shared_data, name):
    path = shared_data / "davis240c" / "shapes_rotation" / "events.txt"
    by_hand = make_detector(name, preset="paper").process(read_events(path))
    by_path = make_detector(name, preset="paper").process(path)
    by_str = make_detector(name, preset="paper").process(str(path))
    assert by_hand[0].size == 30_000 and np.count_nonzero(by_hand[0]) > 0
    for labels, scores in (by_path, by_str):
        np.testing.assert_array_equal(labels, by_hand[0])
        np.testing.assert_array_equal(scores, by_hand[1])


def test_a_bad_file_is_the_readers_error(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("0.1 10 20 1\nfoo bar\n")
    with pytest.raises(EventFormatError, match="byte offset 12"):
        make_detector("fast").process(bad)


def test_reader_options_need_a_path():
    ea = as_events(np.zeros(0, dtype=[("t", "<i8")]))  # not a path: returned as is
    assert ea.dtype.names == ("t",)
    with pytest.raises(ConfigError, match="are for a path"):
        as_events(ea, on_unsorted="sort")
