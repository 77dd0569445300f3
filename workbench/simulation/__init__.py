"""Closed-loop simulation: Functions built once, numbers passed in per step."""

from workbench.simulation.closed_loop import ClosedLoop, simulate

__all__ = ["ClosedLoop", "simulate"]
