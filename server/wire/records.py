"""Writing sample blocks to files: CSV with SI units in the header.

Light on purpose (numpy only, no ``twin``): ``maglev-twin log`` writes its CSV with it and must
be writing from its first sample, not seconds later behind scipy's import.
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

if TYPE_CHECKING:
    from twin.simulator import SampleBlock


def csv_comment(rig: str, version: str, schedule: Mapping[str, Any] | None = None) -> str:
    """The CSV's first line, ``# rig balls, model 1``: which physics produced the rows (read
    past it with ``comment="#"`` in pandas and numpy, as a ``#`` line with ``csv``). With
    ``schedule`` (a batch run's, ``twin.schedule``), a second: ``# schedule {...}`` (JSON), what
    the rows are a run of (``maglev-twin fit`` runs it again)."""
    line = f"# rig {rig}, model {version or 'unknown'}"
    return line if schedule is None else line + "\n# schedule " + json.dumps(schedule, separators=(",", ":"), allow_nan=False)


def csv_header(channels: tuple[str, ...], units: Mapping[str, str]) -> str:
    """``seq,t [s],position/z1 [m],...``: one column per channel, unit in brackets."""
    return ",".join(["seq", "t [s]"] + [f"{name} [{units[name]}]" for name in channels])


def write_csv_rows(out: TextIO, seq: int, t_s: np.ndarray, data: np.ndarray) -> None:
    """Rows ``seq, t, channels...`` for samples numbered from ``seq`` (``repr``-exact floats,
    ``nan`` where a body is absent); ``t_s`` (n,) in s, ``data`` (n, channels)."""
    seqs = np.arange(seq, seq + len(t_s), dtype=float)
    table = np.column_stack([seqs, t_s, data])
    np.savetxt(out, table, delimiter=",", fmt=["%d", "%.17g"] + ["%.17g"] * data.shape[1])


def write_csv(out: TextIO, block: SampleBlock, units: Mapping[str, str], *, header: bool = True, comment: str = "") -> None:
    """Write ``block`` as CSV rows, after its header unless ``header`` is false (and before the
    header, ``comment``: ``csv_comment``'s line, if given)."""
    if header:
        out.write((comment + "\n" if comment else "") + csv_header(block.channels, units) + "\n")
    write_csv_rows(out, block.seq, block.t_s, block.data)


def csv_text(block: SampleBlock, units: Mapping[str, str], comment: str = "") -> str:
    """The CSV of ``block`` as one string (``comment``: see ``write_csv``)."""
    buffer = io.StringIO()
    write_csv(buffer, block, units, comment=comment)
    return buffer.getvalue()


def read_csv_text(text: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
    """The inverse of ``csv_text``: (seq, t in s, data, channel names), past its ``#`` lines
    (the floats are written ``repr``-exact, so they read back bit for bit)."""
    lines = [line for line in text.splitlines() if line and not line.startswith("#")]
    names = tuple(column.rsplit(" [", 1)[0] for column in lines[0].split(",")[2:]) if lines else ()
    table = np.loadtxt(lines[1:], delimiter=",", ndmin=2) if len(lines) > 1 else np.zeros((0, 2 + len(names)))
    return table[:, 0].astype(np.int64), table[:, 1], table[:, 2:], names
