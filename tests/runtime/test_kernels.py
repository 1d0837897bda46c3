"""The runtime's numba kernels against their plain twins."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from evslip.core import EVENT_DTYPE
from evslip.runtime import _kernels as K
from runtime.naive_runtime import naive_accept_mask, naive_check_chunk


@st.composite
def chunks(draw):
    n = draw(st.integers(0, 40))
    t = draw(st.lists(st.integers(0, 60), min_size=n, max_size=n))
    x = draw(st.lists(st.integers(0, 12), min_size=n, max_size=n))
    y = draw(st.lists(st.integers(0, 12), min_size=n, max_size=n))
    p = draw(st.lists(st.integers(-1, 2), min_size=n, max_size=n))
    ev = np.zeros(n, dtype=EVENT_DTYPE)
    ev["t"], ev["x"], ev["y"], ev["p"] = t, x, y, p
    return ev, draw(st.integers(-5, 30))


@settings(max_examples=150, deadline=None)
@given(chunks())
def test_kernels_match_naive(case):
    ev, floor = case
    assert tuple(K.check_chunk(ev, floor, 10, 10)) == naive_check_chunk(ev, floor, 10, 10)
    assert tuple(K.check_chunk(ev[::2], floor, 10, 10)) == naive_check_chunk(ev[::2], floor, 10,
                                                                             10)
    args = (ev["t"], ev["x"], ev["y"], ev["p"], floor, 10, 10)
    keep = np.empty(ev.size, dtype=np.bool_)
    last = K.accept_mask(*args, keep)
    want_keep, want_last = naive_accept_mask(*[a.tolist() if hasattr(a, "tolist") else a
                                               for a in args])
    assert keep.tolist() == want_keep
    assert last == want_last


def test_check_chunk_names_the_first_problem():
    ev = np.zeros(4, dtype=EVENT_DTYPE)
    ev["t"] = [5, 6, 4, 7]
    assert tuple(K.check_chunk(ev, 0, 10, 10)) == (2, K.BACKWARDS, 6)
    ev["t"] = [5, 6, 7, 8]
    ev["x"][1] = 10
    assert tuple(K.check_chunk(ev, 0, 10, 10)) == (1, K.OUTSIDE, 5)
    assert tuple(K.check_chunk(ev, 6, 11, 10)) == (0, K.BACKWARDS, 6)
    assert tuple(K.check_chunk(ev, 0, 11, 10)) == (-1, K.OK, 8)
    assert tuple(K.check_chunk(ev[:0], 3, 11, 10)) == (-1, K.OK, 3)
