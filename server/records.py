"""Writing sample blocks to files: CSV with SI units in the header."""

from __future__ import annotations

import io
from collections.abc import Mapping
from typing import TextIO

import numpy as np

from twin.simulator import SampleBlock


def csv_header(channels: tuple[str, ...], units: Mapping[str, str]) -> str:
    """``seq,t [s],position/z1 [m],...``: one column per channel, unit in brackets."""
    return ",".join(["seq", "t [s]"] + [f"{name} [{units[name]}]" for name in channels])


def write_csv(out: TextIO, block: SampleBlock, units: Mapping[str, str], *, header: bool = True) -> None:
    """Write ``block`` as CSV rows (``repr``-exact floats, ``nan`` where a body is absent)."""
    if header:
        out.write(csv_header(block.channels, units) + "\n")
    seq = np.arange(block.seq, block.seq + len(block), dtype=float)
    table = np.column_stack([seq, block.t_s, block.data])
    np.savetxt(out, table, delimiter=",", fmt=["%d", "%.17g"] + ["%.17g"] * block.data.shape[1])


def csv_text(block: SampleBlock, units: Mapping[str, str]) -> str:
    """The CSV of ``block`` as one string."""
    buffer = io.StringIO()
    write_csv(buffer, block, units)
    return buffer.getvalue()
