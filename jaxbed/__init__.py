"""jaxbed: differentiable particle-resolved solid–liquid simulation in JAX.

Three trees (docs/design.md §3): a static `Config`, traced `Params`, traced `State`; one pure
`step(state, params, config)`; rollouts as `lax.scan`; a host driver for scene files.
jaxbed never changes `jax.config` (x64 is the caller's choice).
"""

from importlib.metadata import PackageNotFoundError, version

from . import bed, calibration, contacts, metrics, plots, scenarios
from .build import Simulation, build
from .calibration import (
    FitParameter,
    ForwardMode,
    ReverseMode,
    Target,
    fit,
    make_target,
)
from .config import Config, ParticleConfig
from .contacts import ContactParams
from .diagnostics import InstabilityError
from .driver import RunReport, run_scene
from .fluid import BGK, TRT, FreeSlip, NoSlip, Periodic, Regularized
from .ibm import Markers, Peskin4, Roma3, TwoPoint
from .io import RunWriter, load_checkpoint, read_run, read_segments, save_checkpoint
from .lattice import D3Q19, D3Q27, VelocitySet
from .params import Params
from .particles import ParticleProperties, ParticleState
from .rollout import (
    CheckpointedChunks,
    CheckpointedStep,
    GradientPolicy,
    PlainScan,
    advance,
    rollout,
    run_steps,
)
from .scene import (
    Scenario,
    Scene,
    SceneError,
    builtin_scenes,
    load_scene,
    preview_scene,
    register_scenario,
)
from .state import State, initial_state
from .step import kinetic_energy, macroscopic, step
from .system import (
    add_contacts,
    add_particles,
    attach_particles,
    dry_simulation,
    dry_system,
    one_sphere,
)
from .units import LatticeUnits

try:
    __version__ = version("jaxbed")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0+unknown"

__all__ = [
    "BGK", "TRT", "CheckpointedChunks", "CheckpointedStep", "Config", "ContactParams", "FitParameter", "ForwardMode",
    "ReverseMode", "Target", "add_contacts", "bed", "calibration", "contacts", "dry_simulation", "fit", "make_target",
    "metrics", "plots", "preview_scene", "scenarios", "Markers", "ParticleConfig", "ParticleProperties", "ParticleState",
    "Peskin4", "Roma3", "TwoPoint", "add_particles", "attach_particles", "D3Q19", "D3Q27", "FreeSlip", "GradientPolicy",
    "InstabilityError", "LatticeUnits", "NoSlip", "Params", "Periodic", "PlainScan", "Regularized",
    "RunReport", "RunWriter", "Scene", "SceneError", "Simulation", "State", "VelocitySet",
    "advance", "build", "builtin_scenes", "initial_state", "kinetic_energy", "load_checkpoint",
    "load_scene", "macroscopic", "one_sphere", "dry_system", "register_scenario", "Scenario", "read_run", "read_segments", "rollout", "run_scene", "run_steps", "save_checkpoint",
    "step",
]
