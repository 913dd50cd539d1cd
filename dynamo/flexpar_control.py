"""Inverse dynamics control of the flexible-joint 2-RRR manipulator at the snap level (Chapter 3):
an application on top of :mod:`dynamo.systems.flexpar` (the plant), with the ETDRK4 integrator
of :mod:`dynamo._core.integrators` (re-exported here as ``etdrk4_coefficients``,
``etdrk4_step``).

Input/output relation (eqs 3.18–3.32), every derivative by autodiff
--------------------------------------------------------------------
With the passive joints eliminated, the link equations are ``Z + D^a(q̇ − φ̇) + K(q − φ) = 0``
where ``Z = Wᵀ(M θ̈ + b − Q_passive,links)`` is the tree's link residual projected on the
actuated coordinates q = (θ1, θ2, θ3) (``W = ∂θ/∂q = [I; −(B^u)⁻¹B^a]``, which removes the
multipliers since ``A W = 0``) — the thesis's ``M** q̈ + R* q̇ + Q*`` (eqs 3.18, 5.137–5.140). With
``Y = Z + D^a q̇ + K q`` (= D^a φ̇ + K φ, eq 3.25), the rotor equation (eq 3.19) operated on by
``(K + D^a d/dt)`` gives the snap-level relation

    F(x, ẋ, ẍ, x⃛, x⁗) := K⁻¹(I^r Ÿ + D^r Ẏ + D^a Ż) + Z = T + S Ṫ,     S = K⁻¹ D^a,

affine in the task snap x⁗ (``F = N x⁗ + P``, eq 3.32). Here θ(t) = IK(x(t)) is the
closed-form inverse kinematics of a Taylor polynomial of the task trajectory and all time
derivatives (θ̇ … θ⁗ and Ż, Ẏ, Ÿ) are nested ``jax.jvp`` along it — Appendix A is not used.

Control law (eq 3.38) and torque-rate dynamics
----------------------------------------------
``u = x⁗_d + C1 e⃛ + C2 ë + C3 ė + C4 e + C5 ∫e`` (e = x_d − x, Table 3.1 gains) and
``T + S Ṫ = F(x, ẋ, ẍ, x⃛, u)`` (eq 3.36) with the *model's* parameters, so the torque T is
a state of the controller: ``Ṫ = S⁻¹(F − T)``. S = D_i/K_i ≈ 7 µs while the published step is
150 µs (h/S ≈ 21): explicit RK4 on Ṫ is unstable (its stability bound is h/S < 2.8). The
closed loop is integrated with the exponential Runge–Kutta scheme ETDRK4 (Cox & Matthews
2002) whose linear part L holds the stiff chain exactly: ``Ṫ = −T/S + …`` and its feed into
the rotors, ``φ̈ = T/(r² I^r) + …``, ``φ̇ → φ``; e^{hL} and the φ-functions come from one
matrix exponential. The remainder (everything else, including the weak dependence of F on
T through the measured jerk) is treated explicitly and is non-stiff (|∂N/∂T| h ≈ 0.02). For
L = 0 ETDRK4 is classical RK4.

The plant is the tree Lagrangian with the two loop constraints by Lagrange multipliers and
Baumgarte stabilisation (``flexpar.constrained_qdd``), driven by T; the controller measures
x, ẋ, ẍ, x⃛ of the plant (ideal sensors, as in the thesis's Simulink model).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core import engine
from dynamo._core.integrators import etdrk4_coefficients, etdrk4_step  # noqa: F401  (re-exported)
from dynamo.errors import InputError
from dynamo.systems import flexpar as fp

Array = jax.Array

# Table 3.1: ITAE prototype coefficients of ω_o^k.
ITAE_WITHOUT_INTEGRAL = (2.1, 3.4, 2.7, 1.0)
ITAE_WITH_INTEGRAL = (2.8, 5.0, 5.5, 3.4, 1.0)
PERIOD = 0.6  # s, eq 5.168
STEP = 1.5e-4  # s, published step (section 5.3.2)
# Section 5.4: modelling error = these parameters 10 % larger in the controller's model.
MODEL_ERROR_KEYS = tuple(k for k in fp.PARAMS if k.startswith(("m", "I", "K", "D")))


def itae_gains(omega_o, integral) -> Array:
    """Table 3.1 gains ``(C1, …, C5)`` (5,) for ω_o (rad/s); C5 = 0 without integral action.

    ``integral`` may be a traced boolean/0-1 float (for vmapped sweeps).
    """
    w = jnp.asarray(omega_o, float)
    powers = w ** jnp.arange(1, 6)
    without = jnp.array(ITAE_WITHOUT_INTEGRAL + (0.0,))
    with_ = jnp.array(ITAE_WITH_INTEGRAL)
    return jnp.where(jnp.asarray(integral, bool), with_, without) * powers


def desired_trajectory(t, period=PERIOD) -> Array:
    """Eqs 5.165–5.168 and their time derivatives: ``(5, 3)`` rows x_d, ẋ_d, ẍ_d, x⃛_d, x⁗_d (SI)."""

    def x_d(t_):
        s = jnp.where(t_ <= period, (t_ - period / (2 * jnp.pi) * jnp.sin(2 * jnp.pi * t_ / period)) / period, 1.0)
        return jnp.array([0.70, 1.90, 20.0 * fp.DEG]) + s * jnp.array([0.5, -0.5, 15.0 * fp.DEG])

    return _time_derivatives(x_d, jnp.asarray(t, float), 4)


def _time_derivatives(f, t, order):
    """``[f(t), f'(t), …, f^(order)(t)]`` stacked, by nested jvp in the scalar t."""
    fns = [f]
    for _ in range(order):
        g = fns[-1]
        fns.append(lambda t_, g=g: jax.jvp(g, (t_,), (jnp.ones_like(t_),))[1])
    return jnp.stack([g(t) for g in fns])


def _taylor(coeffs, s):
    """Σ_k coeffs[k] s^k / k! (the trajectory whose derivatives at s = 0 are ``coeffs``)."""
    out, fact = coeffs[0], 1.0
    for k in range(1, coeffs.shape[0]):
        fact *= k
        out = out + coeffs[k] * s**k / fact
    return out


# ------------------------------------------------------------------ snap-level I/O relation
def link_residual(system, theta, thetad, thetadd, p):
    """``M θ̈ + b − Q_passive`` on the link rows (5,) with relaxed drives (φ = θ_a), N·m."""
    q = jnp.concatenate([theta, theta[:3]])
    qd = jnp.concatenate([thetad, thetad[:3]])
    qdd = jnp.concatenate([thetadd, thetadd[:3]])
    return engine.inverse_dynamics(system.lagrangian, q, qd, qdd, p, system.force)[:5]


def snap_map(system, x_taylor, p, branch=fp.THESIS_BRANCH):
    """Left side of eq 3.32, ``F = N x⁗ + P`` (3,) N·m, from task derivatives ``x_taylor (5, 3)``.

    ``x_taylor`` rows: x, ẋ, ẍ, x⃛, x⁗ (m, rad and their time derivatives). The torques T
    after speed reduction then satisfy ``T + S Ṫ = F``.
    """
    K, Da = fp.stiffness(p), fp.drive_damping(p)
    Ir, Dr = fp.rotor_inertias(p), fp.rotor_damping(p)
    ik = lambda x: fp.inverse_kinematics(x, p, branch)  # noqa: E731
    th = lambda s: ik(_taylor(x_taylor, s))  # noqa: E731
    thd = lambda s: jax.jvp(th, (s,), (jnp.ones_like(s),))[1]  # noqa: E731
    thdd = lambda s: jax.jvp(thd, (s,), (jnp.ones_like(s),))[1]  # noqa: E731

    def y_and_z(s):
        t0, t1, t2 = th(s), thd(s), thdd(s)
        tau = link_residual(system, t0, t1, t2, p)
        # Wᵀτ with W = ∂θ/∂q = [I; C], C = −(B^u)⁻¹B^a (eqs 2.49–2.50): Aᵀλ drops out
        A = jax.jacfwd(fp.constraints)(t0, p)
        Z = tau[:3] - A[:, :3].T @ jnp.linalg.solve(A[:, 3:].T, tau[3:])
        return Z + Da * t1[:3] + K * t0[:3], Z

    s0 = jnp.zeros((), x_taylor.dtype)
    one = jnp.ones((), x_taylor.dtype)
    d_yz = lambda s: jax.jvp(y_and_z, (s,), (one,))  # noqa: E731
    (_, Z), (Yd, Zd) = d_yz(s0)
    Ydd = jax.jvp(lambda s: d_yz(s)[1][0], (s0,), (one,))[1]
    return (Ir * Ydd + Dr * Yd + Da * Zd) / K + Z


def check_pose(x, p, where: str = "pose", threshold: float = 1e-3) -> None:
    """Raise for a concrete platform pose ``x`` (3,) the controller cannot use.

    :class:`~dynamo.errors.InputError` if it is out of reach (a leg cosine beyond ±1),
    :class:`flexpar.SingularityError` if its closed-form IK configuration is within
    ``threshold`` of a drive or IK singularity (where F = N x⁗ + P is not finite).
    """
    x = jnp.asarray(x, float)
    reach = np.asarray(fp.ik_reachability(x, p))
    if not np.all(np.isfinite(np.asarray(x))) or np.any(np.abs(reach) > 1.0 + 1e-9):  # 1 + rounding: boundary
        raise InputError(
            f"{where} x = ({', '.join(f'{v:.4g}' for v in np.asarray(x))}) is out of reach "
            f"(leg cosines {reach[0]:.4g}, {reach[1]:.4g}; reachable within [-1, 1])"
        )
    fp.check_not_singular(
        fp.inverse_kinematics(x, p), p, threshold, where=f"{where} x = ({', '.join(f'{v:.4g}' for v in np.asarray(x))})"
    )


def snap_matrices(system, x_derivs, p):
    """``(N (3, 3), P (3,))`` of eq 3.32 at ``x_derivs (4, 3)`` (x … x⃛): F = N x⁗ + P.

    Concrete poses are checked first (:func:`check_pose`): a singular or unreachable pose
    raises instead of returning NaN.
    """
    if not isinstance(x_derivs, jax.core.Tracer):
        check_pose(jnp.asarray(x_derivs)[0], p, where="controller pose")
    f = lambda snap: snap_map(system, jnp.concatenate([x_derivs, snap[None]]), p)  # noqa: E731
    zero = jnp.zeros(3, x_derivs.dtype)
    return jax.jacfwd(f)(zero), f(zero)


def torque_time_constant(p):
    """S = K⁻¹ D^a (3,), s (eq 3.34)."""
    return fp.drive_damping(p) / fp.stiffness(p)


# ------------------------------------------------------------------------- plant side
def measured_task_derivatives(system, q, qd, T, p, baumgarte):
    """Task x, ẋ, ẍ, x⃛ ``(4, 3)`` of the plant state ``(q, qd)`` (8,) under torque T (3,).

    θ̈ comes from the constrained dynamics; θ⃛ = d/dt θ̈ along (q̇, q̈). θ̈ does not
    depend on T (T acts on the rotors only and M is block diagonal), so θ⃛ needs no Ṫ.
    """
    acc = lambda a, b: fp.constrained_qdd(system, a, b, T, p, baumgarte)[0]  # noqa: E731
    qdd = acc(q, qd)
    qddd = jax.jvp(acc, (q, qd), (qd, qdd))[1]
    coeffs = jnp.stack([q[:5], qd[:5], qdd[:5], qddd[:5]])
    task = lambda s: fp.task_coordinates(_taylor(coeffs, s), p)  # noqa: E731
    return _time_derivatives(task, jnp.zeros((), q.dtype), 3), qdd


# ---------------------------------------------------------------------- closed loop
N_STATE = 22  # θ (5), φ (3), θ̇ (5), φ̇ (3), T (3), ∫e (3)


def closed_loop_field(plant, model, t, X, gains, p_plant, p_model, baumgarte, period):
    """Time derivative of the closed-loop state X (22,) and the control input u (3,)."""
    q, qd, T = X[:8], X[8:16], X[16:19]
    xs, qdd = measured_task_derivatives(plant, q, qd, T, p_plant, baumgarte)
    xd = desired_trajectory(t, period)
    e = xd[:4] - xs
    u = xd[4] + gains[0] * e[3] + gains[1] * e[2] + gains[2] * e[1] + gains[3] * e[0] + gains[4] * X[19:22]
    F = snap_map(model, jnp.concatenate([xs, u[None]]), p_model)
    T_dot = (F - T) / torque_time_constant(p_model)
    return jnp.concatenate([qd, qdd, T_dot, e[0]]), u


def stiff_linear_part(p_plant, p_model, dtype=float):
    """Constant L (22, 22) of ETDRK4: Ṫ = −T/S, φ̈ ∋ T/(r² I^r), φ̇ → φ (exact in e^{hL})."""
    L = jnp.zeros((N_STATE, N_STATE), dtype)
    i = jnp.arange(3)
    L = L.at[16 + i, 16 + i].set(-1.0 / torque_time_constant(p_model))
    L = L.at[13 + i, 16 + i].set(1.0 / fp.rotor_inertias(p_plant))
    return L.at[5 + i, 13 + i].set(1.0)


class CTResult(NamedTuple):
    """Closed-loop rollout sampled every ``save_every`` steps (T_s samples), batched over conditions.

    t (T_s,); X (*batch, T_s, 22) states;
    error (*batch, T_s, 3) task error x_d − x (m, m, rad); margin (*batch, T_s, 3) singularity
    margins (drive, ik_leg1, ik_leg2); constraint (*batch, T_s) max |φ(q)| (m);
    halted_at (*batch,) first step index whose state crossed the singularity threshold or
    became non-finite (−1: none); halted_why (*batch,) index into
    ``("drive", "ik_leg1", "ik_leg2", "non-finite")``.
    """

    t: Array
    X: Array
    error: Array
    margin: Array
    constraint: Array
    halted_at: Array
    halted_why: Array


HALT_REASONS = fp.SINGULARITY_CONDITIONS + ("non-finite",)


def model_params(p, model_error):
    """Controller parameters: :data:`MODEL_ERROR_KEYS` scaled by (1 + model_error)."""
    return {k: (v * (1.0 + model_error) if k in MODEL_ERROR_KEYS else v) for k, v in p.items()}


def initial_state(plant, p_plant):
    """X0 (22,): rest at eqs 5.157–5.161, φ0 and T0 the plant's static values (eqs 5.169–5.174)."""
    theta = fp.initial_configuration(p_plant)
    T0, phi0 = fp.static_torques(plant, theta, p_plant)
    z = jnp.zeros(3, theta.dtype)
    return jnp.concatenate([theta, phi0, jnp.zeros(8, theta.dtype), T0, z])


@functools.partial(jax.jit, static_argnums=(0, 1, 2, 3))
def closed_loop_rollout(plant, model, steps, save_every, X0, gains, p_plant, p_model, dt, baumgarte, period, threshold):
    L = stiff_linear_part(p_plant, p_model, X0.dtype)
    coeffs = etdrk4_coefficients(L, dt)

    def nonlinear(t, X):
        f, _ = closed_loop_field(plant, model, t, X, gains, p_plant, p_model, baumgarte, period)
        return f - L @ X

    def diagnostics(k, X):  # cheap: no second copy of the closed-loop field in the graph
        m = fp.singularity_margin(X[:8], p_plant)
        margins = jnp.stack([m["drive"], m["ik_leg1"], m["ik_leg2"]])
        err = desired_trajectory(k * dt, period)[0] - fp.task_coordinates(X[:5], p_plant)
        return err, margins, jnp.max(jnp.abs(fp.constraints(X, p_plant)))

    def inner(carry, _):
        k, X, halted_at, why = carry
        X_new = etdrk4_step(nonlinear, k * dt, X, dt, coeffs)
        m = fp.singularity_margin(X_new[:8], p_plant)
        margins = jnp.stack([m["drive"], m["ik_leg1"], m["ik_leg2"]])
        finite = jnp.all(jnp.isfinite(X_new))
        bad = (~finite) | jnp.any(margins < threshold)
        reason = jnp.where(finite, jnp.argmin(margins), 3)
        newly = bad & (halted_at < 0)
        halted_at = jnp.where(newly, k + 1, halted_at)
        why = jnp.where(newly, reason, why)
        # once halted the state is frozen (no huge torques, no NaN propagate)
        X = jnp.where(halted_at >= 0, X, X_new)
        return (k + 1, X, halted_at, why), None

    def outer(carry, _):
        carry, _ = jax.lax.scan(inner, carry, None, length=save_every)
        k, X = carry[0], carry[1]
        return carry, (X, *diagnostics(k, X))

    k0 = jnp.zeros((), X0.dtype)
    start = (k0, X0, jnp.array(-1), jnp.array(-1))
    carry, (Xs, errs, margins, cons) = jax.lax.scan(outer, start, None, length=steps // save_every)
    first = diagnostics(k0, X0)
    stack = lambda a, b: jnp.concatenate([a[None], b])  # noqa: E731
    return (stack(X0, Xs), stack(first[0], errs), stack(first[1], margins), stack(first[2], cons), carry[2], carry[3])


def simulate_ct(
    omega_o,
    integral,
    model_error,
    *,
    variant="correct",
    t_stop=1.2,
    dt=STEP,
    save_every=10,
    params=None,
    baumgarte=50.0,
    period=PERIOD,
    singularity_threshold=0.02,
    on_singularity="raise",
    preload_integral=False,
):
    """Closed-loop CT rollouts, vmapped over conditions (batch B).

    Args:
      omega_o: (B,) or scalar ω_o (rad/s).
      integral: (B,) or scalar bool (Table 3.1 column).
      model_error: (B,) or scalar relative error of the model's mass/inertia, spring and
        damping parameters (0 = CT-1; the thesis uses 0.1 for CT-2, CT-3).
      variant: "correct" (Lagrangian) or "thesis" (the thesis's generalized forces, FP-1/2),
        used for both plant and model.
      t_stop: s (the thesis gives none; chosen).
      dt: step (published 1.5e-4 s).
      params: plant parameters (default the published ones).
      singularity_threshold: a rollout whose singularity margin falls below it stops there
        (state frozen) and is reported.
      on_singularity: "raise" (:class:`flexpar.SingularityError` naming the condition, the
        time and the configuration) or "flag" (return; see ``halted_at``).
      preload_integral: (B,) or scalar bool. False (the thesis's setting as we read it): the
        integrator starts empty, ∫e(0) = 0. True: ∫e(0) = −(C4/C5) e(0) (:func:`preloaded_integral`),
        which cancels the initial position feedback; ignored without integral action. With an
        empty integrator the fifth-order response of eq 3.39 from the thesis's initial error
        overshoots by 75 % of it, which carries the platform to the leg-2 IK singularity
        (docs/errata.md, CT-3); preloaded, the overshoot is 2–3 %.

    Returns: :class:`CTResult`.

    Raises (before any work): :class:`~dynamo.errors.InputError` when the plant cannot be
    assembled at the initial configuration with ``params``, :class:`flexpar.SingularityError`
    when that configuration is within ``singularity_threshold`` of a singularity.
    """
    if on_singularity not in ("raise", "flag"):
        raise InputError(f"on_singularity must be 'raise' or 'flag', got {on_singularity!r}")
    plant = fp.make_system(variant, fast=True)
    p_plant = plant.check_params(params)
    theta0 = fp.initial_configuration(p_plant)  # before any work: can it start there?
    gap = float(jnp.max(jnp.abs(fp.constraints(theta0, p_plant))))
    if not gap <= 1e-9:
        raise InputError(
            f"flexpar cannot be assembled at the initial configuration with these parameters "
            f"(the legs miss each other at F by {gap:.3g} m)"
        )
    fp.check_not_singular(theta0, p_plant, singularity_threshold, where="the initial configuration")
    steps = int(round(t_stop / dt))
    if steps < save_every or steps % save_every:
        steps = (max(steps, save_every) // save_every) * save_every
    omega_o, integral, model_error, preload = jnp.broadcast_arrays(
        jnp.atleast_1d(jnp.asarray(omega_o, float)),
        jnp.atleast_1d(jnp.asarray(integral, bool)),
        jnp.atleast_1d(jnp.asarray(model_error, float)),
        jnp.atleast_1d(jnp.asarray(preload_integral, bool)),
    )
    gains = jax.vmap(itae_gains)(omega_o, integral)
    p_models = jax.vmap(lambda e: model_params(p_plant, e))(model_error)
    X0 = initial_state(plant, p_plant)
    e0 = desired_trajectory(0.0, period)[0] - fp.task_coordinates(theta0, p_plant)
    X0s = jax.vmap(lambda g, on: X0.at[19:22].set(jnp.where(on, preloaded_integral(e0, g), 0.0)))(gains, preload)
    fn = jax.vmap(
        lambda x0, g, pm: closed_loop_rollout(
            plant, plant, steps, save_every, x0, g, p_plant, pm, dt, baumgarte, period, singularity_threshold
        )
    )
    Xs, errs, margins, cons, halted_at, why = fn(X0s, gains, p_models)
    t = dt * save_every * jnp.arange(Xs.shape[1])
    result = CTResult(t, Xs, errs, margins, cons, halted_at, why)
    if on_singularity == "raise":
        raise_if_halted(result, dt)
    return result


def preloaded_integral(e0, gains):
    """∫e(0) = −(C4/C5) e(0) (3,): the integrator state that cancels the initial position
    feedback, C4 e(0) + C5 ∫e(0) = 0 (0 without integral action, C5 = 0)."""
    C4, C5 = gains[3], gains[4]
    return jnp.where(C5 != 0, -C4 / jnp.where(C5 != 0, C5, 1.0), 0.0) * jnp.asarray(e0)


def linear_error_solution(t, e_init, gains, period=None, integral_init=None):
    """Solution of eq 3.39 per task coordinate from ``e_init (4, 3)`` (e, ė, ë, e⃛ at t = 0):
    ``(len(t), 3)`` by the matrix exponential of the companion matrix (numpy, float64).

    Without integral action (``gains[4] == 0``, Table 3.1's first column) the ODE is
    e⁗ + C1 e⃛ + C2 ë + C3 ė + C4 e = 0; with it (C5 ≠ 0) it is the fifth-order
    e⁗ + C1 e⃛ + C2 ë + C3 ė + C4 e + C5 ∫e = 0 in the state (∫e, e, ė, ë, e⃛), from
    ``integral_init`` (3,) (default 0: the controller's integrator starts empty, as in
    :func:`initial_state`).

    With ``period`` the desired jerk of eqs 5.165–5.167 drops from x⃛_d(T⁻) to 0 at t = T
    (x⁗_d has a delta there that a sampled controller never applies), so e⃛ jumps by
    −x⃛_d(T⁻) while x⃛ stays continuous; the solution restarts from the jumped state.
    """
    from scipy.linalg import expm

    C = np.asarray(gains, float)
    e_init = np.asarray(e_init, float)
    if C.shape[0] > 4 and C[4] != 0.0:
        A = np.diag(np.ones(4), 1)
        A[4] = -C[4::-1]
        start = np.concatenate(
            [np.zeros((1, 3)) if integral_init is None else np.asarray(integral_init, float)[None], e_init]
        )
        row = 1  # e is the second state
    else:
        A = np.diag(np.ones(3), 1)
        A[3] = -C[3::-1]
        start, row = e_init, 0
    state_T = None
    if period is not None:
        state_T = expm(A * period) @ start
        state_T[row + 3] -= np.asarray(desired_trajectory(period, period))[3]
    out = np.empty((len(t), 3))
    for i, ti in enumerate(np.asarray(t)):
        if state_T is not None and ti > period:
            out[i] = (expm(A * (ti - period)) @ state_T)[row]
        else:
            out[i] = (expm(A * ti) @ start)[row]
    return out


@jax.jit
@functools.partial(jax.vmap, in_axes=(0, None))
def _desired_poses(t, period):
    return desired_trajectory(t, period)[0]


@jax.jit
@functools.partial(jax.vmap, in_axes=(0, None, None))
def _margins_along(x, p, branch):
    m = fp.singularity_margin(fp.inverse_kinematics(x, p, branch), p)
    return m["drive"], m["ik_leg1"], m["ik_leg2"], jnp.max(jnp.abs(fp.ik_reachability(x, p)))


def ideal_response_margins(t, e_init, gains, p, period=PERIOD, branch=fp.THESIS_BRANCH, integral_init=None):
    """Where the *ideal* closed loop takes the platform: singularity margins along
    x(t) = x_d(t) − e(t), with e(t) the solution of eq 3.39 (:func:`linear_error_solution`).

    Model-free: it asks whether any controller that realises eq 3.39 with these gains from
    ``e_init (4, 3)`` (and ``integral_init (3,)``, default 0) can stay regular, independent
    of the plant and controller models.

    Returns a dict of ``(len(t),)`` arrays: ``drive``, ``ik_leg1``, ``ik_leg2`` (as
    :func:`flexpar.singularity_margin`; 0 at and beyond the workspace boundary, where the
    IK cosines are clipped), ``leg_cosine`` (max |cos| of the two legs' IK, > 1 = out of
    reach), and ``x`` ``(len(t), 3)``.
    """
    e = linear_error_solution(t, e_init, gains, period=period, integral_init=integral_init)
    xd = np.asarray(_desired_poses(jnp.asarray(t, float), period))
    x = jnp.asarray(xd - e)

    drive, leg1, leg2, cosine = (np.asarray(a) for a in _margins_along(x, p, jnp.asarray(branch, x.dtype)))
    return {"drive": drive, "ik_leg1": leg1, "ik_leg2": leg2, "leg_cosine": cosine, "x": np.asarray(x)}


def raise_if_halted(result: CTResult, dt: float) -> None:
    """Raise :class:`flexpar.SingularityError` for the first halted rollout of ``result``."""
    halted = np.asarray(result.halted_at)
    if (halted < 0).all():
        return
    b = int(np.argmax(halted >= 0))
    step = int(halted[b])
    why = HALT_REASONS[int(np.asarray(result.halted_why)[b])]
    X = np.asarray(result.X[b, -1])  # frozen at the last state before the crossing
    deg = ", ".join(f"{v:.2f}" for v in X[:5] / fp.DEG)
    raise fp.SingularityError(
        f"flexpar closed loop (condition {b}) stopped at t = {step * dt:.5f} s (step {step}): "
        f"{why} singularity margin below threshold near theta = ({deg}) deg"
    )
