"""Kinetic and potential energy of a rigid body whose frame pose is a function of q.

A body is described, in its own frame, by its mass ``m``, the position ``c`` of its centre
of mass and its inertia tensor ``I_o`` about the FRAME ORIGIN (body axes). For a frame
pose ``(R(q), p(q))``, a body point at ``r`` moves with velocity ``ṗ + Ṙ r``, so

    T = ½ m ṗ·ṗ + m ṗ·(Ṙ c) + ½ ω_bᵀ I_o ω_b,   ω_b = (Rᵀ Ṙ)^∨,
    V = −m g·(p + R c)                            (g: the gravity acceleration vector).

With the frame at the centre of mass (``c = 0``) ``I_o`` is the centroidal inertia; with a
fixed frame origin (``ṗ = 0``) only the rotational term remains. Robot-agnostic.
"""

from __future__ import annotations

from typing import Callable, Tuple

import jax
import jax.numpy as jnp

from dynamo._core.kinematics import vee

Array = jax.Array
PoseFn = Callable[[Array], Tuple[Array, Array]]

__all__ = ["rigid_body_energies", "parallel_axis"]


def rigid_body_energies(
    pose: PoseFn,
    q: Array,
    qd: Array,
    mass: Array,
    com: Array,
    inertia: Array,
    gravity_vector: Array,
) -> Tuple[Array, Array]:
    """Kinetic and potential energy ``(T, V)`` of one rigid body (scalars, J).

    Args:
      pose: ``q ↦ (R (3, 3), p (3,))``, the body frame in the world frame.
      q: ``(n,)`` generalized coordinates.
      qd: ``(n,)`` generalized velocities.
      mass: kg.
      com: ``(3,)`` centre of mass in the body frame, m.
      inertia: ``(3, 3)`` inertia tensor about the body-frame origin, body axes, kg·m².
      gravity_vector: ``(3,)`` gravitational acceleration in the world frame, m/s².
    """
    (R, p), (Rdot, pdot) = jax.jvp(pose, (q,), (qd,))
    omega_body = vee(R.T @ Rdot)
    kinetic = (
        0.5 * mass * jnp.dot(pdot, pdot) + mass * jnp.dot(pdot, Rdot @ com) + 0.5 * omega_body @ inertia @ omega_body
    )
    potential = -mass * jnp.dot(gravity_vector, p + R @ com)
    return kinetic, potential


def parallel_axis(inertia_com: Array, mass: Array, com: Array) -> Array:
    """Inertia about the frame origin from the centroidal one: ``I_c + m (‖c‖² I − c cᵀ)``."""
    return inertia_com + mass * (jnp.dot(com, com) * jnp.eye(3) - jnp.outer(com, com))
