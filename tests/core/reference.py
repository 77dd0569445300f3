"""Closed forms of the thesis, written independently of the library with numpy.

Each function cites the equation it implements.  x, v, u_in are (n, M) arrays, one column an agent.
"""

import numpy as np


def internal_inputs(x, A, B):
    """(91) with ERRATA 2 and (92)-(94): u_in_i = -Σ_j (x_i - x_j)(A/r - B/r²)."""
    n, M = x.shape
    u = np.zeros_like(x)
    for i in range(M):
        for j in range(M):
            if i != j:
                y = x[:, i] - x[:, j]
                r = np.linalg.norm(y)
                u[:, i] -= y * (A / r - B / r**2)
    return u


def centre(x, p):
    return x @ p["omega_bar"] / p["omega_bar"].sum()  # (95)


def temperature(v, p):
    """(97)-(99)."""
    M = v.shape[1]
    vbar = centre(v, p)
    Ek = 0.5 * np.sum(p["omega_tilde"] * np.sum(v**2, axis=0))
    Eb = 0.5 * p["omega_tilde"].sum() * vbar @ vbar
    return (Ek - Eb) / M


def potential(x, p):
    """(101)."""
    dev = x - centre(x, p)[:, None]
    return 0.5 * np.sum(p["alpha"] * np.sum(dev**2, axis=0))


def B_c(p, n):
    """(134)."""
    blocks = [p["h"][i] * p["omega_bar"][i] / p["m"][i] * np.eye(n) for i in range(len(p["m"]))]
    return np.hstack(blocks) / p["omega_bar"].sum()


def varpi(p):
    return p["omega_tilde"].sum() / p["omega_bar"].sum()  # (115)


def B_T(v, p):
    """(136)."""
    M = v.shape[1]
    vbar = centre(v, p)
    return np.concatenate([p["h"][i] / p["m"][i] * (p["omega_tilde"][i] * v[:, i] - varpi(p) * p["omega_bar"][i] * vbar)
                           for i in range(M)]) / M


def chi(x, p):
    dev = x - centre(x, p)[:, None]
    return dev @ p["alpha"] / p["omega_bar"].sum()  # (126)


def B_J(x, p):
    """(138)."""
    dev = x - centre(x, p)[:, None]
    c = chi(x, p)
    return np.concatenate([p["alpha"][i] * p["h"][i] / p["m"][i] * dev[:, i] - p["omega_bar"][i] / p["m"][i] * p["h"][i] * c
                           for i in range(x.shape[1])])


def zeta(v, u_in, p):
    """(105)."""
    w = p["omega_bar"] / p["m"]
    return ((u_in * (w * p["h"])).sum(axis=1) - (v * (w * p["b"])).sum(axis=1)) / p["omega_bar"].sum()


def sigma_psi(v, u_in, p):
    """σ + ψ of (116)."""
    vbar = centre(v, p)
    vp = varpi(p)
    sigma = np.sum(p["h"] * p["omega_tilde"] / p["m"] * np.sum(u_in * v, axis=0)) \
        - vp * vbar @ (u_in @ (p["h"] * p["omega_bar"] / p["m"]))
    psi = vbar @ (v @ (p["omega_bar"] / p["m"] * p["b"])) * vp - np.sum(p["omega_tilde"] / p["m"] * p["b"] * np.sum(v * v, axis=0))
    return sigma + psi


def xi_tilde(x, v, u_in, p):
    """ξ̃ of (125)."""
    dev = x - centre(x, p)[:, None]
    vdev = v - centre(v, p)[:, None]
    c = chi(x, p)
    total = np.sum(p["alpha"] * np.sum(vdev**2, axis=0))
    for i in range(x.shape[1]):
        total += (p["alpha"][i] * p["h"][i] / p["m"][i] * dev[:, i] - p["omega_bar"][i] / p["m"][i] * p["h"][i] * c) @ u_in[:, i]
        total -= (p["alpha"][i] * p["b"][i] / p["m"][i] * dev[:, i] - p["omega_bar"][i] / p["m"][i] * p["b"][i] * c) @ v[:, i]
    return total


def J_dot(x, v, p):
    """dJ/dt along ẋ = v (derivative of (101))."""
    dev = x - centre(x, p)[:, None]
    c = chi(x, p)
    return sum((p["alpha"][i] * dev[:, i] - p["omega_bar"][i] * c) @ v[:, i] for i in range(x.shape[1]))


def k_T(x, v, p, beta, eta):
    """(121)."""
    M = v.shape[1]
    vbar = centre(v, p)
    return (np.sum(beta * p["omega_tilde"] / p["m"] * np.linalg.norm(v, axis=0))
            + varpi(p) * np.linalg.norm(vbar) * np.sum(beta * p["omega_bar"] / p["m"])) / M + eta


def k_J(x, p, beta, eta):
    """(130)."""
    dist = np.linalg.norm(x - centre(x, p)[:, None], axis=0)
    spread = np.sum(p["alpha"] * dist) / p["omega_bar"].sum()
    return np.sum(beta * (p["alpha"] / p["m"] * dist + p["omega_bar"] / p["m"] * spread)) + eta


def k_c(p, beta, eta):
    """(111)."""
    return np.sum(p["omega_bar"] / p["m"] * beta) / p["omega_bar"].sum() + eta
