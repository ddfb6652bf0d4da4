"""Single-producer single-consumer ring of fixed-size records in shared memory.

The control loop pushes (never blocks: a full ring drops the record and counts it); the writer
process pops in batches. Layout: a header of int64 words, then ``capacity`` slots of the record
dtype. Only the producer writes ``head`` and ``dropped``; only the consumer writes ``tail``; each is
one aligned 8-byte store, and the producer stores the slot before it publishes ``head`` (ordered
on x86-64's TSO; every store here is a separate C call made in program order). The producer
re-reads ``tail`` only when its cached copy says the ring is full.
"""

from __future__ import annotations

import contextlib
import ctypes
from multiprocessing import shared_memory

import numpy as np
from numpy.typing import NDArray

_MAGIC = 0x48494C52494E4731  # "HILRING1"
# header words
_W_MAGIC, _W_CAPACITY, _W_ITEMSIZE, _W_HEAD, _W_TAIL, _W_DROPPED, _W_STOP, _W_READY = range(8)
_HEADER_WORDS = 16  # 128 bytes: the slots start on a cache-line boundary


class ShmRing:
    """A ring of ``capacity`` records of ``dtype`` in a named shared-memory block.

    Create it in the producer (``ShmRing.create``), attach in the consumer (``ShmRing.attach``);
    ``close()`` in both, ``unlink()`` once (the creator, or the consumer if the creator died).
    """

    def __init__(self, shm: shared_memory.SharedMemory, dtype: np.dtype, *, owner: bool) -> None:
        self._shm = shm
        self._owner = owner
        self._closed = False
        self._unlinked = False
        self.dtype = dtype
        buf = shm.buf
        assert buf is not None
        self._hdr = (ctypes.c_int64 * _HEADER_WORDS).from_buffer(buf)
        self._head_word = ctypes.c_int64.from_buffer(buf, _W_HEAD * 8)
        self._tail_word = ctypes.c_int64.from_buffer(buf, _W_TAIL * 8)
        self.capacity = int(self._hdr[_W_CAPACITY])
        self._slots: NDArray[np.void] = np.ndarray((self.capacity,), dtype, buffer=shm.buf, offset=_HEADER_WORDS * 8)
        self._head = int(self._hdr[_W_HEAD])  # producer's private copy of what it published
        self._tail_seen = int(self._hdr[_W_TAIL])  # producer's last look at the consumer's tail

    @classmethod
    def create(cls, dtype: np.dtype, capacity: int) -> ShmRing:
        """Allocate a fresh ring (the producer side)."""
        if capacity < 2:
            raise ValueError(f"ring capacity must be >= 2, got {capacity}")
        size = _HEADER_WORDS * 8 + capacity * dtype.itemsize
        shm = shared_memory.SharedMemory(create=True, size=size)
        try:
            hdr = np.ndarray((_HEADER_WORDS,), np.int64, buffer=shm.buf)
            hdr[:] = 0
            hdr[_W_MAGIC] = _MAGIC
            hdr[_W_CAPACITY] = capacity
            hdr[_W_ITEMSIZE] = dtype.itemsize
            del hdr
            return cls(shm, dtype, owner=True)
        except BaseException:
            shm.close()
            shm.unlink()
            raise

    @classmethod
    def attach(cls, name: str, dtype: np.dtype) -> ShmRing:
        """Open an existing ring by name (the consumer side); checks it holds ``dtype`` records."""
        shm = shared_memory.SharedMemory(name=name)
        hdr = np.ndarray((_HEADER_WORDS,), np.int64, buffer=shm.buf)
        magic, itemsize = int(hdr[_W_MAGIC]), int(hdr[_W_ITEMSIZE])
        del hdr  # release the exported buffer so a failed attach can close
        if magic != _MAGIC or itemsize != dtype.itemsize:
            shm.close()
            raise ValueError(
                f"shared memory {name!r} is not a ring of {dtype.itemsize}-byte records "
                f"(magic {magic:#x}, itemsize {itemsize})"
            )
        return cls(shm, dtype, owner=False)

    @property
    def name(self) -> str:
        return self._shm.name

    # producer side ------------------------------------------------------------------------
    def push(self, record: np.ndarray | np.void) -> bool:
        """Copy one record in; False (and count it) when the ring is full. Never blocks."""
        head = self._head
        if head - self._tail_seen >= self.capacity:
            self._tail_seen = self._tail_word.value  # re-read the consumer only when looking full
            if head - self._tail_seen >= self.capacity:
                self._hdr[_W_DROPPED] += 1
                return False
        self._slots[head % self.capacity] = record
        self._head = head + 1
        self._head_word.value = self._head
        return True

    @property
    def full(self) -> bool:
        """No slot free for the producer now (the consumer's tail re-read)."""
        self._tail_seen = self._tail_word.value
        return self._head - self._tail_seen >= self.capacity

    @property
    def last(self) -> np.void | None:
        """The most recently pushed record (producer side), or None before the first push."""
        return None if self._head == 0 else self._slots[(self._head - 1) % self.capacity]

    # consumer side ------------------------------------------------------------------------
    def pop_many(self, max_count: int) -> NDArray[np.void]:
        """Copy out up to ``max_count`` records (oldest first) and release their slots."""
        tail = self._tail_word.value
        count = min(self._head_word.value - tail, max_count)
        if count <= 0:
            return np.empty(0, self.dtype)
        start = tail % self.capacity
        first = min(count, self.capacity - start)
        out = np.empty(count, self.dtype)
        out[:first] = self._slots[start : start + first]
        if first < count:
            out[first:] = self._slots[: count - first]
        self._tail_word.value = tail + count
        return out

    # both sides -----------------------------------------------------------------------------
    @property
    def pushed(self) -> int:
        """Records accepted so far."""
        return int(self._hdr[_W_HEAD])

    @property
    def popped(self) -> int:
        """Records the consumer has taken so far."""
        return int(self._hdr[_W_TAIL])

    @property
    def dropped(self) -> int:
        """Records refused because the ring was full."""
        return int(self._hdr[_W_DROPPED])

    def __len__(self) -> int:
        return int(self._hdr[_W_HEAD]) - int(self._hdr[_W_TAIL])

    # one word per signal, each written by one side only
    def request_stop(self) -> None:
        """Producer: no more records will come; the consumer drains and finishes."""
        self._hdr[_W_STOP] = 1

    @property
    def stop_requested(self) -> bool:
        return bool(self._hdr[_W_STOP])

    def mark_ready(self) -> None:
        """Consumer: attached and writing."""
        self._hdr[_W_READY] = 1

    @property
    def ready(self) -> bool:
        return bool(self._hdr[_W_READY])

    def close(self) -> None:
        """Release this process's mapping (idempotent)."""
        if self._closed:
            return
        self._closed = True
        del self._hdr, self._head_word, self._tail_word, self._slots
        self._shm.close()

    def unlink(self) -> None:
        """Remove the shared-memory block from the system (idempotent; before or after close)."""
        if self._unlinked:
            return
        self._unlinked = True
        with contextlib.suppress(FileNotFoundError):
            self._shm.unlink()

    def __enter__(self) -> ShmRing:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
        if self._owner:
            self.unlink()
