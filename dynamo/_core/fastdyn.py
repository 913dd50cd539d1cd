"""Fast dynamics kernels: the same M, bias and q̈ as :mod:`dynamo._core.engine`, computed
with fewer and cheaper derivatives.

Three kernels, each tested against the straightforward engine path to 1e-12 (float64):

* :func:`cholesky_solve` — ``M x = r`` by a Cholesky factorization written out entry by
  entry (a Python loop over the ``n(n+1)/2`` entries, traced once), for small ``n``. It is
  elementwise over any TRAILING batch axes (``M (n, n, *b)``, ``r (n, *b)``), so it serves
  a single state under ``vmap`` and a batch-last stack alike, and replaces a batched
  LAPACK/cuSOLVER call on tiny matrices.
* :func:`lagrangian_dynamics` — for ANY Lagrangian: ``∂L/∂q`` and ``∂L/∂q̇`` by one
  reverse pass, linearized once (``jax.linearize``); the ``n`` columns of M and ``J q̇`` are
  pushed through that one linearization instead of tracing the Hessian and the bias's JVP
  separately.
* :func:`rigid_body_dynamics` — for systems that are chains of rigid bodies given by their
  world frames ``(R_k(q), x_k(q))``: M in Jacobian form
  ``M = Σ_k m_k J_ckᵀ J_ck + J_ωkᵀ I_k J_ωk`` (``J`` by ``n`` forward JVPs of the frames,
  first derivatives only) and the bias in Newton–Euler form
  ``b = Σ_k J_ckᵀ m_k (c̈⁰_k − g) + J_ωkᵀ (I_k α⁰_k + ω_k × I_k ω_k)`` with the velocity-product
  accelerations ``c̈⁰ = J̇_c q̇`` and ``α⁰ = J̇_ω q̇`` from one second-order forward JVP. No
  reverse mode and no Hessian of a Hessian: this is the Euler–Lagrange equations of
  ``L = Σ_k ½ m_k |ċ_k|² + ½ ω_kᵀ I_k ω_k + m_k g·c_k`` (``c_k`` the centre of mass,
  ``ω_k`` the body angular velocity, ``I_k`` the inertia about the centre of mass in body
  axes), i.e. exactly the Lagrangian of :func:`dynamo._core.rigid_body.rigid_body_energies`.
  Written with broadcast products over trailing batch axes (no ``dot_general``), so it runs
  on one state or on a batch-last ``(n, B)`` stack.
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp

from dynamo._core import engine

Array = jax.Array

__all__ = [
    "angular_velocities",
    "articulated_body_forward_dynamics",
    "cholesky_solve",
    "UNROLL_MAX",
    "inverse_dynamics_tree",
    "lagrangian_dynamics",
    "mass_matrix_tree",
    "matmul_trailing",
    "matvec_trailing",
    "rigid_body_dynamics",
    "rigid_body_mass_matrix",
    "solve",
    "spatial_inertias",
    "spatial_inertias_com",
    "tail",
]

#: Largest n for which :func:`solve` unrolls the Cholesky factorization.
UNROLL_MAX = 12


def cholesky_solve(M: Array, r: Array) -> Array:
    """``x = M⁻¹ r`` for symmetric positive definite ``M`` by an unrolled Cholesky.

    Shapes: ``M (n, n, *b)``, ``r (n, *b)`` → ``(n, *b)`` (batch axes trailing; none for one
    state). Only the lower triangle of ``M`` is read.
    """
    n = M.shape[0]
    Lf = [[None] * n for _ in range(n)]
    inv_diag = [None] * n
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s = s - Lf[j][k] * Lf[j][k]
        d = jnp.sqrt(s)
        inv_diag[j] = 1.0 / d
        Lf[j][j] = d
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s = s - Lf[i][k] * Lf[j][k]
            Lf[i][j] = s * inv_diag[j]
    y = [None] * n
    for i in range(n):
        s = r[i]
        for k in range(i):
            s = s - Lf[i][k] * y[k]
        y[i] = s * inv_diag[i]
    x = [None] * n
    for i in reversed(range(n)):
        s = y[i]
        for k in range(i + 1, n):
            s = s - Lf[k][i] * x[k]
        x[i] = s * inv_diag[i]
    return jnp.stack(x)


def solve(M: Array, r: Array) -> Array:
    """``M⁻¹ r``: :func:`cholesky_solve` for ``n <= UNROLL_MAX``, else LAPACK Cholesky.

    Shapes as :func:`cholesky_solve` (trailing batch axes too: the LAPACK branch moves them
    to the front for a batched factorization and back).
    """
    if M.shape[0] <= UNROLL_MAX:
        return cholesky_solve(M, r)
    from jax.scipy.linalg import cho_factor, cho_solve

    if M.ndim == 2:
        return cho_solve(cho_factor(M, lower=True), r)
    Mb, rb = jnp.moveaxis(M, (0, 1), (-2, -1)), jnp.moveaxis(r, 0, -1)[..., None]
    x = cho_solve(cho_factor(Mb, lower=True), rb)
    return jnp.moveaxis(x[..., 0], -1, 0)


def lagrangian_dynamics(L: Callable, q: Array, qd: Array, params: Any):
    """``(M (n, n), bias (n,))`` of any Lagrangian from ONE linearization of ``∇L``.

    ``(∂L/∂q, ∂L/∂q̇)`` is one reverse pass; :func:`jax.linearize` of it at ``(q, q̇)`` is
    applied to ``(0, e_j)`` (the columns of M) and to ``(q̇, 0)`` (``J q̇``), so
    ``bias = J q̇ − ∂L/∂q``. One state: ``q, qd (n,)``; batch with ``vmap``.
    """
    n = q.shape[0]
    grads = lambda q_, qd_: jax.grad(L, argnums=(0, 1))(q_, qd_, params)  # noqa: E731
    (dL_dq, _), lin = jax.linearize(grads, q, qd)
    zeros = jnp.zeros_like(q)
    eye = jnp.eye(n, dtype=q.dtype)
    M = jax.vmap(lambda e: lin(zeros, e)[1], out_axes=1)(eye)
    j_qd = lin(qd, zeros)[1]
    return M, j_qd - dL_dq


def angular_velocities(R: Array, Rd: Array) -> Array:
    """Body angular velocity ``(Rᵀ Ṙ)^∨`` of ``R, Rd (k, 3, 3, *b)`` → ``(k, 3, *b)``."""
    w = lambda a, c: (R[:, :, a] * Rd[:, :, c]).sum(1)  # noqa: E731  (Rᵀ Ṙ)_{ac}
    return jnp.stack([w(2, 1), w(0, 2), w(1, 0)], axis=1)


def _skew_vee(R: Array, Rdd: Array) -> Array:
    """``vee(skew(Rᵀ R̈))`` for ``(k, 3, 3, *b)`` → ``(k, 3, *b)`` (the body angular
    acceleration: ``Rᵀ R̈ = Ω̇ + Ω²`` and ``Ω²`` is symmetric)."""
    w = lambda a, c: (R[:, :, a] * Rdd[:, :, c]).sum(1)  # noqa: E731
    return 0.5 * jnp.stack([w(2, 1) - w(1, 2), w(0, 2) - w(2, 0), w(1, 0) - w(0, 1)], axis=1)


# ---------------------------------------------------------------------------
# Broadcast algebra with the batch axes TRAILING: ``A (r, k, *b)``, ``v (k, *b)``; either
# operand may have fewer trailing axes (a constant broadcasts). No dot_general: on a
# batch-last stack these are elementwise products and short reductions XLA fuses.
# ---------------------------------------------------------------------------


def tail(c: Array, nb: int) -> Array:
    """``c`` with ``nb`` trailing singleton axes, to broadcast against a trailing batch."""
    return jnp.reshape(c, jnp.shape(c) + (1,) * nb)


def matmul_trailing(A: Array, B: Array) -> Array:
    """``A B`` of ``A (r, k, *b)``, ``B (k, c, *b)`` → ``(r, c, *b)``."""
    return (A[:, :, None] * B[None, :, :]).sum(1)


def matvec_trailing(A: Array, v: Array) -> Array:
    """``A v`` of ``A (r, k, *b)``, ``v (k, *b)`` → ``(r, *b)``."""
    return (A * v[None, :]).sum(1)


def _transpose(A: Array) -> Array:
    return jnp.swapaxes(A, 0, 1)


def _cross(a: Array, b: Array) -> Array:
    """``a × b`` of ``(3, *b)`` vectors."""
    return jnp.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _skew(a: Array) -> Array:
    """``[a]×`` of ``a (3, *b)`` → ``(3, 3, *b)``."""
    z = jnp.zeros_like(a[0])
    return jnp.stack([jnp.stack([z, -a[2], a[1]]), jnp.stack([a[2], z, -a[0]]), jnp.stack([-a[1], a[0], z])])


def _com_frames(frames: Callable, com: Array, nb: int):
    def f(q):
        R, x = frames(q)
        c = x + (R * tail(com, nb)[:, None]).sum(2)  # x + R com, (k, 3, *b)
        return c, R

    return f


def _jacobians(f, q: Array):
    """``J_c (n, k, 3, *b)``, ``J_ω (n, k, 3, *b)`` by n forward JVPs, and the primal."""
    n = q.shape[0]
    basis = jnp.broadcast_to(tail(jnp.eye(n, dtype=q.dtype), q.ndim - 1), (n,) + q.shape)
    (c, R) = f(q)
    Jc, JR = jax.vmap(lambda t: jax.jvp(f, (q,), (t,))[1])(basis)
    Jw = jax.vmap(lambda dR: angular_velocities(R, dR))(JR)
    return c, R, Jc, Jw


def _mass_from_jacobians(Jc, Jw, mass, inertia, nb):
    m = tail(mass, nb)[None, :, None]  # (1, k, 1, *1)
    IJw = (tail(inertia, nb)[None] * Jw[:, :, None, :]).sum(3)  # (n, k, 3, *b)
    Mt = ((m * Jc)[:, None] * Jc[None, :]).sum((2, 3))
    Mr = (Jw[:, None] * IJw[None, :]).sum((2, 3))
    return Mt + Mr


def rigid_body_mass_matrix(frames: Callable, q: Array, mass: Array, com: Array, inertia: Array) -> Array:
    """M in Jacobian form, ``(n, n, *b)`` (see the module docstring).

    Args:
      frames: ``q (n, *b) ↦ (R (k, 3, 3, *b), x (k, 3, *b))``, the k body frames in the world.
      q: ``(n,)`` or batch-last ``(n, *b)``.
      mass ``(k,)`` kg, com ``(k, 3)`` m (body axes), inertia ``(k, 3, 3)`` kg m² about the
        centre of mass, body axes (unbatched).
    """
    nb = q.ndim - 1
    _, _, Jc, Jw = _jacobians(_com_frames(frames, com, nb), q)
    return _mass_from_jacobians(Jc, Jw, mass, inertia, nb)


def rigid_body_dynamics(frames: Callable, q: Array, qd: Array, mass: Array, com: Array, inertia: Array, gravity: Array):
    """``(M (n, n, *b), bias (n, *b))`` of a chain of rigid bodies (module docstring).

    Args as :func:`rigid_body_mass_matrix`; ``qd`` has the shape of ``q``; ``gravity (3,)``
    m/s², the gravitational acceleration in the world frame.
    """
    nb = q.ndim - 1
    f = _com_frames(frames, com, nb)
    c, R, Jc, Jw = _jacobians(f, q)
    M = _mass_from_jacobians(Jc, Jw, mass, inertia, nb)
    inner = lambda q_: jax.jvp(f, (q_,), (qd,))  # noqa: E731
    _, ((cd, Rd), (cdd0, Rdd0)) = jax.jvp(inner, (q,), (qd,))
    omega = angular_velocities(R, Rd)  # (k, 3, *b)
    alpha0 = _skew_vee(R, Rdd0)
    I = tail(inertia, nb)  # noqa: E741
    Iw = (I * omega[:, None]).sum(2)
    Ia = (I * alpha0[:, None]).sum(2)
    torque = Ia + jnp.cross(omega, Iw, axis=1)
    force = tail(mass, nb)[:, None] * (cdd0 - tail(gravity, nb)[None])
    b = (Jc * force[None]).sum((1, 2)) + (Jw * torque[None]).sum((1, 2))
    return M, b


# ---------------------------------------------------------------------------
# Rigid-body-tree algorithms (Featherstone 2008: ABA, RNEA, CRBA), unrolled over the bodies
# ---------------------------------------------------------------------------


def _spatial_inertia(m: Array, c: Array, I_c: Array) -> Array:
    """6×6 spatial inertia at the body origin (motion ``(ω, v)`` → momentum ``(n, h)``):
    ``[[I_c + m [c]×[c]×ᵀ, m [c]×], [m [c]×ᵀ, m 1]]`` (unbatched, body axes)."""
    cx = _skew(c)
    top = jnp.concatenate([I_c + m * cx @ cx.T, m * cx], axis=1)
    bottom = jnp.concatenate([m * cx.T, m * jnp.eye(3, dtype=c.dtype)], axis=1)
    return jnp.concatenate([top, bottom], axis=0)


def _motion_transform(R: Array, t: Array) -> Array:
    """``X (6, 6, *b)`` taking motion vectors from parent to body coordinates, for the body
    frame ``x_parent = R x_body + t``: ``ω_b = Rᵀ ω_p``, ``v_b = Rᵀ (v_p − t × ω_p)``."""
    E = _transpose(R)
    lower = -matmul_trailing(E, _skew(t))
    zero = jnp.zeros_like(E)
    return jnp.concatenate([jnp.concatenate([E, zero], axis=1), jnp.concatenate([lower, E], axis=1)], axis=0)


def _cross_motion(v: Array, m: Array) -> Array:
    """``v ×ₘ m`` of spatial motion vectors ``(6, *b)``."""
    return jnp.concatenate([_cross(v[:3], m[:3]), _cross(v[:3], m[3:]) + _cross(v[3:], m[:3])])


def _cross_force(v: Array, f: Array) -> Array:
    """``v ×* f``: spatial motion ``v`` acting on a spatial force ``f`` (``(6, *b)``)."""
    return jnp.concatenate([_cross(v[:3], f[:3]) + _cross(v[3:], f[3:]), _cross(v[:3], f[3:])])


def spatial_inertias(mass: Array, first_moment: Array, inertia_origin: Array) -> Array:
    """``(k, 6, 6)`` spatial inertias at the body origins from the standard inertial
    parameters: ``[[I_o, [h]×], [[h]×ᵀ, m 1]]`` (``m (k,)`` kg, ``h = m c (k, 3)`` kg m,
    ``I_o (k, 3, 3)`` kg m² about the body origin, body axes). No division by the mass, so
    massless bodies are fine."""
    hx = jax.vmap(lambda h: _skew(h[:, None])[..., 0])(first_moment)
    eye = jnp.broadcast_to(jnp.eye(3, dtype=first_moment.dtype), hx.shape)
    top = jnp.concatenate([inertia_origin, hx], axis=2)
    bottom = jnp.concatenate([jnp.swapaxes(hx, 1, 2), mass[:, None, None] * eye], axis=2)
    return jnp.concatenate([top, bottom], axis=1)


def spatial_inertias_com(mass: Array, com: Array, inertia_com: Array) -> Array:
    """``(k, 6, 6)`` spatial inertias from masses, centres of mass and central inertias."""
    return jax.vmap(_spatial_inertia)(mass, com, inertia_com)


def _parents(parent, n):
    return tuple(range(-1, n - 1)) if parent is None else tuple(int(p) for p in parent)


def articulated_body_forward_dynamics(
    joint_transform: Callable,
    S: Array,
    q: Array,
    qd: Array,
    tau: Array,
    inertia6: Array,
    gravity: Array,
    parent=None,
    armature: Optional[Array] = None,
) -> Array:
    """``q̈ = M⁻¹ (τ − C q̇ − G)`` of a kinematic tree of 1-DOF joints by the articulated-body
    algorithm (Featherstone 2008, Table 7.1): O(n), no mass matrix, no factorization, no
    derivatives.

    The three passes are unrolled over the bodies in Python (n is small); every operation is
    an elementwise product or a reduction over an axis of length ≤ 6, broadcast over the
    trailing batch axes, so one state ``q (n,)`` and a batch-last stack ``q (n, *b)`` run the
    same code. Same dynamics as :func:`rigid_body_dynamics` and :func:`inverse_dynamics_tree`,
    tested against the engine to 1e-12.

    Args:
      joint_transform: ``(i, q_i (*b)) ↦ (R (3, 3, *b), t (3, *b))``, body ``i``'s frame in
        its parent's (the world for a root body): ``x_parent = R x_body + t``.
      S: ``(n, 6)`` joint motion subspaces in body axes, angular part first (a hinge about
        unit axis ``a`` through point ``p``: ``(a, p × a)``; a slide along ``a``: ``(0, a)``).
      q, qd, tau: ``(n, *b)`` rad or m, rad/s or m/s, N m or N.
      inertia6: ``(n, 6, 6)`` spatial inertias at the body origins (:func:`spatial_inertias`),
        gravity ``(3,)`` m/s² in the world (unbatched).
      parent: ``parent[i] < i`` the parent body of body ``i`` (−1: the world); default a chain.
      armature: optional ``(n,)`` reflected rotor inertias (kg m² or kg), added to ``M``'s
        diagonal.

    Returns:
      ``q̈ (n, *b)``.
    """
    n = q.shape[0]
    nb = q.ndim - 1
    parent = _parents(parent, n)
    S = jnp.asarray(S, q.dtype)
    s_col = [tail(S[i], nb) for i in range(n)]  # (6, *1)
    X, c, U, D, u = [None] * n, [None] * n, [None] * n, [None] * n, [None] * n
    IA, pA, v = [None] * n, [None] * n, [None] * n
    for i in range(n):  # pass 1: velocities, velocity-product accelerations, bias forces
        X[i] = _motion_transform(*joint_transform(i, q[i]))
        vj = s_col[i] * qd[i][None]
        v[i] = vj if parent[i] < 0 else matvec_trailing(X[i], v[parent[i]]) + vj
        c[i] = _cross_motion(v[i], vj)
        I_i = tail(inertia6[i].astype(q.dtype), nb)
        IA[i] = I_i
        pA[i] = _cross_force(v[i], matvec_trailing(I_i, v[i]))
    for i in reversed(range(n)):  # pass 2: articulated inertias and bias forces
        U[i] = matvec_trailing(IA[i], s_col[i])
        D[i] = (s_col[i] * U[i]).sum(0)
        if armature is not None:
            D[i] = D[i] + armature[i]
        u[i] = tau[i] - (s_col[i] * pA[i]).sum(0)
        p = parent[i]
        if p >= 0:
            Ia = IA[i] - U[i][:, None] * U[i][None, :] / D[i]
            pa = pA[i] + matvec_trailing(Ia, c[i]) + U[i] * (u[i] / D[i])[None]
            XT = _transpose(X[i])
            IA[p] = IA[p] + matmul_trailing(XT, matmul_trailing(Ia, X[i]))
            pA[p] = pA[p] + matvec_trailing(XT, pa)
    a_base = tail(jnp.concatenate([jnp.zeros(3, q.dtype), -gravity.astype(q.dtype)]), nb)  # base: −g
    a, qdd = [None] * n, [None] * n
    for i in range(n):  # pass 3: accelerations
        a_i = matvec_trailing(X[i], a_base if parent[i] < 0 else a[parent[i]]) + c[i]
        qdd[i] = (u[i] - (U[i] * a_i).sum(0)) / D[i]
        a[i] = a_i + s_col[i] * qdd[i][None]
    return jnp.stack(qdd)


def inverse_dynamics_tree(
    joint_transform: Callable,
    S: Array,
    q: Array,
    qd: Array,
    qdd: Array,
    inertia6: Array,
    gravity: Array,
    parent=None,
    armature: Optional[Array] = None,
) -> Array:
    """``τ = M q̈ + C q̇ + G`` of a kinematic tree by recursive Newton–Euler (Featherstone
    2008, Table 5.1), unrolled over the bodies, trailing batch axes as in
    :func:`articulated_body_forward_dynamics` (same arguments; ``qdd (n, *b)``). With
    ``qdd = 0`` it is the bias ``C q̇ + G``; with ``qd = qdd = 0`` the gravity vector G."""
    n = q.shape[0]
    nb = q.ndim - 1
    parent = _parents(parent, n)
    S = jnp.asarray(S, q.dtype)
    s_col = [tail(S[i], nb) for i in range(n)]
    a_base = tail(jnp.concatenate([jnp.zeros(3, q.dtype), -gravity.astype(q.dtype)]), nb)
    X, v, a, f = [None] * n, [None] * n, [None] * n, [None] * n
    for i in range(n):  # forward: velocities, accelerations, body forces
        X[i] = _motion_transform(*joint_transform(i, q[i]))
        vj = s_col[i] * qd[i][None]
        p = parent[i]
        v[i] = vj if p < 0 else matvec_trailing(X[i], v[p]) + vj
        a[i] = matvec_trailing(X[i], a_base if p < 0 else a[p]) + s_col[i] * qdd[i][None] + _cross_motion(v[i], vj)
        I_i = tail(inertia6[i].astype(q.dtype), nb)
        f[i] = matvec_trailing(I_i, a[i]) + _cross_force(v[i], matvec_trailing(I_i, v[i]))
    tau = [None] * n
    for i in reversed(range(n)):  # backward: joint forces, body forces to the parents
        tau[i] = (s_col[i] * f[i]).sum(0)
        if armature is not None:
            tau[i] = tau[i] + armature[i] * qdd[i]
        if parent[i] >= 0:
            f[parent[i]] = f[parent[i]] + matvec_trailing(_transpose(X[i]), f[i])
    return jnp.stack(tau)


def mass_matrix_tree(
    joint_transform: Callable, S: Array, q: Array, inertia6: Array, parent=None, armature: Optional[Array] = None
) -> Array:
    """M ``(n, n, *b)`` of a kinematic tree by the composite-rigid-body algorithm
    (Featherstone 2008, Table 6.2): entries of bodies on different branches are zero and
    never computed. Arguments as :func:`articulated_body_forward_dynamics`."""
    n = q.shape[0]
    nb = q.ndim - 1
    parent = _parents(parent, n)
    S = jnp.asarray(S, q.dtype)
    s_col = [tail(S[i], nb) for i in range(n)]
    X = [_motion_transform(*joint_transform(i, q[i])) for i in range(n)]
    Ic = [tail(inertia6[i].astype(q.dtype), nb) for i in range(n)]
    for i in reversed(range(n)):  # composite inertias
        if parent[i] >= 0:
            XT = _transpose(X[i])
            Ic[parent[i]] = Ic[parent[i]] + matmul_trailing(XT, matmul_trailing(Ic[i], X[i]))
    zero = jnp.zeros(q.shape[1:], q.dtype)
    M = [[zero] * n for _ in range(n)]
    for i in range(n):
        F = matvec_trailing(Ic[i], s_col[i])
        M[i][i] = (s_col[i] * F).sum(0) + (0.0 if armature is None else armature[i])
        j = i
        while parent[j] >= 0:
            F = matvec_trailing(_transpose(X[j]), F)
            j = parent[j]
            M[i][j] = M[j][i] = (s_col[j] * F).sum(0)
    batch = q.shape[1:]  # (a leaf's entries are constant along the batch: broadcast them)
    return jnp.stack([jnp.stack([jnp.broadcast_to(x, batch) for x in row]) for row in M])


def forward_dynamics(M: Array, b: Array, Q: Array) -> Array:
    """``q̈ = M⁻¹ (Q − b)`` with :func:`solve`."""
    return solve(M, Q - b)


def lagrangian_forward_dynamics(
    L: Callable,
    q: Array,
    qd: Array,
    u: Array,
    params: Any,
    force: Optional[Callable] = None,
    input_map: Optional[Callable] = None,
) -> Array:
    """:func:`dynamo._core.engine.forward_dynamics` by :func:`lagrangian_dynamics` and
    :func:`solve` (one state)."""
    M, b = lagrangian_dynamics(L, q, qd, params)
    return solve(M, engine.generalized_force(q, qd, u, params, force, input_map) - b)
