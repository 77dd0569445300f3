"""The closed-loop step's dual solver (dual.step_allocators) is bit for bit what it was.

The engine's steps (workbench/simulation/engine.py ``_dual_branch``) and the batch kernel built
around them rely on these outputs; speed work on the shared iteration (docs/allocation.md) must
not move them.  The reference file holds (the full solver's outputs as at commit 90081f9; stage
A's and the run's re-recorded once, when the step's stage A got its glue in SX -- LOOPED, bit for
bit the UNROLLED stage A the lane kernels vectorise; it moved them by rounding, amplified where
stage A does not converge within its iterations, up to 7e-10, and in the chaotic 2 s run; the
run's re-recorded again when the full solver got its extra proximal passes, 2026-12-14: they
made steps 100-103 of thesis-3.4 at U = 15 feasible, whose best effort had stopped at residuals
of 1e-5 to 1.3e-4 -- x moved by 1.1e-5 and u by 1.2e-2 over the 2 s; the random instances'
outputs did not move; and again when it got its polish (active-set steps that finish stage B,
``dual.POLISH_STEPS``), 2026-12-14: three random instances' best efforts, whose residual was
already BVLS's to 1e-12, made one refinement step (iterations + 1, u moved by 6e-7 at most, the
least energy stage C finds on a degenerate face); the run moved by 2.3e-11 in x and 8.4e-9 in u):

- the three step Functions' outputs on random instances with an active box, cold and warm, at
  N = 12 (SX iteration) and N = 300 (MX iteration, above ``SX_BODY_MAX``), stage A alone and the
  full solver (best effort included: the smaller boxes are infeasible);
- x and u of ``thesis-3.4`` over 2 s at U = 15 (the dual solver inside the step; the box binds).

Regenerate (only for an intended change of the step's numerics) with
``python tests/allocation/test_step_allocators.py --write``.
"""

import sys
from pathlib import Path

import numpy as np

REFERENCE = Path(__file__).with_name("data") / "step_allocators.npz"


def outputs() -> dict:
    from workbench.allocation.dual import step_allocators, warm_size
    from workbench.config.scenario import load_scenario
    from workbench.simulation import ClosedLoop

    out = {}
    for M in (6, 150):
        N, k = 2 * M, 4
        rng = np.random.default_rng(M)
        short, full, _ = step_allocators(k, N, np.ones(N), 1e-8, 4, 20)
        for trial in range(6):
            B, nu = rng.normal(size=(k, N)), rng.normal(size=k) * 5
            hi = np.abs(np.linalg.pinv(B) @ nu).max() * (0.2 + 0.15 * trial)
            warm = np.zeros(warm_size(k)) if trial % 2 == 0 else rng.normal(size=warm_size(k)) * 0.1
            for name, f in (("short", short), ("full", full)):
                r = f(B, nu, np.zeros(N), -hi * np.ones(N), hi * np.ones(N), warm)
                out[f"M{M}_{trial}_{name}"] = np.concatenate([np.asarray(x, float).ravel() for x in r])
    run = ClosedLoop(load_scenario("thesis-3.4", {"simulation.t_final": 2.0, "allocation.method": "saturated",
                                                  "allocation.u_max": 15.0, "allocation.solver": "dual"})).run()
    out["thesis34_U15_x"], out["thesis34_U15_u"] = run.x, run.u
    return out


def test_step_allocators_are_bit_for_bit_unchanged():
    ref = np.load(REFERENCE)
    now = outputs()
    assert sorted(now) == sorted(ref.files)
    for key in ref.files:
        assert now[key].shape == ref[key].shape, key
        assert np.array_equal(now[key], ref[key]), (key, float(np.abs(now[key] - ref[key]).max()))


if __name__ == "__main__":
    if "--write" in sys.argv:
        REFERENCE.parent.mkdir(exist_ok=True)
        np.savez_compressed(REFERENCE, **outputs())
        print(f"wrote {REFERENCE}")
