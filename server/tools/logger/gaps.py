"""Gap tracking: which samples of each twin run never arrived.

``seq`` numbers a run's samples without gaps, so a jump forward within one run is a loss (a
``Gap``); a lower seq is a duplicate or a late delivery, which fills its gap instead of counting
twice. A new ``run`` id is a restart, not a gap, and the first message of a run that starts
above seq 0 (the logger joined late) is no gap either. On ``--resume`` a run of the recording
seen again continues after its last recorded seq: what lies between is a gap.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Gap:
    """Samples ``first..last`` (inclusive) of one twin run never arrived."""

    twin: str
    run: str
    first: int
    last: int

    @property
    def count(self) -> int:
        return self.last - self.first + 1

    def describe(self) -> str:
        span = f"{self.first}-{self.last}" if self.last > self.first else f"{self.first}"
        plural = "s" if self.count != 1 else ""
        return f"twin {self.twin} missing seq {span} ({self.count} sample{plural})"


@dataclass
class RunTrack:
    """What has been seen of one twin run."""

    twin: str
    run: str
    first_seq: int
    next_seq: int
    samples: int = 0
    duplicates: int = 0
    resumed_after: int | None = None  # the last seq of this run in the recording resumed


@dataclass
class Observation:
    """What one message meant for the sequence: a new twin or run, a gap, duplicates."""

    new_twin: bool = False
    restart_from: str | None = None  # the previous run id of this twin, if this is a new run
    new_run: bool = False
    resumed: tuple[int, int] | None = None  # (first, last) seq of this run in the recording resumed
    gap: Gap | None = None
    duplicates: int = 0  # samples at or below a seq already seen


class GapTracker:
    """Sequence continuity per (twin, run).

    ``observe(twin, run, seq, n)`` is called for each message of ``n`` samples starting at
    ``seq``. Within a run, the next message must start where the last one ended; a higher seq
    is a gap, a lower one a duplicate (or out-of-order) delivery. Runs are tracked separately,
    so a restart (new run) never counts as a gap, and two runs interleaving (two twins with the
    same id) do not produce false gaps either.

    ``earlier``: (first, last) seq per (twin, run) of a recording being resumed, and
    ``earlier_run`` the run each twin was at there: such a run seen again continues after its
    last recorded seq (what lies between is a gap); another run of that twin is a restart.
    """

    def __init__(self, earlier: dict[tuple[str, str], tuple[int, int]] | None = None, earlier_run: dict[str, str] | None = None) -> None:
        self.runs: dict[tuple[str, str], RunTrack] = {}
        self.current_run: dict[str, str] = dict(earlier_run or {})  # twin -> run of its latest message
        self.earlier = dict(earlier or {})
        self.gaps: list[Gap] = []

    def observe(self, twin: str, run: str, seq: int, n: int) -> Observation:
        obs = Observation()
        track = self.runs.get((twin, run))
        if track is None:
            previous = self.current_run.get(twin)
            obs.resumed = self.earlier.get((twin, run))
            obs.new_twin = previous is None
            obs.new_run = True
            obs.restart_from = previous if previous != run else None
            track = self.runs[(twin, run)] = RunTrack(twin, run, first_seq=seq, next_seq=seq)
            if obs.resumed is not None:
                track.resumed_after = obs.resumed[1]
                track.next_seq = obs.resumed[1] + 1
        self.current_run[twin] = run
        if seq > track.next_seq:
            obs.gap = Gap(twin, run, track.next_seq, seq - 1)
            self.gaps.append(obs.gap)
        elif seq < track.next_seq:
            late = self._fill(twin, run, seq, min(seq + n, track.next_seq) - 1)
            obs.duplicates = min(n, track.next_seq - seq) - late  # samples that filled a gap are not repeats
            track.duplicates += obs.duplicates
        track.samples += n
        track.next_seq = max(track.next_seq, seq + n)
        return obs

    def _fill(self, twin: str, run: str, first: int, last: int) -> int:
        """A late message covering ``first..last``: shrink or split the gaps it fills; return
        how many missing samples it delivered."""
        filled, kept = 0, []
        for gap in self.gaps:
            if gap.twin != twin or gap.run != run or gap.last < first or gap.first > last:
                kept.append(gap)
                continue
            filled += min(gap.last, last) - max(gap.first, first) + 1
            if gap.first < first:
                kept.append(Gap(twin, run, gap.first, first - 1))
            if gap.last > last:
                kept.append(Gap(twin, run, last + 1, gap.last))
        self.gaps = kept
        return filled

    def twins(self) -> list[str]:
        return sorted({twin for twin, _ in self.runs})

    def runs_of(self, twin: str) -> list[RunTrack]:
        return [track for (t, _), track in self.runs.items() if t == twin]

    def gaps_of(self, twin: str) -> list[Gap]:
        return [gap for gap in self.gaps if gap.twin == twin]
