"""The two-layer WMR swarm of Chapter 5 as ONE engine :class:`~workbench.simulation.engine.System`.

High level: the energetic swarm of Chapter 3 (:mod:`workbench.systems.energetic`), its
sliding-mode virtual controller and the allocation (146) of Tables 13/15, solved by the engine.
Low level: one WMR per swarm member -- the unicycle (165) or the actuated WMR (156) -- driven by
dynamic feedback linearisation (168)-(178) or by the point-ahead law (74)-(76)
(:mod:`workbench.control.lowlevel`), tracking ``x_d = x_i``, ``ẋ_d = v_i`` and ``ẍ_d = v̇_i`` of its
member, with ``v̇_i`` from (88) evaluated inside the dynamics from the held u^ext.

State ``z = [swarm x, v (2nM) | WMR 1 | … | WMR M | guard counts (M)]`` with each WMR block
``[x, y, θ, ξ (, ω_R, ω_L, t_lim) (, x̂, ŷ, θ̂, s_x, s_y, s_θ) (, x_f, y_f, v̂)]``: pose, the
compensator state ξ of (168); for the actuated plant the wheel speeds and the time spent with a
wheel at its voltage limit (the integral of the indicator, inside the step); with a camera the held
measurement and the states of its noise generators; with both, the last frame's position and the
camera's speed estimate.  One counter per WMR of the guard's (178) activations (:class:`Layout`).

**Fed back from the robot** (issue 23).  The DFL's ``η̇`` is the robot's: for the actuated plant
``v = (R_R ω_R + R_L ω_L)/2`` (154) from its wheels, or with a camera ``v̂`` from its last two
frames; for the unicycle v = ξ (:func:`workbench.control.lowlevel.dfl_law`).  The actuated
compensator's ξ -- the speed command -- is held within ``±v_max``, ``v_max = min_w R_w (a1_w U_lim −
a3_w)/a2_w``, the speed the servos (157) settle at under the voltage limit
(:func:`~workbench.control.lowlevel.reachable_speed`; anti-windup by conditional integration and a
clamp in the reset).  The robots start at their member's speed, at most v_max
(``wmr.initial_speed``).

The engine's ``reset`` Function is applied at the start of every step (``sync_every = 1``) and
does, in order:

1. the anti-windup clamp and the guard (178) on every ξ (a state reset, as the thesis words it;
   the same saturation is used for the division in (173) inside the dynamics, so that no RK4
   stage divides by ~0);
2. with a camera, at each frame (every ``1/rate`` s): ``[x̂, ŷ, θ̂] := [x, y, θ] + noise``, the
   noise Gaussian by Box-Muller from MINSTD generators (``s ← 16807 s mod (2³¹−1)``, exact in
   double precision) held in the state -- seeded, reproducible, and inside the compiled step; for
   the actuated plant ``v̂ := ((x̂ − x_f) cos θ̂ + (ŷ − y_f) sin θ̂) · rate`` and ``(x_f, y_f) := (x̂, ŷ)``;
3. every T_swarm (not at t = 0: Section 5.3's step 1 lets the swarm run first): each member's
   position := its WMR's (fed-back) position and its velocity := ``v (cos θ, sin θ)`` with the
   robot's measured speed v; the actuated compensator's ξ restarts from that speed.

Between frames the controller sees the held measurement (a zero-order hold of the camera), or,
with ``camera.predict = true``, the last frame dead-reckoned with the commanded (v, ω) (the
unicycle (165) integrated from the frame on).

Per-run robot diagnostics (:meth:`WmrLayerResult.diagnostics`, ``summary.json``'s
``wmr.diagnostics``) and the warnings ACTUATOR_SATURATED (a robot more than
:data:`SATURATION_SHARE_LIMIT` of the run at its voltage limit) and SINGULARITY_GUARD.

The package, by job: :mod:`~workbench.systems.wmr_swarm.settings` (the four sections and
:func:`load`), :mod:`~workbench.systems.wmr_swarm.layout` (where the states sit, the camera's
generators, z(0)), :mod:`~workbench.systems.wmr_swarm.build` (the System),
:mod:`~workbench.systems.wmr_swarm.results` (the outputs' columns by name, the layer's and the
run's results), :mod:`~workbench.systems.wmr_swarm.loop` (setup and run, :func:`simulate`) and
:mod:`~workbench.systems.wmr_swarm.study` (the T_swarm study).
"""

from workbench.systems.wmr_swarm.build import WmrSwarmSystem, build
from workbench.systems.wmr_swarm.layout import Layout, initial_speed, initial_state, starts_on_reference
from workbench.systems.wmr_swarm.loop import WmrSwarmLoop, simulate
from workbench.systems.wmr_swarm.results import SATURATION_SHARE_LIMIT, WMR_COLUMNS, WmrColumns, WmrLayerResult, \
    WmrSwarmResult, robot_safety_threshold, swarm_columns
from workbench.systems.wmr_swarm.settings import SCHEMA, SECTIONS, TABLE_9, CameraSettings, InitialSpeed, LowLevelSettings, \
    Plant, SyncSettings, WmrSettings, WmrSwarmScenario, load, read_servo_file
from workbench.systems.wmr_swarm.study import TSwarmRow, t_swarm_study

__all__ = ["load", "simulate", "build", "WmrSwarmLoop", "WmrSwarmScenario", "WmrSwarmResult", "Plant",
           "t_swarm_study", "TSwarmRow", "robot_safety_threshold", "SCHEMA", "SECTIONS", "TABLE_9", "SATURATION_SHARE_LIMIT",
           "CameraSettings", "InitialSpeed", "LowLevelSettings", "SyncSettings", "WmrSettings", "read_servo_file",
           "Layout", "initial_speed", "initial_state", "starts_on_reference", "WmrSwarmSystem", "WMR_COLUMNS",
           "swarm_columns", "WmrColumns", "WmrLayerResult"]
