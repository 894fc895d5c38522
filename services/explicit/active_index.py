"""Active sets as bit masks, and a hash index over them that compiled kernels read.

The exploration keys its regions by active set. Python's dictionaries do that for Python code; the
kernel that plans a region's crossings (``solver._plan_crossings``) needs the same answers without a
call back into Python for each facet, so each set is also kept here: 𝒜 ⊂ {0, …, m − 1} as ⌈m/64⌉ 64-bit
words, in an open-addressing table (linear probing, at most half full).
"""

from __future__ import annotations

import numba
import numpy as np

#: Bits in a word of a mask.
WORD_BITS = 64
#: Slots of a new index (a power of two).
_INITIAL_SLOTS = 1024
#: Multiplier of the hash of a mask (odd; wraps modulo 2⁶⁴).
_HASH_MULTIPLIER = 0x9E3779B97F4A7C15 - (1 << 64)


def words_for(m: int) -> int:
    """Words of a mask over m constraints."""
    return max(1, -(-m // WORD_BITS))


@numba.njit(cache=True)
def mask_of(active: np.ndarray, words: int) -> np.ndarray:
    """The mask of the constraints ``active``."""
    mask = np.zeros(words, np.int64)
    for i in active:
        mask[i // WORD_BITS] |= np.int64(1) << (i % WORD_BITS)
    return mask


@numba.njit(cache=True)
def _slot(keys: np.ndarray, values: np.ndarray, mask: np.ndarray) -> int:
    """The slot that holds ``mask``, or the empty slot where it would go."""
    h = np.int64(0)
    for w in range(mask.size):
        h = (h ^ mask[w]) * _HASH_MULTIPLIER
    slots = values.size
    at = (h ^ (h >> 29)) & (slots - 1)
    while values[at] >= 0:
        same = True
        for w in range(mask.size):
            if keys[at, w] != mask[w]:
                same = False
                break
        if same:
            return at
        at = (at + 1) & (slots - 1)
    return at


@numba.njit(cache=True)
def lookup(keys: np.ndarray, values: np.ndarray, mask: np.ndarray) -> int:
    """The value of ``mask`` in the index, or −1."""
    return values[_slot(keys, values, mask)]


@numba.njit(cache=True)
def insert(keys: np.ndarray, values: np.ndarray, mask: np.ndarray, value: int) -> bool:
    """Set the value of ``mask``; True when it was not in the index."""
    at = _slot(keys, values, mask)
    new = values[at] < 0
    keys[at] = mask
    values[at] = value
    return new


@numba.njit(cache=True)
def _insert_set(keys: np.ndarray, values: np.ndarray, active: np.ndarray, value: int) -> bool:
    """:func:`insert` of the mask of ``active`` (one call from Python: a mask handed back costs ~1 µs)."""
    return insert(keys, values, mask_of(active, keys.shape[1]), value)


@numba.njit(cache=True)
def _rehashed(keys: np.ndarray, values: np.ndarray, slots: int) -> tuple[np.ndarray, np.ndarray]:
    grown_keys = np.zeros((slots, keys.shape[1]), np.int64)
    grown_values = np.full(slots, -1, np.int64)
    for at in range(values.size):
        if values[at] >= 0:
            insert(grown_keys, grown_values, keys[at], values[at])
    return grown_keys, grown_values


class ActiveSetIndex:
    """Active set → non-negative int, for kernels (``keys`` and ``values`` are passed to them whole:
    a kernel reads them with :func:`lookup`). An empty slot holds the value −1."""

    def __init__(self, m: int) -> None:
        self.words = words_for(m)
        self.keys = np.zeros((_INITIAL_SLOTS, self.words), np.int64)
        self.values = np.full(_INITIAL_SLOTS, -1, np.int64)
        self._count = 0

    def __setitem__(self, active: tuple[int, ...], value: int) -> None:
        if value < 0:
            raise ValueError(f"an index value must be non-negative, got {value}")
        self.reserve(1)
        if _insert_set(self.keys, self.values, np.array(active, dtype=np.int64), value):
            self._count += 1

    def reserve(self, extra: int) -> None:
        """Room for ``extra`` more sets at most half full, so that a kernel may insert them itself with
        :func:`insert` (then :meth:`inserted` counts them)."""
        slots = self.values.size
        while 2 * (self._count + extra) > slots:
            slots *= 2
        if slots != self.values.size:
            self.keys, self.values = _rehashed(self.keys, self.values, slots)

    def inserted(self, count: int) -> None:
        """Count ``count`` new sets that a kernel inserted, within :meth:`reserve`'s room."""
        self._count += count

    def get(self, active: tuple[int, ...]) -> int:
        """The value of ``active``, or −1 (for tests and diagnostics; kernels call :func:`lookup`)."""
        return int(lookup(self.keys, self.values, mask_of(np.array(active, dtype=np.int64), self.words)))

    def __len__(self) -> int:
        return self._count
