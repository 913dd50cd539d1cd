"""Kinematics helpers against independent references (matrix exponential, identities)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.scipy.linalg import expm

from dynamo import kinematics as K


@pytest.fixture(scope="module")
def rand():
    return np.random.default_rng(0)


def test_hat_vee_roundtrip_and_cross(rand):
    w, x = rand.normal(size=3), rand.normal(size=3)
    np.testing.assert_allclose(K.hat(w) @ x, np.cross(w, x), atol=1e-15)
    np.testing.assert_allclose(K.vee(K.hat(w)), w)
    xi = rand.normal(size=6)
    np.testing.assert_allclose(K.vee_se3(K.hat_se3(xi)), xi)


@pytest.mark.parametrize("scale", [0.0, 1e-9, 1e-4, 0.3, 2.0, 3.1])
def test_exp_so3_matches_expm(rand, scale):
    w = rand.normal(size=3)
    w = scale * w / np.linalg.norm(w)
    np.testing.assert_allclose(K.exp_so3(w), expm(K.hat(jnp.asarray(w))), atol=1e-14)


def test_exp_so3_gradient_finite_at_zero():
    J = jax.jacfwd(K.exp_so3)(jnp.zeros(3))
    assert np.all(np.isfinite(J))
    # d/dω (e^ω̂) at 0 is the hat map itself
    np.testing.assert_allclose(J[:, :, 0], K.hat(jnp.array([1.0, 0.0, 0.0])), atol=1e-15)
    H = jax.hessian(lambda w: K.exp_so3(w)[0, 1])(jnp.zeros(3))
    assert np.all(np.isfinite(H))


@pytest.mark.parametrize("kind", ["revolute", "prismatic"])
def test_exp_se3_matches_expm(rand, kind):
    axis = rand.normal(size=3)
    axis /= np.linalg.norm(axis)
    xi = K.revolute_twist(axis, rand.normal(size=3)) if kind == "revolute" else K.prismatic_twist(axis)
    theta = 0.83
    np.testing.assert_allclose(K.exp_se3(xi, theta), expm(K.hat_se3(xi) * theta), atol=1e-13)


def test_revolute_twist_fixes_its_axis(rand):
    axis = np.array([0.0, 0.0, 1.0])
    point = rand.normal(size=3)
    g = K.exp_se3(K.revolute_twist(axis, point), 1.1)
    np.testing.assert_allclose(g[:3, :3] @ point + g[:3, 3], point, atol=1e-14)


def test_dh_conventions_agree(rand):
    """Standard DH of link i = Rot_z Trans_z Trans_x Rot_x; modified = Rot_x Trans_x Rot_z Trans_z."""
    a, alpha, d, theta = rand.normal(size=4)
    Rz = K.transform(K.rotation_about(jnp.array([0.0, 0, 1]), theta), jnp.zeros(3))
    Rx = K.transform(K.rotation_about(jnp.array([1.0, 0, 0]), alpha), jnp.zeros(3))
    Tz = K.transform(jnp.eye(3), jnp.array([0.0, 0, d]))
    Tx = K.transform(jnp.eye(3), jnp.array([a, 0, 0]))
    np.testing.assert_allclose(K.dh_standard(a, alpha, d, theta), K.chain([Rz, Tz, Tx, Rx]), atol=1e-14)
    np.testing.assert_allclose(K.dh_modified(alpha, a, d, theta), K.chain([Rx, Tx, Rz, Tz]), atol=1e-14)


def test_poe_jacobians_and_adjoint(rand):
    """Spatial Jacobian of a PoE chain = its twists transformed (MLS eq 3.54); J^s = Ad_g J^b."""
    axes = [np.array([0.0, 0, 1]), np.array([0.0, 1, 0]), np.array([1.0, 0, 0])]
    points = [rand.normal(size=3) for _ in axes]
    twists = jnp.stack([K.revolute_twist(a, p) for a, p in zip(axes, points)])
    g0 = K.transform(K.exp_so3(jnp.array([0.1, 0.2, 0.3])), jnp.array([0.5, 0.0, 0.2]))
    pose = lambda th: K.product_of_exponentials(twists, th, g0)  # noqa: E731
    th = jnp.array([0.3, -0.7, 1.2])
    Js, Jb = K.spatial_jacobian(pose, th), K.body_jacobian(pose, th)
    cols = [twists[0]]
    for i in range(1, 3):
        prefix = K.product_of_exponentials(twists[:i], th[:i])
        cols.append(K.adjoint(prefix) @ twists[i])
    np.testing.assert_allclose(Js, jnp.stack(cols, axis=1), atol=1e-13)
    np.testing.assert_allclose(Js, K.adjoint(pose(th)) @ Jb, atol=1e-13)


def test_angular_velocities(rand):
    rot = lambda q: K.rotation_about(jnp.array([0.0, 1, 0]), q[0]) @ K.rotation_about(jnp.array([1.0, 0, 0]), q[1])  # noqa: E731
    q, qd = jnp.array([0.4, -0.3]), jnp.array([1.5, 0.7])
    R = rot(q)
    wb, ws = K.body_angular_velocity(rot, q, qd), K.spatial_angular_velocity(rot, q, qd)
    np.testing.assert_allclose(ws, R @ wb, atol=1e-14)
    # spatial ω = q̇1 y + q̇2 R_y(q1) x
    expected = qd[0] * jnp.array([0.0, 1, 0]) + qd[1] * K.rotation_about(jnp.array([0.0, 1, 0]), q[0]) @ jnp.array(
        [1.0, 0, 0]
    )
    np.testing.assert_allclose(ws, expected, atol=1e-14)


def test_geometric_jacobian_matches_autodiff(rand):
    """Geometric Jacobian from modified-DH frames = (∂p/∂q; (∂R/∂q Rᵀ)^∨) by forward-mode AD."""
    alpha, a, d0, th0 = (rand.normal(size=5) for _ in range(4))
    prismatic = np.array([False, True, False, False, True])

    def frames(q):
        out, T = [], jnp.eye(4)
        for i in range(5):
            d, th = (d0[i] + q[i], th0[i]) if prismatic[i] else (d0[i], th0[i] + q[i])
            T = T @ K.dh_modified(alpha[i], a[i], d, th)
            out.append(T)
        return jnp.stack(out)

    pose = lambda q: frames(q)[-1] @ K.transform(jnp.eye(3), jnp.array([0.1, -0.2, 0.3]))  # noqa: E731
    for q in rand.normal(size=(3, 5)):
        q = jnp.asarray(q)
        g = pose(q)
        J = K.geometric_jacobian(frames(q), g[:3, 3], prismatic)
        dg = jax.jacfwd(pose)(q)
        lin = dg[:3, 3, :]
        ang = jax.vmap(lambda dR: K.vee(dR @ g[:3, :3].T), in_axes=2, out_axes=1)(dg[:3, :3, :])
        np.testing.assert_allclose(J, jnp.concatenate([lin, ang]), atol=1e-13)
