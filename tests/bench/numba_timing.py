"""What every rig benchmark prints first: the numba compile time of a first run."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile


def compile_time_s(rig: str) -> tuple[float, float]:
    """Wall time (s) of a rig's first tick in a fresh process with an empty numba cache, then
    again with that cache filled."""
    code = f"import time; t=time.perf_counter(); from twin import Simulator, make_rig; Simulator(make_rig({rig!r})).run(1); print(time.perf_counter()-t)"
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        first = float(subprocess.check_output([sys.executable, "-c", code], env=env))
        cached = float(subprocess.check_output([sys.executable, "-c", code], env=env))
    return first, cached
