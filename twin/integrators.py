"""Plant integrators for the tick kernels (numba), as steps that take the right-hand side's
values rather than the function itself: numba cannot cache a kernel that passes an ``@njit``
function taking arrays as an argument, so the rig evaluates its own right-hand side at the
points these helpers give it.

- RK4 for x'' = a(x) (Nystrom form of the classical RK4), for undamped magnetic bodies:
  ``a1 = a(x)``, ``a2 = a(rk4_position(x, v, h, a1, 2))``, ``a3 = a(rk4_position(x, v, h, a1, 3))``,
  ``a4 = a(rk4_position(x, v, h, a2, 4))``, then ``x, v = rk4_finish(x, v, h, a1, a2, a3, a4)``.
  Both work on floats (one coordinate at a time: no allocation in the kernel) or on arrays;
- ``linearly_implicit_euler``: one Rosenbrock-Euler step (I - h J) dx = h f(x), L-stable, for
  stiff plants such as an oil-damped platen whose mechanical time constant is far below the step.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def rk4_position(x, v, h: float, a, stage: int):
    """Where RK4 evaluates the acceleration of ``stage`` (2, 3 or 4) of a step of length h (s)
    from position x and velocity v; ``a`` is a1 for stages 2 and 3, a2 for stage 4."""
    if stage == 4:
        return x + h * v + 0.5 * h * h * a
    if stage == 3:
        return x + 0.5 * h * v + 0.25 * h * h * a
    return x + 0.5 * h * v


@njit(cache=True, nogil=True)
def rk4_finish(x, v, h: float, a1, a2, a3, a4):
    """(position, velocity) at the end of the RK4 step, from the four stage accelerations."""
    return x + h * v + h * h / 6.0 * (a1 + a2 + a3), v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)


@njit(cache=True, nogil=True)
def linearly_implicit_euler(x: np.ndarray, h: float, rhs: np.ndarray, jacobian: np.ndarray) -> None:
    """One linearly implicit (Rosenbrock-Euler) step of x' = f(x), in place, from f(x) and its
    Jacobian J(x) at the start of the step: (I - h J) dx = h f(x)."""
    x += np.linalg.solve(np.eye(len(x)) - h * jacobian, h * rhs)
