"""The T_swarm study of Section 5.3: the scenario once per re-synchronisation period."""

from __future__ import annotations

from dataclasses import dataclass, field

from workbench.config.settings import Compile
from workbench.systems.wmr_swarm.loop import WmrSwarmLoop
from workbench.systems.wmr_swarm.settings import WmrSwarmScenario


@dataclass(frozen=True)
class TSwarmRow:
    """One T_swarm of the study of Section 5.3 (errors over t ≥ the steady-state start)."""

    T_swarm: float
    rms_error: tuple  # per WMR
    max_error: tuple
    T_rms_rel_error: float
    J_rms_rel_error: float
    centre_rms_error: float
    u_ext_max: float
    best_effort_steps: int
    singularity_resets: int
    status: str
    wall_time_s: float
    setup_s: float
    robots: dict = field(default_factory=dict)  # T, J and centre errors of the robots themselves

    def to_dict(self) -> dict:
        from dataclasses import asdict

        d = asdict(self)
        d["rms_error"], d["max_error"] = list(self.rms_error), list(self.max_error)
        return d


def t_swarm_study(sc: WmrSwarmScenario, values, compile: Compile | None = None, progress=None) -> list[TSwarmRow]:
    """Run ``sc`` once per re-synchronisation period T_swarm (Section 5.3; the thesis chose
    T_swarm = 1 by trial and error).  ``progress(i, n)`` after each run."""
    import time

    rows = []
    values = list(values)
    for j, T in enumerate(values):
        started = time.perf_counter()
        one = sc.with_overrides({"sync.T_swarm": float(T)})
        loop = WmrSwarmLoop(one, compile)
        setup = time.perf_counter() - started
        r = loop.run()
        s = r.summary()
        ss = s["steady_state"] or {}
        rows.append(TSwarmRow(float(T), tuple(s["wmr"]["rms_error"] or ()), tuple(s["wmr"]["max_error"] or ()),
                              ss.get("T_rms_rel_error"), ss.get("J_rms_rel_error"), ss.get("centre_rms_error"),
                              r.u_ext_max, r.swarm.best_effort_steps, r.wmr.singularity_resets, s["status"],
                              r.wall_time_s, setup, s["wmr"].get("robots") or {}))
        if progress is not None:
            progress(j + 1, len(values))
    return rows
