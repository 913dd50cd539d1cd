"""dynamo: differentiable robot dynamics from Lagrangians, in JAX.

Write a Lagrangian ``L(q, qd, params) -> scalar``; autodiff gives the inertia matrix, the
Coriolis matrix, the gravity vector, forward and inverse dynamics, energy and rollouts::

    import dynamo
    M = dynamo.mass_matrix(L, q, qd, params)         # (n, n)
    C = dynamo.coriolis_matrix(L, q, qd, params)     # (n, n), Ṁ − 2C skew-symmetric
    G = dynamo.gravity(L, q, params)                 # (n,)
    qdd = dynamo.forward_dynamics(L, q, qd, tau, params)

Public modules: ``dynamo.kinematics`` (so(3)/se(3), twists, DH, Jacobians),
``dynamo.systems`` (the registry of robots), ``dynamo.errors``.
"""

from dynamo import errors, kinematics, sharding, systems
from dynamo import tune  # noqa: F401  (gain tuning: dynamo.tune)
from dynamo import fast  # noqa: F401  (fast batched dynamics and rollouts: dynamo.fast)
from dynamo._core.engine import (
    bias,
    coriolis_matrix,
    energy,
    forward_dynamics,
    generalized_force,
    gravity,
    inverse_dynamics,
    mass_matrix,
    mass_matrix_dot,
    momentum,
    power,
)
from dynamo._core.rigid_body import parallel_axis, rigid_body_energies
from dynamo._core.constraints import constrained_forward_dynamics  # noqa: F401
from dynamo._simulate import SIMULATE_FORMS, Trajectory, energy_drift, explicit_rk_step, rk4_step, simulate
from dynamo.systems import System
from dynamo._ik import IKResult, make_ik_solver, solve_ik  # noqa: F401  (inverse kinematics)

__version__ = "0.1.0"

__all__ = [
    "bias",
    "coriolis_matrix",
    "energy",
    "energy_drift",
    "explicit_rk_step",
    "errors",
    "forward_dynamics",
    "generalized_force",
    "gravity",
    "inverse_dynamics",
    "kinematics",
    "sharding",
    "mass_matrix",
    "mass_matrix_dot",
    "momentum",
    "parallel_axis",
    "power",
    "rigid_body_energies",
    "rk4_step",
    "SIMULATE_FORMS",
    "simulate",
    "System",
    "systems",
    "Trajectory",
]
