"""Constrained dynamics with Lagrange multipliers: a pendulum written in Cartesian coordinates.

Oracle: the same pendulum in its angle θ (θ̈ = −g/l sin θ, string tension
T = m(g cos θ + l θ̇²)), an independent minimal-coordinate re-derivation.
"""

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core.constraints import constrained_forward_dynamics, constraint_bias, constraint_jacobian

P = {"m": 0.7, "l": 1.3, "g": 9.81}


def lagrangian(q, qd, p):  # point mass in the plane, y up
    return 0.5 * p["m"] * qd @ qd - p["m"] * p["g"] * q[1]


def phi(q, p):  # one length constraint
    return jnp.stack([0.5 * (q @ q - p["l"] ** 2)])


def _cartesian(theta, thetad, l):
    q = l * jnp.stack([jnp.sin(theta), -jnp.cos(theta)])
    qd = l * thetad * jnp.stack([jnp.cos(theta), jnp.sin(theta)])
    return q, qd


@jax.jit
def _batch(theta, thetad):
    def one(th, thd):
        q, qd = _cartesian(th, thd, P["l"])
        qdd, lam = constrained_forward_dynamics(lagrangian, phi, q, qd, jnp.zeros(2), P)
        thdd = -P["g"] / P["l"] * jnp.sin(th)
        # Cartesian acceleration of the angle solution: d/dt of qd.
        qdd_ref = P["l"] * (
            thdd * jnp.stack([jnp.cos(th), jnp.sin(th)]) + thd**2 * jnp.stack([-jnp.sin(th), jnp.cos(th)])
        )
        tension = P["m"] * (P["g"] * jnp.cos(th) + P["l"] * thd**2)
        # λ multiplies ∇φ = q; the force on the mass is λ q = −tension · q/l.
        return qdd - qdd_ref, lam[0] * P["l"] + tension

    return jax.vmap(one)(theta, thetad)


def test_pendulum_matches_angle_form():
    key = jax.random.PRNGKey(0)
    theta = jax.random.uniform(key, (1000,), minval=-3.0, maxval=3.0)
    thetad = jax.random.uniform(jax.random.PRNGKey(1), (1000,), minval=-4.0, maxval=4.0)
    dqdd, dtension = _batch(theta, thetad)
    np.testing.assert_allclose(dqdd, 0.0, atol=1e-12)
    np.testing.assert_allclose(dtension, 0.0, atol=1e-12)


def test_jacobian_and_bias():
    q, qd = jnp.array([0.3, -1.1]), jnp.array([0.4, 0.9])
    np.testing.assert_allclose(constraint_jacobian(phi, q, P), q[None, :], atol=0)
    np.testing.assert_allclose(constraint_bias(phi, q, qd, P), jnp.array([qd @ qd]), atol=1e-15)


def test_baumgarte_pulls_back_to_the_constraint():
    """Off the constraint, ω > 0 gives φ̈ = −2ω φ̇ − ω² φ exactly."""
    q, qd = jnp.array([0.2, -1.5]), jnp.array([0.3, 0.1])  # |q| ≠ l, φ̇ ≠ 0
    w = 7.0
    qdd, _ = constrained_forward_dynamics(lagrangian, phi, q, qd, jnp.zeros(2), P, baumgarte=w)
    phi_d = q @ qd
    phi_dd = qd @ qd + q @ qdd
    np.testing.assert_allclose(phi_dd, -2 * w * phi_d - w**2 * phi(q, P)[0], rtol=1e-12)
