"""dynamo: differentiable robot dynamics from Lagrangians, in JAX.

Write a Lagrangian ``L(q, qd, params) -> scalar``; autodiff gives the inertia matrix, the
Coriolis matrix, the gravity vector, forward and inverse dynamics, energy and rollouts::

    import dynamo
    M = dynamo.mass_matrix(L, q, qd, params)         # (n, n)
    C = dynamo.coriolis_matrix(L, q, qd, params)     # (n, n), Ṁ − 2C skew-symmetric
    G = dynamo.gravity(L, q, params)                 # (n,)
    qdd = dynamo.forward_dynamics(L, q, qd, tau, params)

A robot's file: ``dynamo.systems.from_urdf("robot.urdf")`` (or ``from_mjcf``); back to MJCF
with ``dynamo.export_mjcf(system, "robot.xml", params=None)``.

The exact closed form of a rigid robot's M, C and G (SymPy, LaTeX, C99):
``dynamo.closed_form(system, symbolic=False)`` (``dynamo closed-form`` on the command line).

A user's robot: ``dynamo.System(L, q_names=("x", "theta"), params={...})``; its methods
(``mass_matrix``, ``bias``, ``gravity``, ``coriolis_matrix``, ``forward_dynamics``,
``inverse_dynamics``, ``energy``) take one state ``(n,)`` or a batch ``(..., n)`` and run
compiled programs (:func:`compiled`).

Public modules: ``dynamo.forms`` (the algorithms, as objects), ``dynamo.fast`` (batched
dynamics and rollouts in a chosen form and layout), ``dynamo.identify``, ``dynamo.tune``,
``dynamo.kinematics`` (so(3)/se(3), twists, DH, Jacobians), ``dynamo.systems`` (the registry
of robots), ``dynamo.sharding``, ``dynamo.errors``.
"""

from dynamo import errors, fast, forms, identify, kinematics, sharding, systems, tune
from dynamo._closed_form import ClosedForm, closed_form
from dynamo._compiled import CompiledDynamics, compiled
from dynamo._core.cached import (
    bias,
    coriolis_matrix,
    energy,
    forward_dynamics,
    gravity,
    inverse_dynamics,
    mass_matrix,
    mass_matrix_dot,
    momentum,
)
from dynamo._core.constraints import constrained_forward_dynamics
from dynamo._core.engine import generalized_force, power
from dynamo._core.rigid_body import parallel_axis, rigid_body_energies
from dynamo._ik import IKResult, make_ik_solver, solve_ik
from dynamo._mjcf import export_mjcf
from dynamo._simulate import SIMULATE_FORMS, Trajectory, energy_drift, explicit_rk_step, rk4_step, simulate
from dynamo.systems import System

__version__ = "0.2.0"

__all__ = [
    "bias",
    "ClosedForm",
    "closed_form",
    "CompiledDynamics",
    "compiled",
    "constrained_forward_dynamics",
    "coriolis_matrix",
    "energy",
    "energy_drift",
    "errors",
    "explicit_rk_step",
    "export_mjcf",
    "fast",
    "forms",
    "forward_dynamics",
    "generalized_force",
    "gravity",
    "identify",
    "IKResult",
    "inverse_dynamics",
    "kinematics",
    "make_ik_solver",
    "mass_matrix",
    "mass_matrix_dot",
    "momentum",
    "parallel_axis",
    "power",
    "rigid_body_energies",
    "rk4_step",
    "sharding",
    "SIMULATE_FORMS",
    "simulate",
    "solve_ik",
    "System",
    "systems",
    "Trajectory",
    "tune",
]
