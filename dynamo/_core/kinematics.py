"""Rigid-body kinematics shared by every robot: so(3)/se(3), exponentials, twists, DH.

Conventions follow Murray, Li & Sastry, *A Mathematical Introduction to Robotic
Manipulation* (1994): a twist is ``ξ = (v, ω)`` (linear part first), a revolute joint
with unit axis ``ω`` through the point ``p`` has ``ξ = (−ω × p, ω)``, the spatial
velocity is ``(ġ g⁻¹)^∨`` and the body velocity ``(g⁻¹ ġ)^∨``.

All functions are pure jnp code on single (unbatched) inputs, dtype-generic, and safe
under ``jit``/``vmap``/``grad`` — including at zero rotation angle, where the rotation-
vector exponential uses series expansions so that values and gradients stay finite.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

Array = jax.Array

__all__ = [
    "geometric_jacobian",
    "hat",
    "vee",
    "hat_se3",
    "vee_se3",
    "rotation_about",
    "exp_so3",
    "exp_se3",
    "revolute_twist",
    "prismatic_twist",
    "product_of_exponentials",
    "transform",
    "inverse_transform",
    "adjoint",
    "dh_standard",
    "dh_modified",
    "chain",
    "body_angular_velocity",
    "spatial_angular_velocity",
    "spatial_jacobian",
    "body_jacobian",
]


def hat(w: Array) -> Array:
    """so(3) hat: ``(3,)`` → skew-symmetric ``(3, 3)`` with ``hat(w) @ x = w × x``."""
    w = jnp.asarray(w)
    z = jnp.zeros((), w.dtype)
    return jnp.array([[z, -w[2], w[1]], [w[2], z, -w[0]], [-w[1], w[0], z]], dtype=w.dtype)


def vee(W: Array) -> Array:
    """so(3) vee: skew ``(3, 3)`` → ``(3,)`` (inverse of :func:`hat`)."""
    return jnp.stack([W[2, 1], W[0, 2], W[1, 0]])


def hat_se3(xi: Array) -> Array:
    """se(3) hat: twist ``(v, ω)`` of shape ``(6,)`` → ``(4, 4)``."""
    xi = jnp.asarray(xi)
    top = jnp.concatenate([hat(xi[3:]), xi[:3, None]], axis=1)
    return jnp.concatenate([top, jnp.zeros((1, 4), xi.dtype)], axis=0)


def vee_se3(X: Array) -> Array:
    """se(3) vee: ``(4, 4)`` → twist ``(v, ω)`` of shape ``(6,)``."""
    return jnp.concatenate([X[:3, 3], vee(X[:3, :3])])


def rotation_about(axis: Array, angle: Array) -> Array:
    """Rotation by ``angle`` (rad) about a UNIT ``axis`` ``(3,)``: Rodrigues, ``(3, 3)``.

    ``e^{ŵθ} = I + sin θ ŵ + (1 − cos θ) ŵ²``; smooth for every angle.
    """
    axis = jnp.asarray(axis, dtype=jnp.result_type(angle, float))
    W = hat(axis)
    eye = jnp.eye(3, dtype=W.dtype)
    return eye + jnp.sin(angle) * W + (1.0 - jnp.cos(angle)) * (W @ W)


def _sinc_terms(theta_sq: Array):
    """``sin θ/θ``, ``(1 − cos θ)/θ²``, ``(θ − sin θ)/θ³`` with series near θ = 0.

    Double-``where`` so that neither the value nor the gradient sees a 0/0.
    """
    small = theta_sq < 1e-6
    t2 = jnp.where(small, 1.0, theta_sq)
    t = jnp.sqrt(t2)
    a = jnp.where(small, 1.0 - theta_sq / 6.0 + theta_sq**2 / 120.0, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - theta_sq / 24.0 + theta_sq**2 / 720.0, (1.0 - jnp.cos(t)) / t2)
    c = jnp.where(small, 1.0 / 6.0 - theta_sq / 120.0 + theta_sq**2 / 5040.0, (t - jnp.sin(t)) / (t2 * t))
    return a, b, c


def exp_so3(omega: Array) -> Array:
    """Exponential of a rotation vector ``ω`` ``(3,)`` (angle = ‖ω‖) → ``(3, 3)``.

    Finite values and gradients at ``ω = 0``.
    """
    omega = jnp.asarray(omega)
    a, b, _ = _sinc_terms(jnp.dot(omega, omega))
    W = hat(omega)
    return jnp.eye(3, dtype=W.dtype) + a * W + b * (W @ W)


def exp_se3(xi: Array, theta: Array) -> Array:
    """Twist exponential ``e^{ξ̂ θ}`` ``(4, 4)`` for a twist ``ξ = (v, ω)`` ``(6,)``.

    ``ω`` is a unit axis (revolute) or zero (prismatic); then
    ``p = (I θ + (1 − cos θ) ω̂ + (θ − sin θ) ω̂²) v`` covers both cases (MLS eq 2.36).
    """
    xi = jnp.asarray(xi, dtype=jnp.result_type(theta, float))
    v, w = xi[:3], xi[3:]
    W = hat(w)
    eye = jnp.eye(3, dtype=W.dtype)
    R = eye + jnp.sin(theta) * W + (1.0 - jnp.cos(theta)) * (W @ W)
    V = theta * eye + (1.0 - jnp.cos(theta)) * W + (theta - jnp.sin(theta)) * (W @ W)
    return transform(R, V @ v)


def revolute_twist(axis: Array, point: Array) -> Array:
    """Twist ``(−ω × p, ω)`` of a revolute joint with unit ``axis`` through ``point``."""
    axis = jnp.asarray(axis, dtype=float)
    point = jnp.asarray(point, dtype=float)
    return jnp.concatenate([-jnp.cross(axis, point), axis])


def prismatic_twist(direction: Array) -> Array:
    """Twist ``(v, 0)`` of a prismatic joint along the unit ``direction``."""
    direction = jnp.asarray(direction, dtype=float)
    return jnp.concatenate([direction, jnp.zeros(3, direction.dtype)])


def product_of_exponentials(twists: Array, thetas: Array, g0: Array | None = None) -> Array:
    """``e^{ξ̂₁θ₁} ⋯ e^{ξ̂ₖθₖ} g0`` for ``twists`` ``(k, 6)``, ``thetas`` ``(k,)`` → ``(4, 4)``.

    ``g0`` defaults to the identity.
    """
    thetas = jnp.asarray(thetas)
    g = jnp.eye(4, dtype=jnp.result_type(thetas, float))
    for i in range(len(twists)):
        g = g @ exp_se3(twists[i], thetas[i])
    return g if g0 is None else g @ g0


def transform(R: Array, p: Array) -> Array:
    """Homogeneous transform ``[[R, p], [0, 1]]`` ``(4, 4)`` from ``R (3,3)`` and ``p (3,)``."""
    top = jnp.concatenate([R, jnp.reshape(p, (3, 1))], axis=1)
    bottom = jnp.array([[0.0, 0.0, 0.0, 1.0]], dtype=top.dtype)
    return jnp.concatenate([top, bottom], axis=0)


def inverse_transform(g: Array) -> Array:
    """Inverse of a rigid transform: ``[[Rᵀ, −Rᵀp], [0, 1]]``."""
    R, p = g[:3, :3], g[:3, 3]
    return transform(R.T, -R.T @ p)


def adjoint(g: Array) -> Array:
    """Adjoint ``Ad_g`` ``(6, 6)`` acting on twists ``(v, ω)``: ``[[R, p̂R], [0, R]]``."""
    R, p = g[:3, :3], g[:3, 3]
    top = jnp.concatenate([R, hat(p) @ R], axis=1)
    bottom = jnp.concatenate([jnp.zeros_like(R), R], axis=1)
    return jnp.concatenate([top, bottom], axis=0)


def dh_standard(a: Array, alpha: Array, d: Array, theta: Array) -> Array:
    """Standard (distal) Denavit–Hartenberg link transform ``Rot_z(θ) Trans_z(d) Trans_x(a) Rot_x(α)``."""
    ct, st = jnp.cos(theta), jnp.sin(theta)
    ca, sa = jnp.cos(alpha), jnp.sin(alpha)
    dtype = jnp.result_type(a, alpha, d, theta, float)
    zero, one = jnp.zeros((), dtype), jnp.ones((), dtype)
    return jnp.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [zero, sa, ca, d],
            [zero, zero, zero, one],
        ],
        dtype=dtype,
    )


def dh_modified(alpha_prev: Array, a_prev: Array, d: Array, theta: Array) -> Array:
    """Craig's modified (proximal) DH transform ``Rot_x(α_{i−1}) Trans_x(a_{i−1}) Rot_z(θ_i) Trans_z(d_i)``."""
    ct, st = jnp.cos(theta), jnp.sin(theta)
    ca, sa = jnp.cos(alpha_prev), jnp.sin(alpha_prev)
    dtype = jnp.result_type(alpha_prev, a_prev, d, theta, float)
    zero, one = jnp.zeros((), dtype), jnp.ones((), dtype)
    return jnp.array(
        [
            [ct, -st, zero, a_prev],
            [st * ca, ct * ca, -sa, -sa * d],
            [st * sa, ct * sa, ca, ca * d],
            [zero, zero, zero, one],
        ],
        dtype=dtype,
    )


def chain(transforms) -> Array:
    """Product ``T₁ T₂ ⋯ Tₖ`` of a sequence of ``(4, 4)`` transforms."""
    out = transforms[0]
    for T in transforms[1:]:
        out = out @ T
    return out


def body_angular_velocity(rotation: Callable[[Array], Array], q: Array, qd: Array) -> Array:
    """Body angular velocity ``(Rᵀ Ṙ)^∨`` of ``R = rotation(q)`` along ``q̇``, by one JVP. ``(3,)``."""
    R, Rdot = jax.jvp(rotation, (q,), (qd,))
    return vee(R.T @ Rdot)


def spatial_angular_velocity(rotation: Callable[[Array], Array], q: Array, qd: Array) -> Array:
    """Spatial angular velocity ``(Ṙ Rᵀ)^∨`` of ``R = rotation(q)`` along ``q̇``. ``(3,)``."""
    R, Rdot = jax.jvp(rotation, (q,), (qd,))
    return vee(Rdot @ R.T)


def spatial_jacobian(pose: Callable[[Array], Array], q: Array) -> Array:
    """Spatial manipulator Jacobian: columns ``(∂g/∂qᵢ g⁻¹)^∨``, ``(6, n)`` for ``g = pose(q)``."""
    g = pose(q)
    dg = jax.jacfwd(pose)(q)  # (4, 4, n)
    g_inv = inverse_transform(g)
    return jax.vmap(lambda dgi: vee_se3(dgi @ g_inv), in_axes=2, out_axes=1)(dg)


def body_jacobian(pose: Callable[[Array], Array], q: Array) -> Array:
    """Body manipulator Jacobian: columns ``(g⁻¹ ∂g/∂qᵢ)^∨``, ``(6, n)`` for ``g = pose(q)``."""
    g = pose(q)
    dg = jax.jacfwd(pose)(q)
    g_inv = inverse_transform(g)
    return jax.vmap(lambda dgi: vee_se3(g_inv @ dgi), in_axes=2, out_axes=1)(dg)


def geometric_jacobian(frames: Array, point: Array, prismatic) -> Array:
    """Base-frame geometric Jacobian of a serial chain from its joint frames, ``(6, n)``.

    ``frames`` ``(n, 4, 4)``: base-from-frame transforms whose z axis ``z_i`` is joint i's
    axis and whose origin ``o_i`` lies on it (Craig's modified-DH frames {i}; for standard
    DH pass frames {i−1}).  ``point`` ``(3,)``: the point whose velocity rows 0-2 give
    (e.g. the end-effector origin), same length unit as the frames.  ``prismatic``:
    ``(n,)`` bools.  Column i is ``(z_i × (p − o_i); z_i)`` for a revolute joint and
    ``(z_i; 0)`` for a prismatic one, so that ``(v; ω) = J q̇`` (velocity of ``point``
    and angular velocity, both in the base frame).  One forward pass, no autodiff:
    several times cheaper than differentiating the 4×4 chain.
    """
    z = frames[:, :3, 2]
    o = frames[:, :3, 3]
    prismatic = jnp.asarray(prismatic, dtype=bool)[:, None]
    lin = jnp.where(prismatic, z, jnp.cross(z, point[None, :] - o))
    ang = jnp.where(prismatic, jnp.zeros_like(z), z)
    return jnp.concatenate([lin, ang], axis=1).T
