"""Analytic initial fields shared by the fluid tests (lattice units, nodes at cell centres)."""

import numpy as np

from jaxbed.fluid import initial


def centres(n):
    return np.arange(n) + 0.5


def taylor_green(shape, amplitude):
    """2D Taylor–Green vortex fields (rho, u) and the wavenumber squared k_x² + k_y²."""
    rho, u = initial.taylor_green(shape, amplitude)
    return rho, u, (2 * np.pi / shape[0]) ** 2 + (2 * np.pi / shape[1]) ** 2


def fit_rate(t, y):
    """Least-squares slope of log(y) against t (a decay rate is minus this)."""
    return np.polyfit(np.asarray(t, float), np.log(np.asarray(y, float)), 1)[0]


def convergence_order(h, err):
    """Slope of log(err) against log(h)."""
    return np.polyfit(np.log(h), np.log(err), 1)[0]


def taylor_green_3d(n, amplitude):
    """3D Taylor–Green vortex on an n³ periodic box (Brachet et al. 1983): (rho, u)."""
    return initial.taylor_green_3d(n, amplitude)
