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

    def drop_from(self, t_s: float) -> int:
        """Forget the newest samples from simulated time ``t_s`` on (a rewind): the next append
        follows the last sample before it. Returns how many were dropped."""
        with self._lock:
            held = min(self._count, self.capacity)
            index = (self._count - 1 - np.arange(held)) % self.capacity  # newest first
            later = int(np.argmin(self._t[index] >= t_s)) if held and self._t[index[-1]] < t_s else held
            self._count -= later
            return later

    def __len__(self) -> int:
        return min(self._count, self.capacity)

    def latest(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The last ``n`` samples (fewer if fewer are held): (seq, t in s, data).

        Consecutive samples always: if appends overwrite the oldest part of the window while
        it is being copied, the result starts after them.
        """
        with self._lock:
            end = self._count
        start = end - min(n, end, self.capacity)
        pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        while end > start:
            lo = max(start, end - self.PIECE)
            with self._lock:
                oldest = self._count - self.capacity  # rows before this one are overwritten
                trimmed = lo < oldest
                lo = max(lo, oldest)
                if lo < end:
                    index = np.arange(lo, end) % self.capacity
                    pieces.append((self._seq[index], self._t[index], self._data[index]))
            if trimmed:
                break
            end = lo
        if not pieces:
            return self._seq[:0].copy(), self._t[:0].copy(), self._data[:0].copy()
        if len(pieces) == 1:
            return pieces[0]
        pieces.reverse()
        return tuple(np.concatenate(part) for part in zip(*pieces))  # type: ignore[return-value]
