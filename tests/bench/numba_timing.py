"""What every rig benchmark prints first: the numba compile time of a first run."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile


def compile_time_s(rig: str) -> tuple[float, float]:
    """Wall time (s) of a rig's first tick in a fresh process with an empty numba cache, then
    again with that cache filled.

    ``rig``: a registry name (``make_rig``), or ``"module:Class"`` for a rig class that is not
    registered (yet), e.g. ``"twin.rigs.angstrom:AngstromRig"``.
    """
    if ":" in rig:
        module, _, cls = rig.partition(":")
        make = f"import importlib; rig = getattr(importlib.import_module({module!r}), {cls!r})()"
    else:
        make = f"from twin import make_rig; rig = make_rig({rig!r})"
    code = f"import time; t=time.perf_counter(); from twin import Simulator; {make}; Simulator(rig).run(1); print(time.perf_counter()-t)"
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        first = float(subprocess.check_output([sys.executable, "-c", code], env=env))
        cached = float(subprocess.check_output([sys.executable, "-c", code], env=env))
    return first, cached
