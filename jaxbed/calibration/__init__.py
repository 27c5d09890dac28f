"""Gradient-based calibration of contact parameters against measured outcomes.

    parameters  FitParameter: names addressing Params (mu_bb, mu_ab, friction:A-B, ...), bounds, transforms
    targets     Target: one realization with its measured depth / angle / z_a(t); differentiable observables
    gradients   ForwardMode (jacfwd, plain scan) and ReverseMode (jacrev, checkpointed rollout)
    fitting     `fit`: Levenberg–Marquardt (default), Gauss–Newton or an optax optimiser; uncertainty, CSV log
    config      `jaxbed calibrate CONFIG.toml`
"""

from .fitting import (FitResult, LevenbergMarquardt, evaluate, evaluate_observables, evaluate_residuals,
                      finite_difference, fit, gauss_newton, read_log, theta_of)
from .gradients import AutoMode, ForwardMode, GradientMode, ReverseMode, make_mode
from .parameters import FitParameter, apply_parameter, current_value
from .twin import TWIN_CASE, dry_scene, twin_targets
from .targets import Target, make_target, residuals, simulated, target_from_scene, tilt_degrees

__all__ = [
    "AutoMode", "FitParameter", "FitResult", "ForwardMode", "GradientMode", "LevenbergMarquardt", "ReverseMode", "Target",
    "apply_parameter", "gauss_newton",
    "current_value", "evaluate", "evaluate_observables", "evaluate_residuals", "finite_difference", "fit", "make_mode", "make_target",
    "read_log", "residuals", "simulated", "target_from_scene", "theta_of", "tilt_degrees", "TWIN_CASE", "dry_scene", "twin_targets",
]
