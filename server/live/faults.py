"""A rig failure on the live twin: held until a reset or a rig switch, and reported.

A rig that raises (``RigFailure`` from the simulator, or anything else as a last line of
defence) never kills the loop: the runtime pauses the twin and latches the failure here. Reads
and commands keep answering; a reset clears it and, if the failure paused the twin, resumes it
(a pause the user asked for meanwhile stays).
"""

from __future__ import annotations

import copy
from typing import Any

from twin import Event, Simulator


class FailureLatch:
    """The failure's text ('' when none) and whether it paused the twin."""

    def __init__(self) -> None:
        self.text = ""
        self.paused = False

    def __bool__(self) -> bool:
        return bool(self.text)

    def clear(self) -> bool:
        """Forget the failure; True if it had paused the twin (which should resume)."""
        resume = bool(self.text) and self.paused
        self.text, self.paused = "", False
        return resume

    def fault_text(self, sim: Simulator) -> str:
        """The simulator's fault text, with a failure that happened outside it appended."""
        text = sim.fault  # holds the simulator's failure text once it latched one
        if self.text and self.text not in text:
            text = "; ".join(filter(None, (text, self.text)))
        return text

    def flags(self, sim: Simulator) -> dict[str, Any]:
        """The fault text and the named faults (``internal`` for a failure) and alarms."""
        faults = list(getattr(sim, "faults", []))
        if self.text and "internal" not in faults:
            faults.append("internal")
        return {"fault": self.fault_text(sim), "faults": faults, "alarms": list(getattr(sim, "alarms", []))}


def is_internal(event: Event) -> bool:
    """A simulator event that records the rig raising (fault flag ``internal``)."""
    return event.kind == "fault" and "internal" in (*event.data.get("raised", ()), *event.data.get("flags", ()))


def warm_up(sim: Simulator) -> None:
    """Compile or load the rig's kernels without touching ``sim``'s state or random stream."""
    warm = getattr(sim, "warm_up", None)
    if warm is not None:
        warm()
    else:  # until every simulator has warm_up: a throwaway copy runs the same kernels
        copy.deepcopy(sim).run(1)
