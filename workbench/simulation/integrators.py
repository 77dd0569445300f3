"""Fixed-step integration strategies (rockit-style: small and interchangeable).

Each strategy maps a right-hand side ``f(z, u, t)`` (CasADi expressions) and a step ``dt`` to the
expression of ``z(t + dt)``, with the input ``u`` held over the step (zero-order hold).
"""

from __future__ import annotations

from typing import Callable

from workbench.config.settings import Integrator

RHS = Callable[[object, object, object], object]


def euler(f: RHS, z, u, t, dt):
    """Explicit Euler: ``z + dt f(z, u, t)``."""
    return z + dt * f(z, u, t)


def rk4(f: RHS, z, u, t, dt):
    """Classical fourth-order Runge-Kutta with u held and the time-varying terms (d(t)) evaluated
    at t, t + dt/2 and t + dt."""
    k1 = f(z, u, t)
    k2 = f(z + dt / 2 * k1, u, t + dt / 2)
    k3 = f(z + dt / 2 * k2, u, t + dt / 2)
    k4 = f(z + dt * k3, u, t + dt)
    return z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


STRATEGIES = {Integrator.RK4: rk4, Integrator.EULER: euler}
