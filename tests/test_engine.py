"""The engine on systems whose dynamics are known in closed form (independent oracles)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dynamo
from dynamo import System


def two_link_lagrangian(q, qd, p):
    """Planar two-link arm with point masses at the link tips, gravity along -y."""
    l1, l2, m1, m2, g = p["l1"], p["l2"], p["m1"], p["m2"], p["g"]
    x1, y1 = l1 * jnp.cos(q[0]), l1 * jnp.sin(q[0])
    x2, y2 = x1 + l2 * jnp.cos(q[0] + q[1]), y1 + l2 * jnp.sin(q[0] + q[1])
    pos = lambda q_: jnp.stack(
        [
            l1 * jnp.cos(q_[0]),
            l1 * jnp.sin(q_[0]),  # noqa: E731
            l1 * jnp.cos(q_[0]) + l2 * jnp.cos(q_[0] + q_[1]),
            l1 * jnp.sin(q_[0]) + l2 * jnp.sin(q_[0] + q_[1]),
        ]
    )
    v = jax.jvp(pos, (q,), (qd,))[1]
    T = 0.5 * m1 * (v[0] ** 2 + v[1] ** 2) + 0.5 * m2 * (v[2] ** 2 + v[3] ** 2)
    V = g * (m1 * y1 + m2 * y2)
    del x2
    return T - V


P2 = {"l1": 0.7, "l2": 0.4, "m1": 1.3, "m2": 0.8, "g": 9.81}


def two_link_closed_form(q, qd, p):
    """Textbook M, C (Christoffel), G of the point-mass two-link arm (Spong et al.)."""
    l1, l2, m1, m2, g = p["l1"], p["l2"], p["m1"], p["m2"], p["g"]
    c2, s2 = jnp.cos(q[1]), jnp.sin(q[1])
    M = jnp.array(
        [
            [m1 * l1**2 + m2 * (l1**2 + 2 * l1 * l2 * c2 + l2**2), m2 * (l1 * l2 * c2 + l2**2)],
            [m2 * (l1 * l2 * c2 + l2**2), m2 * l2**2],
        ]
    )
    h = -m2 * l1 * l2 * s2
    C = jnp.array([[h * qd[1], h * (qd[0] + qd[1])], [-h * qd[0], 0.0]])
    G = jnp.array(
        [(m1 + m2) * g * l1 * jnp.cos(q[0]) + m2 * g * l2 * jnp.cos(q[0] + q[1]), m2 * g * l2 * jnp.cos(q[0] + q[1])]
    )
    return M, C, G


@pytest.fixture(scope="module")
def states():
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(1), 3)
    return (
        jax.random.uniform(k1, (200, 2), minval=-3, maxval=3),
        jax.random.uniform(k2, (200, 2), minval=-2, maxval=2),
        jax.random.uniform(k3, (200, 2), minval=-4, maxval=4),
    )


@jax.jit
def _two_link_all(q, qd, qdd):
    L = two_link_lagrangian

    def one(q, qd, qdd):
        M, C, G = two_link_closed_form(q, qd, P2)
        return {
            "M": (dynamo.mass_matrix(L, q, qd, P2), M),
            "C": (dynamo.coriolis_matrix(L, q, qd, P2), C),
            "G": (dynamo.gravity(L, q, P2), G),
            "bias": (dynamo.bias(L, q, qd, P2), C @ qd + G),
            "tau": (dynamo.inverse_dynamics(L, q, qd, qdd, P2), M @ qdd + C @ qd + G),
            "qdd": (dynamo.forward_dynamics(L, q, qd, M @ qdd + C @ qd + G, P2), qdd),
            "E": (
                dynamo.energy(L, q, qd, P2),
                0.5 * qd @ M @ qd
                + P2["g"]
                * (
                    P2["m1"] * P2["l1"] * jnp.sin(q[0])
                    + P2["m2"] * (P2["l1"] * jnp.sin(q[0]) + P2["l2"] * jnp.sin(q[0] + q[1]))
                ),
            ),
        }

    return jax.vmap(one)(q, qd, qdd)


@pytest.mark.parametrize("quantity", ["M", "C", "G", "bias", "tau", "qdd", "E"])
def test_two_link_against_textbook(states, quantity):
    got, want = _two_link_all(*states)[quantity]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * float(jnp.max(jnp.abs(want))))


def test_skew_symmetry_and_christoffel(states):
    q, qd, _ = states
    L = two_link_lagrangian
    S = jax.vmap(lambda a, b: dynamo.mass_matrix_dot(L, a, b, P2) - 2 * dynamo.coriolis_matrix(L, a, b, P2))(q, qd)
    assert float(jnp.max(jnp.abs(S + jnp.swapaxes(S, 1, 2)))) < 1e-13


def test_damping_and_input_map_consistent():
    """A passive force and an input map enter forward and inverse dynamics consistently."""
    damping = lambda q, qd, p: -jnp.array([0.3, 0.1]) * qd  # noqa: E731
    B = lambda q, p: jnp.array([[1.0], [0.5]])  # noqa: E731
    q, qd, qdd = jnp.array([0.3, -0.2]), jnp.array([1.0, -2.0]), jnp.array([0.4, 0.9])
    L = two_link_lagrangian
    tau = dynamo.inverse_dynamics(L, q, qd, qdd, P2, force=damping)
    M, C, G = two_link_closed_form(q, qd, P2)
    np.testing.assert_allclose(tau, M @ qdd + C @ qd + G + jnp.array([0.3, 0.1]) * qd, rtol=1e-12)
    np.testing.assert_allclose(dynamo.forward_dynamics(L, q, qd, tau, P2, force=damping), qdd, rtol=1e-12)
    u = jnp.array([2.0])
    acc = dynamo.forward_dynamics(L, q, qd, u, P2, force=damping, input_map=B)
    np.testing.assert_allclose(M @ acc + C @ qd + G, B(q, P2) @ u + damping(q, qd, P2), rtol=1e-12)


def test_power_balance_identity(states):
    """dE/dt (by autodiff along the motion) = q̇·Q for any input and damping."""
    L = two_link_lagrangian
    damping = lambda q, qd, p: -0.2 * qd  # noqa: E731
    q, qd, tau = states

    def residual(q, qd, tau):
        qdd = dynamo.forward_dynamics(L, q, qd, tau, P2, force=damping)
        dE = jax.jvp(lambda a, b: dynamo.energy(L, a, b, P2), (q, qd), (qd, qdd))[1]
        return dE - dynamo.power(q, qd, tau, P2, force=damping)

    assert float(jnp.max(jnp.abs(jax.vmap(residual)(q, qd, tau)))) < 1e-11


def test_not_only_t_minus_v():
    """A Lagrangian that is not T − V (a charged particle in a magnetic field: linear in q̇)."""
    Bz = 1.7
    L = lambda q, qd, p: 0.5 * p["m"] * qd @ qd + 0.5 * Bz * (q[0] * qd[1] - q[1] * qd[0])  # noqa: E731
    q, qd = jnp.array([0.2, -0.1]), jnp.array([0.5, 0.3])
    p = {"m": 2.0}
    # Lorentz force: m q̈ = B (q̇_y, −q̇_x)  ⇒  bias = −B (q̇_y, −q̇_x)
    np.testing.assert_allclose(dynamo.bias(L, q, qd, p), -Bz * jnp.array([qd[1], -qd[0]]), rtol=1e-13)
    np.testing.assert_allclose(dynamo.mass_matrix(L, q, qd, p), 2.0 * jnp.eye(2))
    np.testing.assert_allclose(dynamo.energy(L, q, qd, p), 0.5 * 2.0 * qd @ qd, rtol=1e-13)


def test_float32_runs_and_costs_about_1e_6(states):
    """dtype-generic: float32 in, float32 out; its error against float64 is ~1e-6 relative."""
    q, qd, _ = states
    L = two_link_lagrangian
    f = jax.jit(jax.vmap(lambda a, b: dynamo.bias(L, a, b, P2)))
    b64 = f(q, qd)
    b32 = f(q.astype(jnp.float32), qd.astype(jnp.float32))
    assert b32.dtype == jnp.float32
    rel = float(jnp.max(jnp.abs(b32 - b64)) / jnp.max(jnp.abs(b64)))
    assert 1e-9 < rel < 1e-5


def test_grad_through_dynamics_wrt_params():
    L = two_link_lagrangian
    q, qd, tau = jnp.array([0.3, 0.2]), jnp.array([0.1, -0.4]), jnp.array([1.0, 0.5])
    f = lambda m2: jnp.sum(dynamo.forward_dynamics(L, q, qd, tau, {**P2, "m2": m2}))  # noqa: E731
    eps = 1e-6
    fd = (f(P2["m2"] + eps) - f(P2["m2"] - eps)) / (2 * eps)
    np.testing.assert_allclose(jax.grad(f)(P2["m2"]), fd, rtol=1e-7)


def test_engine_shape_errors():
    L = two_link_lagrangian
    with pytest.raises(ValueError, match=r"q must have shape \(n,\)"):
        dynamo.mass_matrix(L, jnp.zeros((3, 2)), jnp.zeros((3, 2)), P2)
    with pytest.raises(ValueError, match="q, qd must have the same shape"):
        dynamo.bias(L, jnp.zeros(2), jnp.zeros(3), P2)
    with pytest.raises(ValueError, match="u .* must have shape"):
        dynamo.forward_dynamics(L, jnp.zeros(2), jnp.zeros(2), jnp.zeros(3), P2)


def test_system_wrapper_validates():
    s = System("two_link", ("q1", "q2"), two_link_lagrangian, P2, positive_params=("m1", "m2"))
    assert s.n_dof == 2 and s.n_inputs == 2
    with pytest.raises(dynamo.errors.InputError, match=r"q must have shape \(2,\) or \(\.\.\., 2\) .*, got \(3,\)"):
        s.mass_matrix(jnp.zeros(3))
    with pytest.raises(dynamo.errors.InputError, match="real floating-point"):
        s.gravity(jnp.array([1 + 1j, 0j]))
    with pytest.raises(dynamo.errors.InputError, match="non-finite"):
        s.bias(jnp.array([0.0, jnp.nan]), jnp.zeros(2))
    with pytest.raises(dynamo.errors.ParameterError, match="miss key.*m2"):
        s.gravity(jnp.zeros(2), {k: v for k, v in P2.items() if k != "m2"})
    with pytest.raises(dynamo.errors.ParameterError, match="unknown key.*mass"):
        s.gravity(jnp.zeros(2), {**P2, "mass": 1.0})
    with pytest.raises(dynamo.errors.ParameterError, match="'m1' .* must be positive"):
        s.gravity(jnp.zeros(2), {**P2, "m1": -1.0})
    # integers are promoted, and the wrapper works under vmap
    assert s.gravity([0, 0]).dtype == jnp.float64
    assert jax.vmap(s.gravity)(jnp.zeros((5, 2))).shape == (5, 2)
