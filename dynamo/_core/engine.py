"""The Lagrangian engine: M, C, G and the dynamics of any `L(q, qd, params)` by autodiff.

Every function here acts on ONE state (``q`` and ``qd`` of shape ``(n,)``); batch with
``jax.vmap``. All of them are pure and work under ``jit``, ``vmap``, ``grad`` and ``jvp``,
and are dtype-generic (they compute in the dtype of ``q``).

Conventions
-----------
The equations of motion of a Lagrangian ``L`` with generalized non-conservative force
``Q`` are the Euler–Lagrange equations

    d/dt ∂L/∂q̇ − ∂L/∂q = Q,      i.e.   M(q) q̈ + b(q, q̇) = Q,

with ``M = ∂²L/∂q̇²`` and the bias ``b = (∂²L/∂q̇∂q) q̇ − ∂L/∂q``. For a natural system
(``L = ½ q̇ᵀ M(q) q̇ − V(q)``) ``b = C(q, q̇) q̇ + G(q)`` with the Christoffel-symbol ``C``
and ``G = ∂V/∂q``.

``Q`` is the sum of the actuation ``B(q) u`` (``B`` = identity when no input map is given,
so ``u`` is the generalized force ``τ``) and a passive generalized force
``force(q, qd, params)`` (e.g. viscous damping ``−D q̇``).
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp
from jax.scipy.linalg import cho_factor, cho_solve

Array = jax.Array
Lagrangian = Callable[[Array, Array, Any], Array]
PassiveForce = Callable[[Array, Array, Any], Array]
InputMap = Callable[[Array, Any], Array]

__all__ = [
    "momentum",
    "mass_matrix",
    "bias",
    "gravity",
    "coriolis_matrix",
    "mass_matrix_dot",
    "generalized_force",
    "inverse_dynamics",
    "forward_dynamics",
    "energy",
    "power",
]


def check_state(q: Array, qd: Array) -> None:
    # Shapes are static under jit/vmap, so this runs at trace time and costs nothing.
    if jnp.ndim(q) != 1:
        raise ValueError(f"q must have shape (n,) for one state, got shape {jnp.shape(q)}; batch with jax.vmap")
    if jnp.shape(qd) != jnp.shape(q):
        raise ValueError(f"qd must have the shape of q {jnp.shape(q)}, got shape {jnp.shape(qd)}")


def momentum(L: Lagrangian, q: Array, qd: Array, params: Any) -> Array:
    """Generalized momentum ``p = ∂L/∂q̇``.

    Shapes: ``q, qd: (n,)`` → ``(n,)``.
    """
    check_state(q, qd)
    return jax.grad(L, argnums=1)(q, qd, params)


def mass_matrix(L: Lagrangian, q: Array, qd: Array, params: Any) -> Array:
    """Inertia matrix ``M = ∂²L/∂q̇²`` (forward-over-reverse Hessian in q̇).

    Shapes: ``q, qd: (n,)`` → ``(n, n)``, symmetric. For a natural Lagrangian M does not
    depend on ``qd``; it is still an argument so that any ``L`` can be used.
    """
    check_state(q, qd)
    return jax.jacfwd(jax.grad(L, argnums=1), argnums=1)(q, qd, params)


def bias(L: Lagrangian, q: Array, qd: Array, params: Any) -> Array:
    """Bias force ``b = (∂²L/∂q̇∂q) q̇ − ∂L/∂q`` (= C q̇ + G for a natural system).

    Computed without forming C or M: one JVP of ``∂L/∂q̇`` along ``q̇`` plus one gradient.
    Shapes: ``q, qd: (n,)`` → ``(n,)``.
    """
    check_state(q, qd)
    dL_dqd = lambda q_: jax.grad(L, argnums=1)(q_, qd, params)  # noqa: E731
    _, dp_dt_at_zero_qdd = jax.jvp(dL_dqd, (q,), (qd,))
    dL_dq = jax.grad(L, argnums=0)(q, qd, params)
    return dp_dt_at_zero_qdd - dL_dq


def gravity(L: Lagrangian, q: Array, params: Any) -> Array:
    """Gravity (potential) force ``G(q)``: the bias at ``q̇ = 0``, i.e. ``−∂L/∂q|_{q̇=0}``.

    Shapes: ``q: (n,)`` → ``(n,)``.
    """
    qd = jnp.zeros_like(q)
    check_state(q, qd)
    return -jax.grad(L, argnums=0)(q, qd, params)


def mass_matrix_dot(L: Lagrangian, q: Array, qd: Array, params: Any) -> Array:
    """Time derivative ``Ṁ = Σ_k ∂M/∂q_k q̇_k`` along the motion, by one JVP of M.

    Shapes: ``q, qd: (n,)`` → ``(n, n)``. (Exact for natural Lagrangians, where M does not
    depend on q̇.)
    """
    check_state(q, qd)
    return jax.jvp(lambda q_: mass_matrix(L, q_, qd, params), (q,), (qd,))[1]


def coriolis_matrix(L: Lagrangian, q: Array, qd: Array, params: Any) -> Array:
    """Christoffel-symbol Coriolis/centrifugal matrix ``C(q, q̇)``.

    ``C_ij = Σ_k ½(∂M_ij/∂q_k + ∂M_ik/∂q_j − ∂M_jk/∂q_i) q̇_k``, computed as
    ``C = ½ (Ṁ + J − Jᵀ)`` with ``J = ∂(∂L/∂q̇)/∂q``, so the n³ tensor ∂M/∂q is never
    built. With this C, ``Ṁ − 2C = Jᵀ − J`` is skew-symmetric and ``C q̇ + G = bias``
    (for Lagrangians quadratic in q̇).

    Shapes: ``q, qd: (n,)`` → ``(n, n)``.
    """
    check_state(q, qd)
    mdot = mass_matrix_dot(L, q, qd, params)
    jac_p_q = jax.jacfwd(jax.grad(L, argnums=1), argnums=0)(q, qd, params)
    return 0.5 * (mdot + jac_p_q - jac_p_q.T)


def generalized_force(
    q: Array,
    qd: Array,
    u: Array,
    params: Any,
    force: Optional[PassiveForce] = None,
    input_map: Optional[InputMap] = None,
) -> Array:
    """Total non-conservative generalized force ``Q = B(q) u + force(q, q̇)``.

    Shapes: ``q, qd: (n,)``; ``u: (m,)`` with an input map ``B: (n, m)``, else ``(n,)``
    (then ``u`` is the generalized force τ itself) → ``(n,)``.
    """
    if input_map is None:
        if jnp.shape(u) != jnp.shape(q):
            raise ValueError(f"u (the generalized force) must have shape {jnp.shape(q)}, got {jnp.shape(u)}")
        total = u
    else:
        B = input_map(q, params)
        if jnp.ndim(u) != 1 or jnp.shape(B) != (jnp.shape(q)[0], jnp.shape(u)[0]):
            raise ValueError(
                f"u must have shape ({jnp.shape(B)[-1]},) to match the input map of shape "
                f"{jnp.shape(B)}, got {jnp.shape(u)}"
            )
        total = B @ u
    if force is not None:
        total = total + force(q, qd, params)
    return total


def inverse_dynamics(
    L: Lagrangian,
    q: Array,
    qd: Array,
    qdd: Array,
    params: Any,
    force: Optional[PassiveForce] = None,
) -> Array:
    """Generalized actuation force ``τ = M q̈ + b − force(q, q̇)`` that produces ``q̈``.

    With a passive force (damping) the actuators must also overcome it, so it is
    subtracted here exactly as it is added in :func:`forward_dynamics`: for any q̈,
    ``forward_dynamics(L, q, qd, inverse_dynamics(L, q, qd, qdd, p, force), p, force) == qdd``.
    M q̈ is one JVP of ``∂L/∂q̇`` along ``(q̈)`` (no matrix is formed).

    Shapes: ``q, qd, qdd: (n,)`` → ``(n,)``.
    """
    check_state(q, qd)
    if jnp.shape(qdd) != jnp.shape(q):
        raise ValueError(f"qdd must have shape {jnp.shape(q)}, got {jnp.shape(qdd)}")
    dL_dqd = lambda q_, qd_: jax.grad(L, argnums=1)(q_, qd_, params)  # noqa: E731
    # d/dt ∂L/∂q̇ = J q̇ + M q̈: one JVP along (q̇, q̈).
    _, dp_dt = jax.jvp(dL_dqd, (q, qd), (qd, qdd))
    tau = dp_dt - jax.grad(L, argnums=0)(q, qd, params)
    if force is not None:
        tau = tau - force(q, qd, params)
    return tau


def forward_dynamics(
    L: Lagrangian,
    q: Array,
    qd: Array,
    u: Array,
    params: Any,
    force: Optional[PassiveForce] = None,
    input_map: Optional[InputMap] = None,
) -> Array:
    """Accelerations ``q̈ = M⁻¹ (Q − b)`` with ``Q = B u + force``; M by Cholesky.

    Shapes: ``q, qd: (n,)``, ``u: (m,)`` or ``(n,)`` (see :func:`generalized_force`)
    → ``(n,)``.
    """
    check_state(q, qd)
    rhs = generalized_force(q, qd, u, params, force, input_map) - bias(L, q, qd, params)
    M = mass_matrix(L, q, qd, params)
    return cho_solve(cho_factor(M, lower=True), rhs)


def energy(L: Lagrangian, q: Array, qd: Array, params: Any) -> Array:
    """Energy function ``E = q̇·∂L/∂q̇ − L`` (= T + V for a natural system). Scalar."""
    check_state(q, qd)
    val, p = jax.value_and_grad(L, argnums=1)(q, qd, params)
    return jnp.dot(qd, p) - val


def power(
    q: Array,
    qd: Array,
    u: Array,
    params: Any,
    force: Optional[PassiveForce] = None,
    input_map: Optional[InputMap] = None,
) -> Array:
    """Power of the non-conservative forces ``q̇·Q``; along any motion ``dE/dt = q̇·Q``."""
    return jnp.dot(qd, generalized_force(q, qd, u, params, force, input_map))
