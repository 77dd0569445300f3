"""The results of a two-layer run: the outputs' columns by name (:class:`WmrColumns`,
:func:`swarm_columns`), the WMR layer (:class:`WmrLayerResult`) and the run
(:class:`WmrSwarmResult`: ``summary.json``, ``wmr.csv``, the warnings)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import casadi as ca
import numpy as np

from workbench.control.gains import PDGains
from workbench.results import SimulationResult, format_number, html_table, text_summary
from workbench.status import RunStatus
from workbench.systems.wmr_swarm.settings import Plant, WmrSwarmScenario

#: a run whose robots spend more than this share of the run at their voltage limit warns
#: (ACTUATOR_SATURATED): the lab scenario thesis-5.4-lab spends 0 %, thesis-5.4 actuated most of it
SATURATION_SHARE_LIMIT = 0.05


# ----------------------------------------------------------------------------- the columns, by name
@dataclass(frozen=True)
class WmrColumns:
    """The WMR outputs (``WmrSwarmSystem.wmr_outputs``, one output per field, of the same name)
    over K rows: each ``(K, M, rows)``."""

    pose: np.ndarray  # (x, y, θ)
    v: np.ndarray  # the robot's true speed
    omega: np.ndarray  # its true turn rate
    ref: np.ndarray  # its member's position x_i
    error: np.ndarray  # ‖x_i − (x, y)‖ (DFL) or of the point ahead (IO), of the true pose
    wheels: np.ndarray  # (ω_R, ω_L): the servo states (actuated) or the references (174) (kinematic)
    U: np.ndarray  # the wheel voltages (0 for the kinematic plant)
    xi: np.ndarray  # the speed command (the compensator's guarded, clamped ξ; the point-ahead law's v)
    v_fb: np.ndarray  # the speed the controller feeds back
    at_limit: np.ndarray  # the seconds at the voltage limit so far
    guards: np.ndarray  # the guard's (178) activations so far

    @classmethod
    def read(cls, outputs: ca.Function, Z: np.ndarray, U: np.ndarray, T: np.ndarray, p) -> WmrColumns:
        """``outputs`` at the K rows ``Z``, ``U``, ``T``."""
        K = len(T)
        got = outputs.map(K)(z=Z.T, u=U.T, t=T.reshape(1, -1), p=p)
        return cls(**{name: np.asarray(got[name]).reshape(outputs.size1_out(name), K, -1).transpose(1, 2, 0)
                      for name in WMR_COLUMNS})


#: the names of the WMR outputs, in their order (``WmrSwarmSystem.wmr_outputs``)
WMR_COLUMNS = tuple(f.name for f in fields(WmrColumns))


def swarm_columns(outputs: ca.Function, Z: np.ndarray, T: np.ndarray, p) -> dict[str, np.ndarray]:
    """The swarm's outputs (``EnergeticSwarm.outputs``: x̄ (95), T (97), J (101), ρ and the targets,
    named as :class:`~workbench.results.SimulationResult`'s fields) at the K rows ``Z`` (the
    swarm's states, or the robots' as such) and ``T``, by name: ``centre``, ``centre_des`` (K, 2),
    the others (K,)."""
    got = outputs.map(len(T))(z=Z.T, t=T.reshape(1, -1), p=p)
    cols = {name: np.asarray(got[name]).T for name in outputs.name_out()}
    return {name: c if outputs.size1_out(name) > 1 else c.ravel() for name, c in cols.items()}


# ----------------------------------------------------------------------------- the results
@dataclass(frozen=True)
class WmrLayerResult:
    """The WMR layer of a run (rows as the swarm's).

    pose (K, M, 3), v, omega, error (K, M), ref (K, M, 2), wheels (K, M, 2) (reference wheel
    speeds (174) for the kinematic plant, the servo states for the actuated one), U (K, M, 2);
    xi (K, M) the speed command (the compensator's guarded, clamped ξ), v_fb (K, M) the speed fed
    back (the wheels' or the camera's; ξ for the unicycle), at_limit (K, M) the seconds so far at
    the voltage limit, guards (K, M) the guard's activations so far; ``guard_counts`` and
    ``at_limit_s`` their values at the run's end, per WMR."""

    t: np.ndarray
    pose: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    ref: np.ndarray
    error: np.ndarray
    wheels: np.ndarray
    U: np.ndarray
    singularity_resets: int
    actuated: bool
    t_start: float
    centre: np.ndarray | None = None  # (K, 2): x̄ (95) of the robots themselves
    T: np.ndarray | None = None  # (K,): T (97) of the robots (velocities v (cos θ, sin θ))
    J: np.ndarray | None = None  # (K,): J (101) of the robots
    step_t: np.ndarray | None = field(default=None, repr=False)  # (n_steps,)
    #: (n_steps,), (n_steps, 2): the robots' closest approach at every step (the step log's) and its pair
    step_min_distance: np.ndarray | None = field(default=None, repr=False)
    step_min_pair: np.ndarray | None = field(default=None, repr=False)
    xi: np.ndarray | None = field(default=None, repr=False)
    v_fb: np.ndarray | None = field(default=None, repr=False)
    at_limit: np.ndarray | None = field(default=None, repr=False)
    guards: np.ndarray | None = field(default=None, repr=False)
    guard_counts: tuple[int, ...] = ()
    at_limit_s: tuple[float, ...] = ()
    t_final: float = float("nan")
    v_max: float = math.inf  # the anti-windup bound (inf: none)
    voltage_limit: float = math.inf
    starts_on_reference: tuple[bool, ...] = ()  # per WMR: at its member's position with its velocity at t = 0

    def window(self, name: str) -> tuple[float, float]:
        """``(t_from, t_to)`` of a named window: ``"whole_run"`` [0, t_final] or ``"steady"``
        [t_start, t_final] (the scenario's steady_state_fraction · t_final)."""
        if name not in ("whole_run", "steady"):
            raise ValueError(f"unknown window {name!r}")
        end = float(self.t[-1]) if len(self.t) else float("nan")
        return (0.0 if name == "whole_run" else float(self.t_start), end)

    def tracking(self) -> dict:
        """Each WMR's RMS and max tracking error over both windows (:meth:`window`), named."""
        out = {}
        for name in ("whole_run", "steady"):
            t0, t1 = self.window(name)
            out[name] = {"t_from": t0, "t_to": t1, **self.errors(t0)}
        return out

    def closest_approach(self) -> list[tuple[float, int, float]]:
        """Each robot's own closest approach to any other robot: ``(distance, other (1-based), t)``,
        the least over the stored rows and the step log's every-step minima of the pairs it is in."""
        K, M = self.pose.shape[0], self.pose.shape[1]
        best = [(math.inf, 0, float("nan")) for _ in range(M)]
        if M < 2 or not K:
            return best
        x = self.pose[..., :2]
        D = np.linalg.norm(x[:, :, None, :] - x[:, None, :, :], axis=-1)
        D[:, np.arange(M), np.arange(M)] = np.inf
        D = np.where(np.isfinite(D), D, np.inf)
        for i in range(M):
            k, j = np.unravel_index(int(np.argmin(D[:, i, :])), (K, M))
            best[i] = (float(D[k, i, j]), int(j) + 1, float(self.t[k]))
        if self.step_min_distance is not None:
            d = np.asarray(self.step_min_distance, float)
            pair = np.asarray(self.step_min_pair, float).reshape(-1, 2)
            for i in range(M):
                mine = np.isfinite(d) & ((pair[:, 0] == i) | (pair[:, 1] == i))
                if mine.any():
                    k = int(np.flatnonzero(mine)[np.argmin(d[mine])])
                    if d[k] < best[i][0]:
                        other = int(pair[k, 1] if pair[k, 0] == i else pair[k, 0])
                        best[i] = (float(d[k]), other + 1, float(self.step_t[k]))
        return best

    def diagnostics(self) -> list:
        """Per robot (issue 23): whether it starts on its reference, the share of the run at the
        voltage limit (None for the kinematic plant), the guard's (178) activations, the largest
        |ξ − v| between the speed command and the robot's true speed, the RMS tracking error over
        the whole run and over the steady window, and its own closest approach."""
        M = self.error.shape[1]
        track = self.tracking()
        closest = self.closest_approach()
        gap = np.abs(self.xi - self.v) if self.xi is not None else np.full_like(self.v, np.nan)
        span = self.t_final if math.isfinite(self.t_final) and self.t_final > 0 else float("nan")
        out = []
        for i in range(M):
            # (the RK4 sum of the indicator can pass the run's length by round-off: capped at 1)
            share = min(1.0, float(self.at_limit_s[i]) / span) if self.actuated and self.at_limit_s else None
            g = gap[:, i]
            out.append({
                "wmr": i + 1,
                "starts_on_reference": bool(self.starts_on_reference[i]) if self.starts_on_reference else None,
                "voltage_limit_share": share,
                "guard_activations": int(self.guard_counts[i]) if self.guard_counts else None,
                "max_xi_speed_gap": float(np.nanmax(g)) if np.isfinite(g).any() else None,
                "rms_error_whole_run": track["whole_run"]["rms_error"][i],
                "rms_error_steady": track["steady"]["rms_error"][i],
                "max_error_whole_run": track["whole_run"]["max_error"][i],
                "closest_approach": closest[i][0] if math.isfinite(closest[i][0]) else None,
                "closest_to": closest[i][1] or None,
                "t_closest": closest[i][2],
            })
        return out

    def safety(self, threshold: float | None = None):
        """The robots' own closest approach (true positions, every step) and the pairs below
        ``threshold`` (:func:`workbench.diagnostics.full_rate_safety`)."""
        from workbench.diagnostics import full_rate_safety, safety_report

        if not len(self.t) or self.pose.shape[1] < 2:
            return None
        x = self.pose[..., :2]
        if self.step_min_distance is not None and np.isfinite(self.step_min_distance).any():
            return full_rate_safety(self.step_t, self.step_min_distance, self.step_min_pair, self.t, x, threshold)
        return safety_report(self.t, x, threshold)

    def errors(self, t_from: float | None = None) -> dict:
        """RMS and max tracking error of each WMR over t ≥ ``t_from`` (default t_start, the
        steady window: 5 s in the thesis runs; 0 for the whole run)."""
        wdw = self.t >= (self.t_start if t_from is None else t_from) - 1e-12
        e = self.error[wdw]
        return {"rms_error": [float(np.sqrt(np.mean(e[:, i] ** 2))) for i in range(e.shape[1])],
                "max_error": [float(np.max(e[:, i])) for i in range(e.shape[1])]}

    def macroscopic_errors(self, centre_des, T_des, J_des) -> dict:
        """The swarm objectives met by the robots (not by the high-level model): RMS relative
        errors of T and J and the RMS centre error over t ≥ t_start."""
        w = self.t >= self.t_start - 1e-12
        rms = lambda a: float(np.sqrt(np.mean(np.square(a)))) if a.size else float("nan")  # noqa: E731
        return {"T_rms_rel_error": rms(self.T[w] - T_des[w]) / rms(T_des[w]),
                "J_rms_rel_error": rms(self.J[w] - J_des[w]) / rms(J_des[w]),
                "centre_rms_error": rms(np.linalg.norm(self.centre[w] - centre_des[w], axis=1))}

    def __repr__(self) -> str:
        K, M = self.error.shape if np.ndim(self.error) == 2 else (len(self.t), 0)
        err = self.errors() if K and M else {"rms_error": [], "max_error": []}
        rms = ", ".join(format_number(e, ".3g") for e in err["rms_error"][:8]) + (" ..." if M > 8 else "")
        return text_summary(f"WmrLayerResult: {M} {'actuated' if self.actuated else 'kinematic'} WMR(s), {K} rows",
                            [f"tracking RMS error (t ≥ {self.t_start:g} s): {rms or '-'} m; singularity resets "
                             f"{self.singularity_resets}", f"arrays: pose {np.shape(self.pose)}, U {np.shape(self.U)}"])

    def frame(self):
        """``wmr.csv`` in long format."""
        import pandas as pd

        K, M = self.error.shape
        data = {"t": np.repeat(self.t, M), "agent": np.tile(np.arange(1, M + 1), K),
                "x": self.pose[:, :, 0].ravel(), "y": self.pose[:, :, 1].ravel(), "theta": self.pose[:, :, 2].ravel(),
                "v": self.v.ravel(), "omega": self.omega.ravel(), "x_ref": self.ref[:, :, 0].ravel(),
                "y_ref": self.ref[:, :, 1].ravel(), "error": self.error.ravel()}
        if self.actuated:
            data.update(omega_R=self.wheels[:, :, 0].ravel(), omega_L=self.wheels[:, :, 1].ravel(),
                        U_R=self.U[:, :, 0].ravel(), U_L=self.U[:, :, 1].ravel())
        if self.xi is not None:  # the per-robot diagnostics, row by row (cumulative where they count)
            data.update(xi=self.xi.ravel(), v_feedback=self.v_fb.ravel(), guard_activations=self.guards.ravel())
            if self.actuated:
                data.update(time_at_voltage_limit=self.at_limit.ravel())
        return pd.DataFrame(data)


@dataclass(frozen=True)
class WmrSwarmResult:
    """One run of the two-layer system: the swarm's result (Chapter 3's files) and the WMRs'."""

    scenario: WmrSwarmScenario
    swarm: SimulationResult
    wmr: WmrLayerResult
    u_ext_max: float
    gains: PDGains

    @property
    def completed(self) -> bool:
        return self.swarm.completed

    @property
    def status(self) -> RunStatus:
        return self.swarm.status

    @property
    def message(self) -> str:
        return self.swarm.message

    @property
    def wall_time_s(self) -> float:
        return self.swarm.wall_time_s

    def _headline(self) -> list:
        sc = self.scenario
        rows = [("scenario", sc.name), ("status", self.status.value),
                ("robots", f"{sc.M} WMR(s), {sc.wmr.plant.value} plant, low level {sc.lowlevel.controller.value}")]
        if self.completed and len(self.wmr.t):
            rms = self.wmr.errors()["rms_error"]
            rows.append((f"tracking RMS error (t ≥ {self.wmr.t_start:g} s)",
                         f"max {format_number(max(rms), '.3g')} m over {len(rms)} WMR(s)" if rms else "-"))
            ss = self.swarm.steady_state()
            rows.append(("swarm model T / J rms rel. error", f"{format_number(ss['T_rms_rel_error'], '.3g')} / "
                                                            f"{format_number(ss['J_rms_rel_error'], '.3g')}"))
        rows += [("max |u_ext|", format_number(self.u_ext_max)), ("singularity resets", self.wmr.singularity_resets),
                 ("wall time", f"{self.wall_time_s:.3g} s")]
        return rows

    def __repr__(self) -> str:
        rows = self._headline()
        return text_summary(f"WmrSwarmResult {rows[0][1]!r}: {rows[1][1]} ({rows[2][1]})",
                            [f"{k}: {v}" for k, v in rows[3:]] + ["swarm: the swarm model's SimulationResult; wmr: the "
                                                                   "robots' (pose, U, errors); summary(), write()"])

    def _repr_html_(self) -> str:
        return html_table(self._headline(), caption="WmrSwarmResult")

    def robots_safety(self):
        """The robots' closest approach at :func:`robot_safety_threshold`."""
        return self.wmr.safety(robot_safety_threshold(self.scenario))

    def warnings(self) -> list:
        """The swarm model's warnings (:meth:`workbench.results.SimulationResult.warnings`: INCOMPLETE,
        BEST_EFFORT, the members' NEAR_COLLISION, its REGULATION_MISSED / TRACKING_MISSED), then the
        robots': NEAR_COLLISION under :func:`robot_safety_threshold`, their own T, J and centre
        against the same limits, TRACKING_MISSED for each robot whose RMS tracking error over the
        steady window exceeds :data:`workbench.diagnostics.TRACKING_LIMIT`, ACTUATOR_SATURATED when
        a robot spent more than :data:`SATURATION_SHARE_LIMIT` of the run at its voltage limit, and
        SINGULARITY_GUARD when the guard (178) fired."""
        from workbench.diagnostics import TRACKING_LIMIT, regulation_warnings
        from workbench.run_warnings import RunWarning, WarningCode

        out = self.swarm.warnings(self.scenario.swarm, who="the swarm model")
        rep = self.robots_safety()
        w = rep.warning("robots") if rep is not None else None
        if w is not None:
            out.append(w)
        if self.completed:
            sw = self.swarm
            out.extend(regulation_warnings(self.wmr.macroscopic_errors(sw.centre_des, sw.T_des, sw.J_des),
                                           "the robots"))
            rms = self.wmr.errors()["rms_error"]
            off = [(i + 1, e) for i, e in enumerate(rms) if not (np.isfinite(e) and e <= TRACKING_LIMIT)]
            if off:
                listed = ", ".join(f"WMR {i} {e:.3g}" for i, e in off)
                out.append(RunWarning(WarningCode.TRACKING_MISSED,
                                      f"robots off their members' paths in the steady window (RMS error {listed}; "
                                      f"limit {TRACKING_LIMIT:g} m)"))
        out.extend(self.robot_warnings())
        return out

    def robot_warnings(self) -> list:
        """ACTUATOR_SATURATED (a robot more than :data:`SATURATION_SHARE_LIMIT` of the run at its
        voltage limit, the share of each) and SINGULARITY_GUARD (the guard (178) fired: how often,
        per robot)."""
        from workbench.run_warnings import RunWarning, WarningCode

        w, out = self.wmr, []
        if w.actuated and w.at_limit_s and math.isfinite(w.t_final) and w.t_final > 0:
            shares = [min(1.0, a / w.t_final) for a in w.at_limit_s]
            over = [(i + 1, sh) for i, sh in enumerate(shares) if not sh <= SATURATION_SHARE_LIMIT]
            if over:
                listed = ", ".join(f"WMR {i} {100 * sh:.3g} %" for i, sh in over)
                out.append(RunWarning(WarningCode.ACTUATOR_SATURATED,
                                      f"robots at their voltage limit ±{w.voltage_limit:g} V for more than "
                                      f"{100 * SATURATION_SHARE_LIMIT:g} % of the run ({listed} of the time): the "
                                      f"servos cannot deliver the speeds the swarm asks (at most {w.v_max:.3g} m/s)"))
        fired = [(i + 1, c) for i, c in enumerate(w.guard_counts) if c != 0]
        if fired:
            total = sum(c for _, c in fired)
            listed = ", ".join(f"WMR {i} {c}" for i, c in fired)
            out.append(RunWarning(WarningCode.SINGULARITY_GUARD,
                                  f"the singularity guard (178) reset the compensator's ξ to ±{self.scenario.lowlevel.xi_min:g} "
                                  f"{total} time(s) ({listed}): the low-level law passed through ξ ≈ 0"))
        return out

    def summary(self, provenance: dict | None = None) -> dict:
        """``summary.json``: the swarm model's (Chapter 3's, with its scenario: safety at the members'
        threshold and the provenance), ``wmr`` (tracking errors, the robots' own T, J, centre, and
        ``safety``: the robots' own closest approach at every step), ``warnings`` (:meth:`warnings`)
        and the ``provenance`` given (:func:`workbench.provenance.source_provenance`)."""
        from workbench.run_warnings import warnings_document

        sc = self.scenario
        s = self.swarm.summary(sc.swarm)
        s["scenario_source"] = s.get("scenario_source") or sc.name
        s.update(provenance or {})
        wmr = self.wmr.errors() if self.completed else {"rms_error": None, "max_error": None}
        wmr["error_window"] = f"steady: t >= {self.wmr.t_start:g} s"
        if self.completed:
            sw = self.swarm
            wmr["robots"] = self.wmr.macroscopic_errors(sw.centre_des, sw.T_des, sw.J_des)
            wmr["tracking"] = self.wmr.tracking()
            wmr["diagnostics"] = self.wmr.diagnostics()
        rep = self.robots_safety()
        wmr["safety"] = None if rep is None else rep.to_dict()
        wmr.update(singularity_resets=self.wmr.singularity_resets, t_start=self.wmr.t_start,
                   plant=sc.wmr.plant.value, low_level=sc.lowlevel.controller.value,
                   T_swarm=sc.sync.T_swarm if sc.sync.enabled else None,
                   camera={"rate": sc.camera.rate, "noise": sc.camera.noise, "noise_heading": sc.camera.noise_heading,
                           "seed": sc.camera.seed, "predict": sc.camera.predict} if sc.camera.enabled else None,
                   gains={"kp": list(self.gains.kp), "kd": list(self.gains.kd),
                          "poles": [[float(np.real(p)), float(np.imag(p))] for p in self.gains.poles[0]],
                          "method": sc.lowlevel.design.method.value},
                   geometry={"R_R": sc.wmr.R_R, "R_L": sc.wmr.R_L, "L": sc.wmr.L},
                   servo=sc.wmr.servo_source if sc.wmr.plant is Plant.ACTUATED else None,
                   initial_speed=sc.wmr.initial_speed.value,
                   disturbance=[[e.text for e in sc.wmr.disturbance_of(i)] for i in range(sc.M)],
                   actuator=self._actuator() if sc.wmr.plant is Plant.ACTUATED else None)
        s["u_ext_max"] = self.u_ext_max
        s["wmr"] = wmr
        s["warnings"] = warnings_document(self.warnings())
        return s

    def _actuator(self) -> dict:
        """The actuated plant's limits and how close the run came to them."""
        w = self.wmr
        U = np.abs(np.asarray(w.U, float))
        return {"voltage_limit": w.voltage_limit if math.isfinite(w.voltage_limit) else None,  # null: none
                "U_max_used": float(np.nanmax(U)) if U.size else None,
                "anti_windup_v_max": w.v_max if math.isfinite(w.v_max) else None,
                "anti_windup": "xi held in [-v_max, v_max], v_max = min_w R_w (a1_w U_lim - a3_w) / a2_w ((157) at "
                               "steady state)" if math.isfinite(w.v_max) else None,
                "saturation_share_limit": SATURATION_SHARE_LIMIT}

    def write(self, folder, provenance: dict | None = None) -> None:
        from workbench.io import atomic_write_csv, atomic_write_json

        folder = Path(folder)
        self.swarm.write(folder)
        atomic_write_csv(folder / "wmr.csv", self.wmr.frame())
        atomic_write_json(folder / "summary.json", self.summary(provenance))


def robot_safety_threshold(sc: WmrSwarmScenario) -> float:
    """The distance between two robots' centres under which they count as a near collision: the
    axle length L (``wmr.axle_length``; 0.12 m in the thesis runs, ERRATA 9).  A robot's body is
    at least as wide as its axle, so two centres closer than L mean bodies at most L/2 in radius
    touching -- a lower estimate of a collision.  (The members' threshold is the swarm's
    ``[safety] threshold``, half the balance distance by default: 0.5 m in thesis-5.2/5.4.)"""
    return float(sc.wmr.L)

