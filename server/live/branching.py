"""Rewinds and branches as the REST API and the dashboard inside ``serve`` both carry them out
(``server.live.api.branches``, ``server.live.link.LocalLink``): one path, so that a rewind from
the dashboard leaves a replayed branch as one over REST does.

A rewind (``Runtime.rewind``) leaves the timeline that went on as a branch of kind ``rewound``,
replayed on the experiment worker; a what-if (kind ``branch``) runs from a rebuilt past tick with
other settings on the same worker, beside the live run, which it does not touch.
"""

from __future__ import annotations

from typing import Any

from server.live.runtime import Runtime
from server.tools.branches import replay_left, run_what_if
from server.tools.experiments import MAX_EXPERIMENT_S, Experiment, ExperimentManager, metrics
from twin import ConflictError, SampleBlock, ValidationError
from twin.values import finite_number

KINDS = ("branch", "rewound")
"""The kinds of stored jobs that are branches."""


def fields_of(body: Any, names: tuple[str, ...], required: tuple[str, ...] = ()) -> dict[str, Any]:
    """A JSON object body's fields, each named in ``names`` and none null (an absent field is
    left out); the twin checks the values.

    Raises:
        ValidationError: not an object, an unknown or null field, a required one missing.
    """
    if not isinstance(body, dict):
        raise ValidationError("body", f"expected a JSON object of {', '.join(names)}")
    for name, value in body.items():
        if name not in names:
            raise ValidationError(name, f"unknown field; expected {', '.join(names)}")
        if value is None:
            raise ValidationError(name, "must not be null (leave it out)")
    for name in required:
        if name not in body:
            raise ValidationError(name, "required")
    return dict(body)


def rewind(runtime: Runtime, experiments: ExperimentManager, body: Any) -> dict[str, Any]:
    """``POST /twin/rewind``: the twin back at ``t_s`` (or ``seconds_back``), paused; the
    timeline it left replayed on the worker (its first ``MAX_EXPERIMENT_S`` at most), stored
    under the branch's id. A store full of running jobs leaves it unreplayed, and the answer
    says so (the branch's history is kept all the same)."""
    answer = runtime.rewind(**fields_of(body, ("t_s", "seconds_back")))
    left = runtime.left_branch(answer["branch"]["id"])
    if left is None or left.to_tick <= left.from_tick:
        return answer
    to_tick = min(left.to_tick, left.from_tick + round(MAX_EXPERIMENT_S / left.dt_s))
    described = {**left.summary(), "replayed_to_tick": to_tick, "replayed_to_t_s": to_tick * left.dt_s}
    try:
        experiments.submit_job("rewound", described, replay_left, left.history, left.from_tick, to_tick, job_id=left.id)
    except ConflictError as error:
        answer["branch"]["replay"] = f"not replayed: {error.message}"
    return answer


def start_what_if(runtime: Runtime, experiments: ExperimentManager, body: Any) -> dict[str, Any]:
    """``POST /twin/branches``: a what-if from ``from_t_s`` (or ``from_seconds_back``) with
    ``settings``, run for ``duration_s`` on the worker; returns ``{"id", "status"}``.

    Raises:
        ValidationError, ConflictError: naming the field (the settings' own names).
    """
    given = fields_of(body, ("from_t_s", "from_seconds_back", "settings", "duration_s"), required=("duration_s",))
    duration = finite_number("duration_s", given["duration_s"])
    if not 0 < duration <= MAX_EXPERIMENT_S:
        raise ValidationError("duration_s", f"expected simulated seconds in (0, {MAX_EXPERIMENT_S:g}], got {duration!r}")
    sim, tick = runtime.branch_start(given.get("from_t_s"), given.get("from_seconds_back"), given.get("settings"))
    ticks = max(1, round(duration * sim.info.tick_rate_hz))
    described = {"rig": sim.info.name, "from_tick": tick, "from_t_s": tick * sim.info.dt_s, "to_tick": tick + ticks,
                 "duration_s": ticks * sim.info.dt_s, "settings": given.get("settings", {})}
    job = experiments.submit_job("branch", described, run_what_if, sim.info.name, sim.checkpoint(), sim.queued, ticks)
    return {"id": job.id, "status": job.status}


def summary(runtime: Runtime, job: Experiment) -> dict[str, Any]:
    """A branch as ``GET /twin/branches/{id}`` gives it: where it starts, its status and
    metrics, and the live run's metrics over the same ticks while the ring holds them."""
    out = {"id": job.id, "status": job.status, "kind": job.kind, "branch": job.schedule, "error": job.error, "metrics": job.metrics}
    if job.result is not None:
        out["events"] = job.result["events"]
        described = job.schedule
        live = runtime.samples_between(described["from_tick"], described.get("replayed_to_tick", described["to_tick"]))
        if live is not None and described.get("rig") == runtime.info.name:
            t, data = live
            out["live"] = metrics(SampleBlock(0, t, data, runtime.info.channel_names), runtime.info.units, 0.0, "")
    return out


def branches(runtime: Runtime, experiments: ExperimentManager) -> list[dict[str, Any]]:
    """Every stored branch, oldest first."""
    return [summary(runtime, job) for job in experiments.jobs(KINDS)]


def branch_csv(experiments: ExperimentManager, branch_id: str) -> bytes:
    """A finished branch's samples as CSV.

    Raises:
        KeyError: no such branch.
        ConflictError: not done yet (field ``status``).
    """
    job = experiments.get(branch_id, KINDS)
    if job is None:
        raise KeyError(branch_id)
    if job.result is None:
        raise ConflictError("status", f"branch is {job.status}; data once done")
    return job.csv()
