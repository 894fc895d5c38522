"""The hash index of active sets that the compiled crossing plan reads, against a Python dict."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.explicit.active_index import WORD_BITS, ActiveSetIndex, insert, lookup, mask_of, words_for


@given(st.integers(1, 200), st.data())
@settings(max_examples=60, deadline=None)
def test_the_index_answers_as_a_dict_does(m: int, data: st.DataObject) -> None:
    """Insertions (with overwrites) of random active sets, enough to grow the table past its first
    size; every set inserted, and others, are then looked up in both."""
    sets = st.frozensets(st.integers(0, m - 1), max_size=min(m, 9)).map(lambda s: tuple(sorted(s)))
    inserted = data.draw(st.lists(st.tuples(sets, st.integers(0, 10**6)), min_size=1, max_size=1500))
    index, oracle = ActiveSetIndex(m), {}
    for active, value in inserted:
        index[active] = value
        oracle[active] = value
    assert len(index) == len(oracle)
    for active, value in oracle.items():
        assert index.get(active) == value
    for active in data.draw(st.lists(sets, max_size=50)):
        assert index.get(active) == oracle.get(active, -1)


def test_masks_hold_one_bit_per_constraint() -> None:
    assert words_for(64) == 1 and words_for(65) == 2 and words_for(0) == 1
    mask = mask_of(np.array([0, 63, 64, 130], dtype=np.int64), 3)
    assert [int(w) & ((1 << 64) - 1) for w in mask] == [1 | 1 << 63, 1, 1 << (130 - 2 * WORD_BITS)]
    assert not mask_of(np.array([], dtype=np.int64), 2).any()


def test_the_empty_set_and_the_table_arrays_seen_by_kernels() -> None:
    index = ActiveSetIndex(5)
    assert index.get(()) == -1
    index[()] = 7
    assert index.get(()) == 7
    assert lookup(index.keys, index.values, mask_of(np.array([], dtype=np.int64), index.words)) == 7
    assert lookup(index.keys, index.values, mask_of(np.array([2], dtype=np.int64), index.words)) == -1


def test_negative_values_are_refused() -> None:
    with pytest.raises(ValueError, match="non-negative"):
        ActiveSetIndex(5)[(1, 2)] = -1


def test_the_table_grows_and_keeps_every_set() -> None:
    rng = np.random.default_rng(0)
    index, oracle = ActiveSetIndex(70), {}
    while len(oracle) < 5000:
        active = tuple(sorted(set(rng.integers(0, 70, size=rng.integers(0, 8)).tolist())))
        oracle[active] = len(oracle)
        index[active] = oracle[active]
    assert index.values.size >= 2 * len(oracle) and len(index) == len(oracle)
    assert all(index.get(active) == value for active, value in oracle.items())


def test_sets_that_differ_only_beyond_the_first_word_stay_apart() -> None:
    """Every set here has an empty first word, so a look-up that compared only that word would take
    the first set on a probe chain for any other."""
    rng = np.random.default_rng(1)
    index, oracle = ActiveSetIndex(200), {}
    while len(oracle) < 3000:
        active = tuple(sorted(set(rng.integers(WORD_BITS, 200, size=3).tolist())))
        oracle[active] = len(oracle)
        index[active] = oracle[active]
    assert all(index.get(active) == value for active, value in oracle.items())


def test_sets_a_kernel_inserts_within_the_reserved_room_are_all_found() -> None:
    """What the exploration's guess kernel does: reserve room, insert masks directly, count them. The
    table grows at the reservation, not in the kernel, so it is never more than half full."""
    rng = np.random.default_rng(1)
    index, oracle = ActiveSetIndex(90), set()
    for _ in range(40):
        batch = [tuple(sorted(set(rng.integers(0, 90, size=rng.integers(0, 6)).tolist())))
                 for _ in range(int(rng.integers(1, 200)))]
        index.reserve(len(batch))
        slots = index.values.size
        new = sum(insert(index.keys, index.values, mask_of(np.array(a, dtype=np.int64), index.words), 1)
                  for a in batch)
        index.inserted(new)
        oracle.update(batch)
        assert index.values.size == slots and 2 * len(index) <= slots
    assert len(index) == len(oracle)
    assert all(index.get(active) == 1 for active in oracle)
