"""flexpar: autodiff tree dynamics, constraints and kinematics against Korkmaz (2006)'s printed forms.

Batched over random assembled configurations near the thesis's workspace in one jitted,
vmapped call (float64). Relative errors are per state: ``max|Δ| / max|reference|``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core import engine
from dynamo.published import flexpar as published
from dynamo.systems import flexpar as model
from dynamo.verification import agreement, erratum

SYSTEM = "flexpar"


def random_states(key, n):
    """``(q (n, 8), qd (n, 8))``: assembled configurations, |q̇| ≤ 2 rad/s (any, not tangent)."""
    kq, kv = jax.random.split(key)
    q = model.sample_configurations(kq, (n,))
    qd = jax.random.uniform(kv, (n, 8), minval=-2.0, maxval=2.0)
    return q, qd


def _rel(a, b):
    return jnp.max(jnp.abs(a - b)) / jnp.max(jnp.abs(b))


def _potential(q, p):
    return -model.lagrangian(q, jnp.zeros_like(q), p)


def _power_residual(system, q, qd, p):
    """|dE/dt − q̇·Q_passive,correct| / (|q̇·Q_passive| + |q̇|·|∂V/∂q|) along the system's own
    unconstrained tree dynamics (u = 0); dE/dt by one JVP of the correct energy."""
    L = model.lagrangian_planar
    qdd = engine.forward_dynamics(L, q, qd, jnp.zeros(3), p, system.force, system.input_map)
    dE = jax.jvp(lambda a, b: engine.energy(L, a, b, p), (q, qd), (qd, qdd))[1]
    power = qd @ model.passive_force(q, qd, p)
    scale = jnp.abs(power) + jnp.linalg.norm(qd) * jnp.linalg.norm(jax.grad(_potential)(q, p))
    return jnp.abs(dE - power) / scale


@functools.partial(jax.jit, static_argnums=(1,))
def _errors(key, n):
    L = model.lagrangian
    p = {k: jnp.asarray(v) for k, v in model.PARAMS.items()}
    q, qd = random_states(key, n)

    def per_state(q, qd):
        th, thd = q[:5], qd[:5]
        M = engine.mass_matrix(L, q, qd, p)
        dV = jax.grad(_potential)(q, p)
        # at φ = θ_a the springs are relaxed: gradients are gravity (and kinetic) only
        q0 = jnp.concatenate([th, th[:3]])
        dV0 = jax.grad(_potential)(q0, p)
        kinetic = lambda q_: engine.energy(L, q_, qd, p) - _potential(q_, p)  # noqa: E731
        dK0 = jax.grad(kinetic)(q0)
        bias0 = engine.bias(L, q0, qd, p)  # one bias graph only (compile time)
        printed_dV = published.potential_gradient(th, q[5:], p)
        printed_Q = published.q_vector(th, thd, p)
        keep = jnp.array([0, 1, 2, 4])
        x = model.task_coordinates(th, p)
        th_ik = model.inverse_kinematics(x, p)
        A = jax.jacfwd(model.constraints)(th, p)
        G = jax.jacfwd(model.task_coordinates)(th, p)
        J = G[:, :3] - G[:, 3:] @ jnp.linalg.solve(A[:, 3:], A[:, :3])  # eq 3.8
        rotor_block = jnp.diag(published.rotor_inertias(p))
        return {
            "tree M (links) vs eqs 5.108-5.116": _rel(M[:5, :5], published.mass_matrix(th, p)),
            "tree M (rotors) vs eqs 5.45-5.47": _rel(M[5:, 5:], rotor_block),
            "tree M link-rotor block = 0 (assumption 2)": jnp.max(jnp.abs(M[:5, 5:])) / jnp.max(jnp.abs(M)),
            "dU/dq vs eqs 5.65-5.72 (rows except 5.68)": _rel(
                jnp.concatenate([dV[keep], dV[5:]]), jnp.concatenate([printed_dV[keep], printed_dV[5:]])
            ),
            "planar hot-path L = rigid-body L": jnp.abs(model.lagrangian_planar(q, qd, p) - model.lagrangian(q, qd, p))
            / jnp.abs(engine.energy(L, q, qd, p)),
            "planar hot-path bias = rigid-body bias": _rel(engine.bias(model.lagrangian_planar, q0, qd, p), bias0),
            # energy balance dE/dt = q̇·Q (no input): the correct equations satisfy it,
            # the printed ones (variant thesis) miss it by q̇ᵀ(Ṁq̇ − ΔG) (FP-1, FP-2)
            "energy balance dE/dt = qd.Q_passive (correct model)": _power_residual(model.SYSTEM, q, qd, p),
            "FP-1/2 energy balance of the printed equations": _power_residual(model.SYSTEM_THESIS, q, qd, p),
            "printed Q (eqs 5.117-5.121, rows 1,2,3,5) = -dK/dtheta + dU/dtheta": _rel(
                printed_Q[keep], (-dK0 + dV0)[keep]
            ),
            "FP-1 printed Q vs true bias - springs (links)": _rel(printed_Q[keep], bias0[keep]),
            "FP-2 printed dU/dtheta4 (eq 5.68) vs autodiff": jnp.abs(printed_dV[3] - dV[3]) / jnp.max(jnp.abs(dV[:5])),
            "dissipation forces vs eqs 5.78-5.85": _rel(
                -model.passive_force(q, qd, p), published.dissipation_forces(thd, qd[5:], p)
            ),
            "constraints vs eqs 5.86-5.87, m": jnp.max(
                jnp.abs(model.constraints(th + 0.1 * thd, p) - published.constraints(th + 0.1 * thd, p))
            ),
            "constraint Jacobian vs eqs 5.92-5.101": _rel(A, published.constraint_jacobian(th, p)),
            "task coordinates vs eqs 5.142-5.144": _rel(x, published.task_coordinates(th, p)),
            "task Jacobian vs eq 5.150": _rel(G, published.task_jacobian(th, p)),
            "IK(x(theta)) = theta, rad": jnp.max(jnp.abs(th_ik - th)),
            "IK vs independent closed form, rad": jnp.max(jnp.abs(th_ik - published.inverse_kinematics(x, p))),
            "FK(theta_a) = theta (loop closure), rad": jnp.max(jnp.abs(model.forward_kinematics(th[:3], p) - th)),
            "det B^u vs eq 5.152": jnp.abs(model.det_bu(th, p) - published.det_bu(th, p)) / (p["L4"] * p["L5"]),
            "det Gamma vs eq 5.156": jnp.abs(model.det_gamma(th, p) - published.det_gamma(th, p))
            / (p["L1"] * p["L2"] * p["L3"] * p["L4"]),
            "det Gamma = det B^u det J (eqs 3.8, 4.1, 4.3)": jnp.abs(
                model.det_gamma(th, p) - model.det_bu(th, p) * jnp.linalg.det(J)
            )
            / (p["L1"] * p["L2"] * p["L3"] * p["L4"]),
        }

    return jax.vmap(per_state)(q, qd)


def _initial_rows():
    p = {k: jnp.asarray(v) for k, v in model.PARAMS.items()}
    theta = model.initial_configuration(p)
    x = model.task_coordinates(theta, p)
    T_thesis, phi_thesis = model.static_torques(model.SYSTEM_THESIS, theta, p)
    T_true, phi_true = model.static_torques(model.SYSTEM, theta, p)
    T_pub, phi_pub = np.array(published.INITIAL_TORQUES), np.array(published.INITIAL_PHI_RAD)
    rows = [
        # printed to 0.01 deg, 0.1 mm, 0.1 mrad: half a unit of the last digit
        agreement(
            SYSTEM,
            "initial passive angles vs eqs 5.160-5.161, deg",
            np.abs(np.asarray(theta[3:]) / published.DEG - np.array(published.INITIAL_PASSIVE_DEG)),
            0.005,
        ),
        agreement(
            SYSTEM,
            "initial task pose vs eqs 5.162-5.164",
            np.abs(np.asarray(x) - np.array(published.INITIAL_TASK)),
            5e-5,
        ),
        agreement(
            SYSTEM,
            "initial torques, variant thesis vs eqs 5.169-5.171, N m",
            np.abs(np.asarray(T_thesis) - T_pub),
            0.005,
        ),
        agreement(
            SYSTEM,
            "initial phi, variant thesis vs eqs 5.172-5.174, rad",
            np.abs(np.asarray(phi_thesis) - phi_pub),
            5e-5,
        ),
        erratum(
            SYSTEM,
            "FP-2 initial torques, correct model vs eqs 5.169-5.171, N m",
            np.abs(np.asarray(T_true) - T_pub),
            1.0,
            "the printed T0 need the copied theta2 gravity terms of eq 5.68 (FP-2)",
        ),
    ]
    poles_err = []
    for integral, printed in ((False, published.ITAE_POLES_4), (True, published.ITAE_POLES_5)):
        coeffs = (1.0,) + published.itae_gains(1.0, integral)
        roots = np.roots(coeffs)
        for z in printed:
            poles_err.append(np.min(np.abs(roots - z)))
    # Table 3.1 gains are printed to 2 digits; the poles to 4: agreement to the gains' rounding.
    rows.append(agreement(SYSTEM, "Table 3.1 gains vs printed poles (eqs 3.41-3.45)", poles_err, 0.03))
    return rows


def checks(n_states: int = 1000, seed: int = 0):
    """The flexpar rows of ``dynamo verify``."""
    errs = {k: np.asarray(v) for k, v in _errors(jax.random.PRNGKey(seed), int(n_states)).items()}
    rel = 1e-10
    rows = []
    for name, tol in [
        ("tree M (links) vs eqs 5.108-5.116", rel),
        ("tree M (rotors) vs eqs 5.45-5.47", rel),
        ("tree M link-rotor block = 0 (assumption 2)", 1e-16),
        ("dU/dq vs eqs 5.65-5.72 (rows except 5.68)", rel),
        ("planar hot-path L = rigid-body L", 1e-13),
        ("planar hot-path bias = rigid-body bias", 1e-12),
        ("energy balance dE/dt = qd.Q_passive (correct model)", 1e-12),
        ("printed Q (eqs 5.117-5.121, rows 1,2,3,5) = -dK/dtheta + dU/dtheta", rel),
        ("dissipation forces vs eqs 5.78-5.85", rel),
        ("constraints vs eqs 5.86-5.87, m", 1e-13),
        ("constraint Jacobian vs eqs 5.92-5.101", rel),
        ("task coordinates vs eqs 5.142-5.144", rel),
        ("task Jacobian vs eq 5.150", rel),
        ("IK(x(theta)) = theta, rad", 1e-10),
        ("IK vs independent closed form, rad", 1e-12),
        ("FK(theta_a) = theta (loop closure), rad", 1e-10),
        ("det B^u vs eq 5.152", 1e-12),
        ("det Gamma vs eq 5.156", 1e-12),
        ("det Gamma = det B^u det J (eqs 3.8, 4.1, 4.3)", 1e-10),
    ]:
        rows.append(agreement(SYSTEM, name, errs[name], tol))
    rows.append(
        erratum(
            SYSTEM,
            "FP-1 printed Q vs true bias - springs (links)",
            errs["FP-1 printed Q vs true bias - springs (links)"],
            1e-3,
            "FP-1: eqs 5.117-5.121 lack the Mdot qd part of d/dt dK/dqd",
        )
    )
    rows.append(
        erratum(
            SYSTEM,
            "FP-2 printed dU/dtheta4 (eq 5.68) vs autodiff",
            errs["FP-2 printed dU/dtheta4 (eq 5.68) vs autodiff"],
            1e-3,
            "FP-2: eq 5.68 repeats the theta2 gravity terms of eq 5.66",
        )
    )
    rows.append(
        erratum(
            SYSTEM,
            "FP-1/2 energy balance of the printed equations",
            errs["FP-1/2 energy balance of the printed equations"],
            1e-3,
            "FP-1/2: with eqs 5.117-5.121 dE/dt - qd.Q = qd.(Mdot qd) - qd4 dG4 != 0",
        )
    )
    rows.extend(_initial_rows())
    params_equal = max(abs(model.PARAMS[k] - v) / abs(v) for k, v in published.PAPER_PARAMS.items())
    rows.append(agreement(SYSTEM, "system params = Tables 5.2-5.4", [params_equal], 0.0))
    return rows
