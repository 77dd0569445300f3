"""Simulation of the servo (157) and WMR (156) models on a sample grid, built with CasADi.

Inputs are zero-order held: ``u[k]`` acts on ``[t[k], t[k+1])`` (ERRATA conventions).  Each hold
interval is integrated by ``n_sub`` classical RK4 substeps of equal length, so arbitrary (even
irregular) sample times are handled exactly.  Every experiment starts from rest; the simulated
state is *relative* (angle 0, pose at the origin) and the measured initial angle or pose enters
through the output map as a nuisance parameter ``q``:

* servo, angle:  ``y = q0 + phi``;  servo, omega: ``y = omega`` (no nuisance);
* WMR: ``[x, y] = [q0, q1] + Rot(q2) [X, Y]``, ``theta = q2 + Theta`` -- exact, because the wheel
  dynamics (157) do not depend on the pose and (154) is invariant under rigid motions.

Functions are cached by (model, output, length, substeps), so they are built once per fit (and
shared between fits of equal-length experiments); numerical data are always inputs.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca

from workbench.identification.options import Model
from workbench.models import servo as servo_model
from workbench.models import wmr as wmr_model


@dataclass(frozen=True)
class ModelSpec:
    """Sizes and names of one model."""

    name: Model
    param_names: tuple
    state_names: tuple
    input_names: tuple
    n_geometry: int

    @property
    def np(self) -> int:
        return len(self.param_names)

    @property
    def nx(self) -> int:
        return len(self.state_names)

    @property
    def nu(self) -> int:
        return len(self.input_names)


SPECS = {
    Model.SERVO: ModelSpec(Model.SERVO, servo_model.PARAMETERS, ("phi", "omega"), servo_model.INPUTS, 0),
    Model.WMR: ModelSpec(Model.WMR, wmr_model.PARAMETERS, ("X", "Y", "Theta", "omega_R", "omega_L"), wmr_model.INPUTS,
                         3),
}

NUISANCE = {(Model.SERVO, "angle"): ("angle0",), (Model.SERVO, "omega"): (),
            (Model.WMR, "pose"): ("x0", "y0", "theta0")}


def nuisance_names(model: Model, output: str) -> tuple:
    return NUISANCE[(model, output)]


def _ode(model: Model, smooth: bool = True):
    spec = SPECS[model]
    x = ca.SX.sym("x", spec.nx)
    u = ca.SX.sym("u", spec.nu)
    p = ca.SX.sym("p", spec.np)
    g = ca.SX.sym("g", spec.n_geometry)
    eps = ca.SX.sym("eps")
    if model == Model.SERVO:
        xdot = servo_model.servo_ode(smooth)(x, u, p, eps)
    else:
        xdot = wmr_model.wmr_ode(smooth)(x, u, p, g, eps)
    return x, u, p, g, eps, xdot


@functools.lru_cache(maxsize=64)
def step_function(model: Model, n_sub: int, smooth: bool = True) -> ca.Function:
    """One hold interval: ``step(x, u, dt, p, g, eps) -> x_next`` by ``n_sub`` RK4 substeps."""
    x, u, p, g, eps, xdot = _ode(model, smooth)
    f = ca.Function("f", [x, u, p, g, eps], [xdot])
    dt = ca.SX.sym("dt")
    h = dt / n_sub
    xx = x
    for _ in range(n_sub):
        k1 = f(xx, u, p, g, eps)
        k2 = f(xx + h / 2 * k1, u, p, g, eps)
        k3 = f(xx + h / 2 * k2, u, p, g, eps)
        k4 = f(xx + h * k3, u, p, g, eps)
        xx = xx + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("step", [x, u, dt, p, g, eps], [xx], ["x", "u", "dt", "p", "g", "eps"], ["x_next"])


def output_map(model: Model, output: str, X, q):
    """Measured outputs (ny, N) from relative states ``X`` (nx, N) and nuisances ``q``."""
    if model == Model.SERVO:
        return X[0, :] + q[0] if output == "angle" else X[1, :]
    c, s = ca.cos(q[2]), ca.sin(q[2])
    return ca.vertcat(q[0] + c * X[0, :] - s * X[1, :], q[1] + s * X[0, :] + c * X[1, :], q[2] + X[2, :])


def relative_states(model: Model, output: str, Y, q):
    """Inverse of :func:`output_map` for the measured states (numpy), used to initialise nodes."""
    import numpy as np

    Y = np.asarray(Y, float)
    if model == Model.SERVO:
        return {0: Y[0] - q[0]} if output == "angle" else {1: Y[0]}
    c, s = np.cos(q[2]), np.sin(q[2])
    dx, dy = Y[0] - q[0], Y[1] - q[1]
    return {0: c * dx + s * dy, 1: -s * dx + c * dy, 2: Y[2] - q[2]}


def _symbols(model: Model, output: str, n: int):
    spec = SPECS[model]
    p = ca.MX.sym("p", spec.np)
    q = ca.MX.sym("q", len(nuisance_names(model, output)))
    g = ca.MX.sym("g", spec.n_geometry)
    eps = ca.MX.sym("eps")
    U = ca.MX.sym("U", spec.nu, n)
    dt = ca.MX.sym("dt", 1, n)
    return spec, p, q, g, eps, U, dt


@functools.lru_cache(maxsize=256)
def trajectory_function(model: Model, output: str, n: int, n_sub: int, jacobian: bool = True,
                        smooth: bool = True) -> ca.Function:
    """Single-shooting simulation of one experiment of ``n`` samples from rest.

    Returns ``F(p, q, g, eps, U, dt) -> (Y[ny, n], dY)`` where ``dY`` is the exact Jacobian of
    ``vec(Y)`` (column-major: sample by sample) with respect to ``[p; q]`` (omitted when
    ``jacobian=False``).
    """
    spec, p, q, g, eps, U, dt = _symbols(model, output, n)
    acc = step_function(model, n_sub, smooth).mapaccum("acc", n - 1)
    X = ca.horzcat(ca.DM.zeros(spec.nx), acc(ca.DM.zeros(spec.nx), U[:, : n - 1], dt[:, : n - 1], p, g, eps))
    Y = output_map(model, output, X, q)
    outs = [Y]
    if jacobian:
        outs.append(ca.jacobian(ca.vec(Y), ca.vertcat(p, q)))
    return ca.Function("traj", [p, q, g, eps, U, dt], outs)


@functools.lru_cache(maxsize=256)
def segment_function(model: Model, n: int, n_sub: int) -> ca.Function:
    """Multiple-shooting segment of ``n`` samples: ``S(x0, p, g, eps, U, dt) -> (X[nx, n], x_end)``.

    ``X`` holds the states at the segment's samples (the first is ``x0``); ``x_end`` is the state
    one hold interval after the last sample, i.e. the next node's value under continuity.
    """
    spec = SPECS[model]
    x0 = ca.MX.sym("x0", spec.nx)
    _, p, _, g, eps, U, dt = _symbols(model, "pose" if model == Model.WMR else "angle", n)
    acc = step_function(model, n_sub).mapaccum("acc", n)
    Xn = acc(x0, U, dt, p, g, eps)
    X = ca.horzcat(x0, Xn[:, : n - 1])
    return ca.Function("segment", [x0, p, g, eps, U, dt], [X, Xn[:, n - 1]])


@functools.lru_cache(maxsize=64)
def _sensitivity_step(model: Model, n_sub: int, with_x0: bool) -> ca.Function:
    """One RK4 hold interval of the state and its sensitivities, in one SX function:
    ``xs = [x; vec(S)]`` with ``S = dx/d[x0; p]`` (``with_x0``) or ``dx/dp``, and
    ``S+ = A S + [0, B]`` (or ``A S + B``), ``A, B`` the exact Jacobians of the step."""
    spec = SPECS[model]
    nx, np_ = spec.nx, spec.np
    nd = (nx if with_x0 else 0) + np_
    step = step_function(model, n_sub)
    xs = ca.SX.sym("xs", nx * (1 + nd))
    u = ca.SX.sym("u", spec.nu)
    dt = ca.SX.sym("dt")
    p = ca.SX.sym("p", np_)
    g = ca.SX.sym("g", spec.n_geometry)
    eps = ca.SX.sym("eps")
    x = xs[:nx]
    S = ca.reshape(xs[nx:], nx, nd)
    xn = step(x, u, dt, p, g, eps)
    B = ca.jacobian(xn, p)
    Sn = ca.jacobian(xn, x) @ S + (ca.horzcat(ca.SX.zeros(nx, nx), B) if with_x0 else B)
    return ca.Function("sens", [xs, u, dt, p, g, eps], [ca.vertcat(xn, ca.vec(Sn))])


def _sensitivity_output(model: Model, output: str, nd: int, n: int, transposed: bool) -> ca.Function:
    """Outputs and their Jacobians w.r.t. ``[d; q]`` (``d`` the ``nd`` sensitivity directions)
    from ``[x; vec(S)]``, mapped over ``n`` samples: ``(ny, n)`` and ``(ny, n*(nd+nq))`` blocks
    (``transposed``: ``(nd+nq, n*ny)``, i.e. one column per row of ``vec(Y)``)."""
    nx = SPECS[model].nx
    nq = len(nuisance_names(model, output))
    xo = ca.SX.sym("xo", nx * (1 + nd))
    qo = ca.SX.sym("q", nq)
    X = xo[:nx]
    S = ca.reshape(xo[nx:], nx, nd)
    y = output_map(model, output, X, qo)
    dy = ca.horzcat(ca.jacobian(y, X) @ S, ca.jacobian(y, qo)) if nq else ca.jacobian(y, X) @ S
    return ca.Function("out", [xo, qo], [y, dy.T if transposed else dy]).map(n)


@functools.lru_cache(maxsize=256)
def sensitivity_function(model: Model, output: str, n: int, n_sub: int) -> ca.Function:
    """Like :func:`trajectory_function` with ``jacobian=True``, but the sensitivities are
    propagated with the state inside one SX step (:func:`_sensitivity_step`) instead of by forward
    AD of the MX graph -- several times faster.

    Returns ``G(p, q, g, eps, U, dt) -> (Y[ny, n], H[ny, n*(np+nq)])`` where block ``k`` of ``H``
    (columns ``k*(np+nq)`` to ``(k+1)*(np+nq)``) is ``dY[:, k]/d[p; q]``; :func:`jacobian_rows`
    turns ``H`` into the row order of :func:`trajectory_function`'s Jacobian.
    """
    spec = SPECS[model]
    nx, np_ = spec.nx, spec.np
    nq = len(nuisance_names(model, output))
    out = _sensitivity_output(model, output, np_, n, transposed=False)
    Pm, Qm, Gm, Em = ca.MX.sym("p", np_), ca.MX.sym("q", nq), ca.MX.sym("g", spec.n_geometry), ca.MX.sym("eps")
    Um, Dm = ca.MX.sym("U", spec.nu, n), ca.MX.sym("dt", 1, n)
    acc = _sensitivity_step(model, n_sub, False).mapaccum("acc", n - 1)
    X = ca.horzcat(ca.DM.zeros(nx * (1 + np_)), acc(ca.DM.zeros(nx * (1 + np_)), Um[:, : n - 1], Dm[:, : n - 1],
                                                  Pm, Gm, Em))
    Y, H = out(X, ca.repmat(Qm, 1, n) if nq else ca.MX(0, n))
    return ca.Function("traj_sens", [Pm, Qm, Gm, Em, Um, Dm], [Y, H])


@functools.lru_cache(maxsize=256)
def segment_sensitivity_function(model: Model, output: str, n: int, n_sub: int) -> ca.Function:
    """A multiple-shooting segment of ``n`` samples with exact Jacobians, by the sensitivity
    step of :func:`sensitivity_function` started from ``S = [I, 0]``.

    ``G(x0, p, q, g, eps, U, dt) -> (Y[ny, n], DT, x_end, dx_end)``: ``DT`` (nx+np+nq, n*ny) has
    one column per row of ``vec(Y)`` (sample by sample), the gradient of that output w.r.t.
    ``[x0; p; q]``; ``x_end`` is the state one hold interval after the last sample (the next
    node's value under continuity) and ``dx_end`` (nx, nx+np) its Jacobian w.r.t. ``[x0; p]``.
    """
    spec = SPECS[model]
    nx, np_ = spec.nx, spec.np
    nd = nx + np_
    nq = len(nuisance_names(model, output))
    out = _sensitivity_output(model, output, nd, n, transposed=True)
    X0, Pm, Qm = ca.MX.sym("x0", nx), ca.MX.sym("p", np_), ca.MX.sym("q", nq)
    Gm, Em = ca.MX.sym("g", spec.n_geometry), ca.MX.sym("eps")
    Um, Dm = ca.MX.sym("U", spec.nu, n), ca.MX.sym("dt", 1, n)
    start = ca.vertcat(X0, ca.vec(ca.DM.eye(nx)), ca.DM.zeros(nx * np_))
    Xn = _sensitivity_step(model, n_sub, True).mapaccum("acc", n)(start, Um, Dm, Pm, Gm, Em)
    Y, DT = out(ca.horzcat(start, Xn[:, : n - 1]), ca.repmat(Qm, 1, n) if nq else ca.MX(0, n))
    last = Xn[:, n - 1]
    return ca.Function("segment_sens", [X0, Pm, Qm, Gm, Em, Um, Dm],
                       [Y, DT, last[:nx], ca.reshape(last[nx:], nx, nd)])


def evaluate(F: ca.Function, *args) -> list:
    """Numerical outputs of ``F`` as numpy arrays, evaluated straight into numpy memory through
    CasADi's buffer interface: for long experiments the usual ``F(...)`` + ``DM.full()`` round
    trip (a Python list per output) costs more than the evaluation itself.  Falls back to that
    round trip for sparse inputs or outputs."""
    import numpy as np

    dense = all(F.sparsity_in(i).is_dense() for i in range(F.n_in())) and \
        all(F.sparsity_out(i).is_dense() for i in range(F.n_out()))
    if not dense:
        return [np.asarray(ca.DM(v).full()) for v in F.call(list(args))]
    buf, run = F.buffer()
    keep = []
    for i, a in enumerate(args):
        a = np.asfortranarray(np.asarray(a, dtype=float).reshape(F.size1_in(i), F.size2_in(i), order="F"))
        keep.append(a)
        buf.set_arg(i, memoryview(a.reshape(-1, order="F")))
    outs = []
    for i in range(F.n_out()):
        o = np.zeros((F.size1_out(i), F.size2_out(i)), order="F")
        buf.set_res(i, memoryview(o.reshape(-1, order="F")))
        outs.append(o)
    run()
    return outs


def jacobian_rows(H, ny: int, n: int):
    """``H`` of :func:`sensitivity_function` as the Jacobian of ``vec(Y)`` (sample-major rows)."""
    import numpy as np

    H = np.asarray(H)
    m = H.shape[1] // n
    return H.reshape(ny, n, m).transpose(1, 0, 2).reshape(n * ny, m)
