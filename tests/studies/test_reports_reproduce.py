"""The committed Section 3.4 report's numbers reproduce on the engine (issue 7).

Each case of ``reports/section_3_4/steady_state.csv`` is rerun at its full horizon (20 s; pinv,
interpreted: well under a second each) and every number of its row must come back to 1e-8
relative (the CSV keeps 10 significant digits).

The CSV may have been written on another machine; 1e-8 is far above what rounding changes: the
run is regulated (T, J and the centre converge), and perturbing the initial state by 1e-15 or
1e-13 relative (the size of a different BLAS kernel's or ``-march`` target's rounding) moved
these six numbers by at most 1.5e-11 relative (the base case, measured 2026-12-18).
"""

import importlib.util
import math
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]
TABLE = ROOT / "reports" / "section_3_4" / "steady_state.csv"


def _study():
    spec = importlib.util.spec_from_file_location("section_3_4", ROOT / "studies" / "section_3_4.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("case", ["base", "T40", "J40"])
def test_section_3_4_numbers_reproduce(case):
    mod = _study()
    row = pd.read_csv(TABLE).set_index("case").loc[case]
    r = mod.run_case(case, float(row["T_des"]), float(row["J_des"]), None)
    ss = r.steady_state()
    w = r.t >= r.steady_state_start
    got = {"T_rms_rel_error": ss["T_rms_rel_error"], "J_rms_rel_error": ss["J_rms_rel_error"],
           "centre_rms_error": ss["centre_rms_error"], "rho_mean": float(r.rho[w].mean()),
           "rho_max": float(r.rho[w].max()), "u_inf_max": ss["u_inf_max"]}
    for key, value in got.items():
        assert math.isclose(value, float(row[key]), rel_tol=1e-8), (key, value, row[key])
