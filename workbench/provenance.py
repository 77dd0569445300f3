"""What made a run: the scenario's origin, the overrides, the allocation, the targets and the
package version (written into ``summary.json`` beside the results)."""

from __future__ import annotations

import math

from workbench import __version__


def _json_value(v):
    """JSON-safe copy: non-finite floats as strings (``"inf"``), tuples as lists."""
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, (list, tuple)):
        return [_json_value(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _json_value(x) for k, x in v.items()}
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    return str(v)


def _target(expr):
    value = expr.constant_value()
    return value if value is not None else expr.text


def source_provenance(source, overrides: dict) -> dict:
    """``scenario_source`` (built-in name or file path, as given), ``overrides`` and
    ``workbench_version`` of a run of any model kind (``workbench simulate``'s kinds: the WMR swarm,
    Chapter 2's models), the part of :func:`scenario_provenance` every kind shares."""
    return {"scenario_source": str(source) if source else None,
            "overrides": {str(k): _json_value(v) for k, v in dict(overrides or {}).items()},
            "workbench_version": __version__}


def scenario_provenance(scenario) -> dict:
    """``scenario_source`` (built-in name or file path), ``overrides``, ``allocation``, ``T_des``,
    ``J_des`` and ``workbench_version`` of a :class:`~workbench.config.scenario.Scenario`."""
    a = scenario.allocation
    return {
        "scenario_source": scenario.origin or None,
        "overrides": {k: _json_value(v) for k, v in scenario.overrides},
        "allocation": {"method": a.method.value, "u_max": _json_value(a.u_max),
                       "u_max_transient": _json_value(a.u_max_transient), "t_transient": a.t_transient,
                       "solver": a.solver.value,
                       **({"u_min_per_input": list(a.lower), "u_max_per_input": list(a.upper)} if a.shaped else {})},
        "T_des": _target(scenario.targets.temperature),
        "J_des": _target(scenario.targets.potential),
        "workbench_version": __version__,
    }
