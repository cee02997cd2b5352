"""The bounded store of recent samples that the live twin and every dashboard keep."""

from __future__ import annotations

import threading

import numpy as np

from twin.simulator import SampleBlock


class SampleRing:
    """Bounded store of the most recent samples (fixed memory: capacity x channels floats).

    Thread-safe on its own small lock, so that readers need no runtime lock: ``latest`` copies
    in pieces, newest first, holding the lock for one piece at a time, so that a 60 s history
    read never holds up the writer (the live loop) for the whole copy.
    """

    PIECE = 8192
    """Rows copied per lock hold (8192 x 65 channels: ~4 MB, about a millisecond)."""

    def __init__(self, capacity: int, channels: tuple[str, ...]) -> None:
        self.channels = channels
        self.capacity = capacity
        self._lock = threading.Lock()
        self._seq = np.zeros(capacity, dtype=np.int64)
        self._t = np.zeros(capacity)
        self._data = np.zeros((capacity, len(channels)))
        self._count = 0  # total samples ever appended
        self._drops = 0  # rewinds' drops so far: a copy that saw one starts again
        self._held = 0  # the valid rows: the last ``_held`` before ``_count`` (fewer than the capacity after a rewind's drop)

    def append(self, seq0: int, block: SampleBlock) -> None:
        n = len(block)
        if n >= self.capacity:
            block = SampleBlock(block.seq + n - self.capacity, block.t_s[-self.capacity:], block.data[-self.capacity:], block.channels)
            seq0 += n - self.capacity
            n = self.capacity
        with self._lock:
            index = (self._count + np.arange(n)) % self.capacity
            self._seq[index] = seq0 + np.arange(n)
            self._t[index] = block.t_s
            self._data[index] = block.data
            self._count += n
            self._held = min(self._held + n, self.capacity)

    def drop_from(self, t_s: float) -> int:
        """Forget the newest samples from simulated time ``t_s`` on (a rewind): the next append
        follows the last sample before it. Returns how many were dropped."""
        with self._lock:
            held = self._held
            index = (self._count - 1 - np.arange(held)) % self.capacity  # newest first
            later = int(np.argmin(self._t[index] >= t_s)) if held and self._t[index[-1]] < t_s else held
            self._count -= later
            self._held -= later  # the slots below stay invalid however full the ring was
            self._drops += 1
            return later

    def __len__(self) -> int:
        return self._held

    def latest(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The last ``n`` samples (fewer if fewer are held): (seq, t in s, data).

        Consecutive samples always: if appends overwrite the oldest part of the window while
        it is being copied, the result starts after them.
        """
        while True:  # again from the newest if a rewind dropped samples while they were copied
            with self._lock:
                end, held, generation = self._count, self._held, self._drops
            start = end - min(n, held)
            pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
            dropped = False
            while end > start:
                lo = max(start, end - self.PIECE)
                with self._lock:
                    dropped = self._drops != generation
                    oldest = self._count - self._held  # rows before this one are overwritten
                    trimmed = lo < oldest
                    lo = max(lo, oldest)
                    if lo < end and not dropped:
                        index = np.arange(lo, end) % self.capacity
                        pieces.append((self._seq[index], self._t[index], self._data[index]))
                if trimmed or dropped:
                    break
                end = lo
            if not dropped:
                break
        if not pieces:
            return self._seq[:0].copy(), self._t[:0].copy(), self._data[:0].copy()
        if len(pieces) == 1:
            return pieces[0]
        pieces.reverse()
        return tuple(np.concatenate(part) for part in zip(*pieces))  # type: ignore[return-value]
