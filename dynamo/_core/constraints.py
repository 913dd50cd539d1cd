"""Holonomic constraints φ(q) = 0 on a Lagrangian system: dynamics with Lagrange multipliers.

For a Lagrangian ``L(q, q̇)`` with generalized force ``Q`` and ``k`` holonomic constraints
``φ(q) = 0`` (Jacobian ``A = ∂φ/∂q``, ``k × n``) the equations of motion are

    M q̈ + b = Q + Aᵀ λ,        A q̈ = −Ȧ q̇ − 2ζω A q̇ − ω² φ   (Baumgarte stabilisation),

with the multipliers ``λ`` (the constraint forces, one per constraint row). With
``ω = 0`` the second equation is the exact acceleration-level constraint; a positive
``ω`` makes the drift of φ and A q̇ decay like a critically damped (ζ = 1) oscillator, so
rounding and integration errors cannot accumulate. ``A`` and ``Ȧ q̇`` come from autodiff
of ``φ``. Solved through the Schur complement ``A M⁻¹ Aᵀ`` with two Cholesky factors.
Robot-agnostic; one state, batch with ``jax.vmap``.
"""

from __future__ import annotations

from typing import Any, Callable, Optional, Tuple

import jax
from jax.scipy.linalg import cho_factor, cho_solve

from dynamo._core import engine

Array = jax.Array
Constraint = Callable[[Array, Any], Array]

__all__ = ["constraint_jacobian", "constraint_bias", "constrained_forward_dynamics"]


def constraint_jacobian(phi: Constraint, q: Array, params: Any) -> Array:
    """``A = ∂φ/∂q`` ``(k, n)`` by forward-mode autodiff."""
    return jax.jacfwd(phi)(q, params)


def constraint_bias(phi: Constraint, q: Array, qd: Array, params: Any) -> Array:
    """``Ȧ q̇ = d/dt(A) q̇ = ∂²φ/∂q² [q̇, q̇]`` ``(k,)``: two nested JVPs of φ."""
    velocity = lambda q_: jax.jvp(lambda a: phi(a, params), (q_,), (qd,))[1]  # noqa: E731
    return jax.jvp(velocity, (q,), (qd,))[1]


def constrained_forward_dynamics(
    L: engine.Lagrangian,
    phi: Constraint,
    q: Array,
    qd: Array,
    u: Array,
    params: Any,
    force: Optional[engine.PassiveForce] = None,
    input_map: Optional[engine.InputMap] = None,
    baumgarte: float = 0.0,
) -> Tuple[Array, Array]:
    """Accelerations and multipliers ``(q̈ (n,), λ (k,))`` of the constrained system.

    Args:
      L: the Lagrangian ``L(q, qd, params)``, as in :func:`dynamo.forward_dynamics`.
      q: ``(n,)`` generalized coordinates.
      qd: ``(n,)`` generalized velocities.
      u: ``(m,)`` inputs (with ``input_map``) or ``(n,)`` generalized forces.
      params: the parameter pytree ``L`` reads.
      force: optional non-conservative generalized force, as in :func:`dynamo.forward_dynamics`.
      input_map: optional input map, as in :func:`dynamo.forward_dynamics`.
      phi: ``(q (n,), params) -> (k,)`` holonomic constraints, zero on the motion.
      baumgarte: stabilisation frequency ω (1/s) of ``φ̈ + 2ω φ̇ + ω² φ = 0``; 0 gives the
        unstabilised index-1 form ``A q̈ = −Ȧ q̇``.

    ``λ`` enters as ``+Aᵀλ`` on the right of ``M q̈ + b = Q``. Requires ``A`` of full row
    rank (otherwise the constraint forces are not unique and the Cholesky factor is NaN).
    """
    engine.check_state(q, qd)
    rhs = engine.generalized_force(q, qd, u, params, force, input_map) - engine.bias(L, q, qd, params)
    M = engine.mass_matrix(L, q, qd, params)
    A = constraint_jacobian(phi, q, params)
    # (the stabilisation terms vanish for ω = 0; no branch, so ω may be traced)
    gamma = -constraint_bias(phi, q, qd, params) - 2.0 * baumgarte * (A @ qd) - baumgarte**2 * phi(q, params)
    Mf = cho_factor(M, lower=True)
    Minv_rhs = cho_solve(Mf, rhs)
    Minv_At = cho_solve(Mf, A.T)
    schur = A @ Minv_At
    lam = cho_solve(cho_factor(schur, lower=True), gamma - A @ Minv_rhs)
    return Minv_rhs + Minv_At @ lam, lam
