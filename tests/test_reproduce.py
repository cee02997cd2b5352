"""`maglev-twin reproduce --quick`: the report, its figures and data, and every "reproduces"
verdict checked against its tolerance here."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from server.tools.reproduce import (
    CALIBRATED,
    CONSISTENT,
    DIFFERS,
    INCONSISTENT,
    INDEPENDENT,
    KINDS,
    NOT_REPRODUCIBLE,
    REPRODUCES,
    reproduce,
    summary_table,
)

README = Path(__file__).resolve().parents[1] / "README.md"


def test_reproduce_quick_writes_the_report_and_every_reproducing_verdict_holds(tmp_path):
    items = reproduce(tmp_path, quick=True)
    assert {i.rig for i in items} == {"balls", "lamstf", "angstrom"}
    for item in items:
        assert item.kind in KINDS, item.key  # every verdict says what kind of check it is
        assert item.verdict in (REPRODUCES, DIFFERS, NOT_REPRODUCIBLE, CONSISTENT, INCONSISTENT, CALIBRATED)
        if item.verdict == REPRODUCES:  # only an independent check may reproduce a paper's number
            assert item.kind == INDEPENDENT, item.key
        if item.kind == CALIBRATED:
            assert item.reason, item.key  # says what it was calibrated from
        if item.verdict in (REPRODUCES, CONSISTENT, CALIBRATED):
            for twin_value, paper_value, rtol in item.checks:
                assert abs(twin_value - paper_value) <= rtol * abs(paper_value), (item.key, twin_value, paper_value)
        if item.verdict == DIFFERS:
            assert item.reason or item.checks, item.key  # a difference says why, or shows its numbers
        if item.figure:
            png = tmp_path / item.figure
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
            assert png.with_suffix(".csv").read_text().count("\n") >= 7  # the data behind the figure
    report = (tmp_path / "report.md").read_text()
    assert "| lamstf | Table 4" in report and "![" in report and "- kind of check: calibrated" in report
    assert "Built by `maglev-twin reproduce --quick` in " in report and " cores." in report  # says how long it took
    assert sum(i.verdict == REPRODUCES for i in items) >= 8
    # The README's summary is this command's output, not typed: rebuild it when an item changes.
    assert summary_table(items) in README.read_text(), "README's summary table differs from `maglev-twin reproduce --quick`"


def test_the_cli_prints_the_summary_table(tmp_path):
    done = subprocess.run([sys.executable, "-m", "server.cli", "reproduce", "--rig", "lamstf", "--out", str(tmp_path), "--quick"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "| lamstf | Table 1" in done.stdout and (tmp_path / "report.md").exists()
