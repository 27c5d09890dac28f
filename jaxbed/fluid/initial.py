"""Initial flow fields (lattice units, nodes at cell centres x_i = i + 1/2).

Each returns (rho (nx, ny, nz), u (3, nx, ny, nz)) as numpy arrays, ready for `initial_state`.
"""

from __future__ import annotations

import numpy as np


def _centres(n):
    return np.arange(n) + 0.5


def rest(shape, velocity=(0.0, 0.0, 0.0)):
    """Uniform density 1 and uniform velocity."""
    u = np.broadcast_to(np.asarray(velocity, float)[:, None, None, None], (3, *shape)).copy()
    return np.ones(shape), u


def taylor_green(shape, amplitude, velocity=(0.0, 0.0, 0.0)):
    """2D Taylor–Green vortex in x–y, uniform in z, one period across the box (Taylor & Green 1937):

        u = U sin(k_x x) cos(k_y y),  v = −U (k_x/k_y) cos(k_x x) sin(k_y y),
        p = ρ₀U²/4 [cos 2k_x x + (k_x/k_y)² cos 2k_y y],  ρ = 1 + p/c_s².

    Kinetic energy decays as exp(−2ν(k_x² + k_y²) t).
    """
    nx, ny, nz = shape
    kx, ky = 2 * np.pi / nx, 2 * np.pi / ny
    x, y = np.meshgrid(_centres(nx), _centres(ny), indexing="ij")
    p = 0.25 * amplitude**2 * (np.cos(2 * kx * x) + (kx / ky) ** 2 * np.cos(2 * ky * y))
    rho, u = rest(shape, velocity)
    rho *= (1.0 + 3.0 * p)[..., None]
    u[0] += (amplitude * np.sin(kx * x) * np.cos(ky * y))[..., None]
    u[1] += (-amplitude * (kx / ky) * np.cos(kx * x) * np.sin(ky * y))[..., None]
    return rho, u


def shear_wave(shape, amplitude, velocity=(0.0, 0.0, 0.0)):
    """u_x = U sin(2π z/n_z) on top of a uniform background; decays as exp(−ν k² t)."""
    rho, u = rest(shape, velocity)
    u[0] += amplitude * np.sin(2 * np.pi * _centres(shape[2]) / shape[2])[None, None, :]
    return rho, u


def taylor_green_3d(n, amplitude):
    """3D Taylor–Green vortex on an n³ periodic box (Brachet et al. 1983, J. Fluid Mech. 130):

        u = U sin kx cos ky cos kz,  v = −U cos kx sin ky cos kz,  w = 0,
        p = ρ₀U²/16 (cos 2kx + cos 2ky)(cos 2kz + 2),  ρ = 1 + p/c_s²,  k = 2π/n.

    Not an exact solution: vortex stretching moves energy to small scales (the classic stability
    test); the kinetic energy never grows.
    """
    k = 2 * np.pi / n
    x, y, z = np.meshgrid(_centres(n), _centres(n), _centres(n), indexing="ij")
    u = np.stack([
        amplitude * np.sin(k * x) * np.cos(k * y) * np.cos(k * z),
        -amplitude * np.cos(k * x) * np.sin(k * y) * np.cos(k * z),
        np.zeros_like(x),
    ])
    p = amplitude**2 / 16 * (np.cos(2 * k * x) + np.cos(2 * k * y)) * (np.cos(2 * k * z) + 2)
    return 1.0 + 3.0 * p, u


INITIAL_FLOWS = {"rest": rest, "uniform": rest, "taylor_green": taylor_green, "shear_wave": shear_wave}
