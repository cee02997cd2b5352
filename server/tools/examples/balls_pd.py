"""The balls paper's PD of eq. (2) as an external controller of a twin in mode ``external``:
I = I0 + K1 (z1 - Z~10) + K2 dz1/dt, the velocity a backward difference through the first-order
low-pass the twin's own controller uses. Gains, reference and filter come from the twin's
settings (``io/spec``), so its trace equals the built-in ``single`` mode's, bit for bit.

    python -m server.tools.examples.balls_pd --connect tcp/127.0.0.1:7447 --twin-id twin     # a live twin
    python -m server.tools.examples.balls_pd --listen tcp/127.0.0.1:7450 --twin-id sim &      # a batch run:
    maglev-twin simulate --set mode=external --controller tcp/127.0.0.1:7450 --duration 5 --out run.csv
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from server.tools.controller import Controller, command_line
from twin.blocks import lowpass_alpha


class BallsPD(Controller):
    name = "balls-pd (eq. 2)"

    def on_spec(self, spec: dict[str, Any]) -> None:
        s = spec["settings"]
        self.i0, self.k1, self.k2, self.z_ref = s["gains.i0"], s["gains.k1"], s["gains.k2"], s["setpoint.z1"]
        self.dt = spec["dt_s"]
        self.alpha = lowpass_alpha(s["params.velocity_filter_hz"], self.dt)
        self.previous, self.velocity = s["params.initial_z1_m"], 0.0  # the PM at rest where it starts
        self.first = True

    def control(self, t: float, sensors: np.ndarray) -> Sequence[float]:
        z1 = sensors[0]
        if self.first and t > 0.0:  # joined a twin already running: start at rest on this reading
            self.previous = z1
        self.first = False
        self.velocity = self.velocity + self.alpha * ((z1 - self.previous) / self.dt - self.velocity)
        self.previous = z1
        return [self.i0 + self.k1 * (z1 - self.z_ref) + self.k2 * self.velocity]


def main(argv: Sequence[str] | None = None) -> int:
    return command_line(lambda _args: BallsPD(), __doc__.split("\n\n")[0], argv)


if __name__ == "__main__":
    raise SystemExit(main())
