"""Physically consistent inertial parameters: pseudo-inertia and unconstrained maps.

A rigid body's mass ``m``, first moment ``h = m c`` and inertia ``I`` about its frame origin
are physically realizable iff its pseudo-inertia (the second-moment matrix of its mass
distribution)

    P = [[Σ, h], [hᵀ, m]],   Σ = ∫ r rᵀ dm = ½ tr(I) 1 − I,

is positive definite (Wensing, Kim & Slotine 2017). The maps below take unconstrained real
vectors to parameters that satisfy this by construction, so a fit can run with a plain
gradient optimizer. Positive definite Σ about the centre of mass is equivalent to positive
principal moments that satisfy the triangle inequalities ``I1 ≤ I2 + I3`` (and permutations).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

Array = jax.Array

__all__ = [
    "pseudo_inertia",
    "from_pseudo_inertia",
    "log_cholesky_to_pseudo_inertia",
    "pseudo_inertia_to_log_cholesky",
    "diagonal_body",
    "diagonal_body_inverse",
    "satisfies_triangle_inequalities",
]


def pseudo_inertia(mass: Array, first_moment: Array, inertia: Array) -> Array:
    """``(4, 4)`` pseudo-inertia from ``m``, ``h = m c (3,)``, ``I (3, 3)`` about the origin."""
    sigma = 0.5 * jnp.trace(inertia) * jnp.eye(3, dtype=inertia.dtype) - inertia
    top = jnp.concatenate([sigma, first_moment[:, None]], axis=1)
    bottom = jnp.concatenate([first_moment, jnp.reshape(mass, (1,))])[None, :]
    return jnp.concatenate([top, bottom], axis=0)


def from_pseudo_inertia(P: Array):
    """``(m, h, I)`` from a ``(4, 4)`` pseudo-inertia (inverse of :func:`pseudo_inertia`)."""
    sigma = P[:3, :3]
    return P[3, 3], P[:3, 3], jnp.trace(sigma) * jnp.eye(3, dtype=P.dtype) - sigma


def log_cholesky_to_pseudo_inertia(theta: Array) -> Array:
    """Unconstrained ``θ (10,)`` → positive definite pseudo-inertia ``U Uᵀ`` (Rucker & Wensing 2022).

    ``U`` is upper triangular with diagonal ``exp(θ[:4])`` and off-diagonals ``θ[4:]``.
    """
    d = jnp.exp(theta[:4])
    o = theta[4:]
    z = jnp.zeros((), theta.dtype)
    U = jnp.array(
        [[d[0], o[0], o[1], o[3]], [z, d[1], o[2], o[4]], [z, z, d[2], o[5]], [z, z, z, d[3]]],
        dtype=theta.dtype,
    )
    return U @ U.T


def pseudo_inertia_to_log_cholesky(P: Array) -> Array:
    """Inverse of :func:`log_cholesky_to_pseudo_inertia` for a positive definite ``P``."""
    # P = U Uᵀ with U upper triangular ⇔ the lower Cholesky factor of the flipped matrix.
    flip = jnp.eye(4, dtype=P.dtype)[::-1]
    L = jnp.linalg.cholesky(flip @ P @ flip)
    U = flip @ L @ flip
    return jnp.concatenate([jnp.log(jnp.diag(U)), jnp.stack([U[0, 1], U[0, 2], U[1, 2], U[0, 3], U[1, 3], U[2, 3]])])


def diagonal_body(theta: Array, com: Array):
    """Unconstrained ``θ (4,)`` → ``(m, I_diag (3,))`` about the frame origin, for a body whose
    centre of mass ``com (3,)`` is known and lies on a frame axis (so I stays diagonal).

    ``m = exp(θ0)``; central second moments ``Σ_c = diag(exp(θ1:4))``;
    ``Σ_o = Σ_c + m c cᵀ``; ``I_o = tr(Σ_o) 1 − Σ_o``. Realizable by construction.
    """
    m = jnp.exp(theta[0])
    sigma = jnp.exp(theta[1:4]) + m * com**2
    return m, jnp.sum(sigma) - sigma


def diagonal_body_inverse(mass: Array, inertia_diag: Array, com: Array) -> Array:
    """``θ`` with ``diagonal_body(θ, com) == (mass, inertia_diag)`` (needs a realizable body)."""
    sigma_o = 0.5 * jnp.sum(inertia_diag) - inertia_diag
    return jnp.concatenate([jnp.log(mass)[None], jnp.log(sigma_o - mass * com**2)])


def satisfies_triangle_inequalities(principal_moments: Array, tol: float = 0.0) -> Array:
    """True when the moments are positive and each is ≤ the sum of the other two."""
    I = principal_moments
    total = jnp.sum(I)
    return jnp.all(I > 0) & jnp.all(I <= total - I + tol)
