"""Test doubles of rigs: the balls rig under other names (a rig with no 3D scene)."""

from __future__ import annotations

import dataclasses

from twin.rigs.balls import INFO, BallsRig


class SceneLessRig(BallsRig):
    """The balls rig registered as ``sceneless``: the dashboard has no scene for it."""

    info = dataclasses.replace(INFO, name="sceneless", title="Balls without a scene (test double)")
