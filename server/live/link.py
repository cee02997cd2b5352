"""The dashboard inside ``serve``: a link (``web.link.TwinLink``) that calls the Runtime directly."""

from __future__ import annotations

from typing import Any

from server.live import branching
from server.live.runtime import Runtime
from server.tools.experiments import ExperimentManager
from server.wire.events import EventLog
from twin import SampleBlock, ValidationError, command_from_dict
from twin.commands import COMMAND_KINDS


class LocalLink:
    """The dashboard inside ``serve``: calls the Runtime directly, and the experiment manager
    for branches (``server.live.branching``, as the REST routes do); without one a rewind
    leaves its branch unreplayed and what-ifs are refused."""

    def __init__(self, runtime: Runtime, experiments: ExperimentManager | None = None) -> None:
        self.runtime = runtime
        self.experiments = experiments
        self._events = EventLog()
        runtime.add_listener(self)

    # Runtime listener: events only (samples are read from the runtime's own ring).
    def on_samples(self, batch: Any) -> None:
        pass

    def on_event(self, event: dict[str, Any]) -> None:
        self._events.append(event)

    def events_since(self, count: int) -> tuple[int, list[dict[str, Any]]]:
        return self._events.since(count)

    def rig_info(self) -> dict[str, Any]:
        return self.runtime.info.as_dict()

    def status(self) -> dict[str, Any]:
        return self.runtime.status()

    def latest(self) -> dict[str, Any]:
        return self.runtime.latest()

    def samples(self, seconds: float) -> SampleBlock:
        seq, t, data, channels = self.runtime.recent(seconds)
        return SampleBlock(int(seq[0]) if len(seq) else 0, t, data, channels)

    def samples_between(self, from_t_s: float, to_t_s: float) -> SampleBlock:
        return self.runtime.history_samples(from_t_s, to_t_s)

    def history(self) -> dict[str, Any]:
        return self.runtime.history_status()

    def command(self, kind: str, payload: Any = None) -> Any:
        r = self.runtime
        spec = COMMAND_KINDS.get(kind)
        if spec is None:
            raise ValidationError("command", f"unknown command {kind!r}")
        if spec.twin:
            return r.submit(command_from_dict({kind: payload}))
        if kind == "run":
            return r.set_run(payload.get("running"), payload.get("speed"))
        if kind == "step":
            return r.step(payload)
        if kind == "rig":
            return r.switch_rig(payload)
        if kind == "rewind":
            if self.experiments is None:
                return r.rewind(**branching.fields_of(payload, ("t_s", "seconds_back")))
            return branching.rewind(r, self.experiments, payload)
        raise AssertionError(f"runtime command {kind!r} not handled")

    # Branches (GET/POST /api/twin/branches, GET .../{id}/data).
    def branches(self) -> list[dict[str, Any]]:
        return branching.branches(self.runtime, self.experiments) if self.experiments is not None else []

    def branch(self, body: dict[str, Any]) -> dict[str, Any]:
        if self.experiments is None:
            raise ValidationError("branch", "this twin runs no experiment worker")
        return branching.start_what_if(self.runtime, self.experiments, body)

    def branch_csv(self, branch_id: str) -> str:
        if self.experiments is None:
            raise ValidationError("branch_id", f"no branch {branch_id!r}")
        return branching.branch_csv(self.experiments, branch_id).decode()

    def close(self) -> None:
        self.runtime.remove_listener(self)
