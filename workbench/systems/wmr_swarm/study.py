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

    @classmethod
    def measure(cls, sc: WmrSwarmScenario, T_swarm: float, compile: Compile | None = None) -> "TSwarmRow":
        """Set up and run ``sc`` with ``sync.T_swarm = T_swarm``: one job of :func:`t_swarm_study`
        (picklable by reference, run in a worker)."""
        import time

        started = time.perf_counter()
        loop = WmrSwarmLoop(sc.with_overrides({"sync.T_swarm": float(T_swarm)}), compile)
        setup = time.perf_counter() - started
        r = loop.run()
        s = r.summary()
        ss = s["steady_state"] or {}
        return cls(float(T_swarm), tuple(s["wmr"]["rms_error"] or ()), tuple(s["wmr"]["max_error"] or ()),
                   ss.get("T_rms_rel_error"), ss.get("J_rms_rel_error"), ss.get("centre_rms_error"),
                   r.u_ext_max, r.swarm.best_effort_steps, r.wmr.singularity_resets, s["status"],
                   r.wall_time_s, setup, s["wmr"].get("robots") or {})


def t_swarm_study(sc: WmrSwarmScenario, values, compile: Compile | None = None, progress=None, *,
                  workers: int | None = None, scheduler: str | None = None) -> list[TSwarmRow]:
    """Run ``sc`` once per re-synchronisation period T_swarm (Section 5.3; the thesis chose
    T_swarm = 1 by trial and error), each run a job on the sweep executor (``workers`` local
    processes, default all cores, or the Dask ``scheduler``: :func:`workbench.executors.sweep_executor`).
    Rows in the order of ``values``; ``progress(i, n)`` after each run."""
    from workbench.executors import Job, run_jobs, sweep_executor

    jobs = [Job(TSwarmRow.measure, (sc, float(T), compile), f"T_swarm={float(T)!r}") for T in values]
    with sweep_executor(workers, scheduler) as pool:
        return run_jobs(pool, jobs, progress)
