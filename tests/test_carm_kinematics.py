"""C-Arm kinematics (Friedman 2008, Chapter 2): DH chain vs printed closed forms vs PoE.

Oracles: the printed eqs 2.3-2.6, 2.19, 2.21 (dynamo.published.carm) and an independent
product-of-exponentials model whose twists are read off the zero pose (joint axes and
points from the DH frames at q = 0), evaluated with dynamo._core.kinematics.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dynamo._core.kinematics import prismatic_twist, product_of_exponentials, revolute_twist
from dynamo.errors import InputError, ParameterError
from dynamo.published import carm as published
from dynamo.systems import carm_kinematics as ck
from dynamo.systems.carm_params import (
    JOINT_LIMITS,
    JOINT_NAMES,
    PUBLISHED_PARAMS,
    SINGULAR_POSES,
    SINGULAR_THETA3_SOLUTIONS,
)

P = PUBLISHED_PARAMS
N = 1000


@pytest.fixture(scope="module")
def states():
    return ck.sample_q(jax.random.PRNGKey(7), (N,))


def _poe_model():
    """Twists and g0 of the zero pose: axis z_i and origin o_i of each DH frame at q = 0."""
    T0 = ck.link_transforms(jnp.zeros(6), P)
    twists = [prismatic_twist(T0[0, :3, 2])]
    twists += [revolute_twist(T0[i, :3, 2], T0[i, :3, 3]) for i in range(1, 6)]
    return jnp.stack(twists), T0[-1]


@pytest.fixture(scope="module")
def fk_all(states):
    """Every FK-level quantity over the batch, one compiled call."""
    twists, g0 = _poe_model()

    @jax.jit
    def run(q):
        def one(q):
            return dict(
                dh=ck.forward_kinematics(q, P),
                links_last=ck.link_transforms(q, P)[-1],
                pub=published.forward_kinematics(q, P),
                poe=product_of_exponentials(twists, q, g0),
                port=ck.base_to_port(q, P),
                port_pub=published.base_to_port(q, P),
                pose=ck.wrist_pose(q, P),
                pose_pub=published.wrist_pose(q, P),
                J=ck.jacobian(q, P),
                J_pub=published.jacobian(q, P),
                J_pos_ad=jax.jacfwd(lambda x: ck.forward_kinematics(x, P)[:3, 3])(q),
                det=ck.jacobian_determinant(q, P),
                det_pub=published.jacobian_determinant(q, P),
                margin=ck.singularity_margin(q, P),
            )

        return jax.vmap(one)(q)

    return jax.tree_util.tree_map(np.asarray, run(states))


def test_fk_dh_equals_published_and_poe(fk_all):
    # Every entry is O(1) (rotation) or O(1 m) (translation): absolute error in m.
    assert np.max(np.abs(fk_all["dh"] - fk_all["pub"])) < 1e-14
    assert np.max(np.abs(fk_all["dh"] - fk_all["poe"])) < 1e-14
    assert np.max(np.abs(fk_all["dh"] - fk_all["links_last"])) == 0.0


def test_zero_pose_geometry():
    # Section 2.2.1: at q = 0, X3, X4, X5, X6 point "up" (-Y_B, gravity is +Y_B) and the
    # wrist sits at (L2, -L1, 0): eq 2.3 at q = 0 by hand.
    T = np.asarray(ck.link_transforms(jnp.zeros(6), P))
    up = np.array([0.0, -1.0, 0.0])
    for i in (2, 3, 4, 5):
        np.testing.assert_allclose(T[i, :3, 0], up, atol=1e-15)
    np.testing.assert_allclose(T[5, :3, 3], [P["L2"], -P["L1"], 0.0], atol=1e-15)


def test_port_transform_and_wrist_pose(fk_all):
    assert np.max(np.abs(fk_all["port"] - fk_all["port_pub"])) < 1e-14
    d = fk_all["pose"] - fk_all["pose_pub"]
    d[:, 3:] = (d[:, 3:] + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(d)) < 1e-12


def test_euler_zyz_reconstructs_rotation(fk_all):
    # R = Rz(α) Ry(β) Rz(γ) (Section 2.2.3), including the β = 0 / π branch (eq 2.6g).
    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    def ry(b):
        return np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])

    for T, pose in zip(fk_all["dh"][:50], fk_all["pose"][:50]):
        a, b, g = pose[3:]
        np.testing.assert_allclose(rz(a) @ ry(b) @ rz(g), T[:3, :3], atol=1e-12)
    for beta in (0.0, np.pi):
        R = rz(0.7) @ ry(beta) @ rz(-1.9)
        T = np.eye(4)
        T[:3, :3] = R
        T[0, 2] = T[1, 2] = 0.0  # exactly degenerate, as eq 2.6g assumes
        a, b, g = np.asarray(ck.euler_zyz(jnp.asarray(T)))
        np.testing.assert_allclose(rz(a) @ ry(b) @ rz(g), T[:3, :3], atol=1e-12)


def test_jacobian_autodiff_and_published(fk_all):
    # Linear rows = d(position)/dq (autodiff of FK); both row blocks = printed eq 2.19.
    assert np.max(np.abs(fk_all["J"][:, :3] - fk_all["J_pos_ad"])) < 1e-15
    assert np.max(np.abs(fk_all["J"] - fk_all["J_pub"])) < 1e-14


def test_jacobian_angular_rows_by_finite_differences(states):
    # Independent of vee/autodiff: ω ≈ vee(log(R(q + h e_j) R(q)ᵀ))/h, central differences.
    q = np.asarray(states[:5])
    h = 1e-6
    for qi in q:
        J = np.asarray(ck.jacobian(jnp.asarray(qi), P))
        R0 = np.asarray(ck.forward_kinematics(jnp.asarray(qi), P))[:3, :3]
        for j in range(6):
            e = np.zeros(6)
            e[j] = h
            Rp = np.asarray(ck.forward_kinematics(jnp.asarray(qi + e), P))[:3, :3]
            Rm = np.asarray(ck.forward_kinematics(jnp.asarray(qi - e), P))[:3, :3]
            W = (Rp - Rm) @ R0.T / (2 * h)
            w = np.array([W[2, 1], W[0, 2], W[1, 0]])
            np.testing.assert_allclose(J[3:, j], w, atol=1e-8)


def test_determinant_matches_eq_2_21(fk_all):
    scale = P["L1"] * (P["L1"] + P["L2"])
    assert np.max(np.abs(fk_all["det"] - fk_all["det_pub"])) / scale < 1e-14
    assert np.all(fk_all["margin"] <= 1.0 + 1e-12)


def _singular_examples(rng, n_per_row=8):
    """Joint vectors satisfying each row of SINGULAR_POSES (random otherwise)."""
    L1, L2 = P["L1"], P["L2"]
    roots = {
        "S3*L1 + C3*L2": [math.atan2(L2, -L1), math.atan2(-L2, L1)],
        "S3*L1 - C3*L2": [math.atan2(-L2, -L1), math.atan2(L2, L1)],
    }
    # Printed roots: check they are roots of the printed equations (eq after 2.21).
    assert SINGULAR_THETA3_SOLUTIONS["S3*L1 + C3*L2 = 0"] == ("atan2(L2, -L1)", "atan2(-L2, L1)")
    for expr, ths in roots.items():
        for t in ths:
            s3, c3 = math.sin(t), math.cos(t)
            val = s3 * L1 + c3 * L2 if "+" in expr else s3 * L1 - c3 * L2
            assert abs(val) < 1e-15
    choices = {
        ("C2", "0"): ("th2", [math.pi / 2, -math.pi / 2]),
        ("S2", "0"): ("th2", [0.0, math.pi]),
        ("S3", "0"): ("th3", [0.0]),
        ("C3", "0"): ("th3", [math.pi / 2, -math.pi / 2]),
        ("C4", "0"): ("th4", [math.pi / 2, -math.pi / 2]),
        ("S4", "0"): ("th4", [0.0, math.pi]),
        ("C4", "1"): ("th4", [0.0]),
        ("C4", "-1"): ("th4", [math.pi]),
        ("S4", "L1/L2"): ("th4", [math.asin(L1 / L2), math.pi - math.asin(L1 / L2)]),
        ("C5", "0"): ("th5", [math.pi / 2, -math.pi / 2]),
        ("S5", "0"): ("th5", [0.0, math.pi]),
    }
    out = []
    for row in SINGULAR_POSES:
        for _ in range(n_per_row):
            q = {
                "d1": rng.uniform(0, 2),
                "th2": rng.uniform(-3, 3),
                "th3": rng.uniform(-1.4, 2),
                "th4": rng.uniform(-3, 1.1),
                "th5": rng.uniform(-3, 3),
                "th6": rng.uniform(-3, 3),
            }
            c34 = None
            for cond in row:
                if cond[0] == "C34":
                    c34 = True
                    continue
                if cond[0] in roots:
                    q["th3"] = roots[cond[0]][rng.integers(2)]
                    continue
                var, vals = choices[cond]
                q[var] = vals[rng.integers(len(vals))]
            if c34:  # C34 = 0: θ4 = ±π/2 − θ3
                q["th4"] = rng.choice([math.pi / 2, -math.pi / 2]) - q["th3"]
            out.append([q["d1"], q["th2"], q["th3"], q["th4"], q["th5"], q["th6"]])
    return np.array(out)


def test_determinant_vanishes_on_listed_singular_poses():
    rng = np.random.default_rng(0)
    qs = jnp.asarray(_singular_examples(rng))
    margin = jax.jit(jax.vmap(lambda q: ck.singularity_margin(q, P)))
    on = np.asarray(margin(qs))
    assert np.max(on) < 1e-14
    assert bool(np.all(np.asarray(jax.vmap(lambda q: ck.is_singular(q, P))(qs))))
    # Not near-by: perturb the constrained angles by 1e-3 rad; the margin grows linearly
    # (≥ 1e-9 relative) for the generic direction, i.e. the zeros are isolated.
    pert = qs + 1e-3 * jnp.asarray(rng.choice([-1.0, 1.0], size=qs.shape)) * jnp.array([0, 1, 1, 1, 1, 0.0])
    off = np.asarray(margin(pert))
    assert np.min(off) > 1e-9, np.min(off)


def test_joint_limit_sampling():
    q = np.asarray(ck.sample_q(jax.random.PRNGKey(3), (20000,)))
    lo = np.array([JOINT_LIMITS[n][0] for n in JOINT_NAMES])
    hi = np.array([JOINT_LIMITS[n][1] for n in JOINT_NAMES])
    assert q.shape == (20000, 6)
    assert np.all(q >= lo) and np.all(q <= hi)
    assert bool(np.all(np.asarray(ck.within_limits(jnp.asarray(q)))))
    # uniform: mean and spread of each coordinate (5 sigma of the sample mean)
    u = (q - lo) / (hi - lo)
    assert np.all(np.abs(u.mean(0) - 0.5) < 5 * math.sqrt(1 / 12 / 20000))
    assert np.all(u.min(0) < 1e-3) and np.all(u.max(0) > 1 - 1e-3)
    np.testing.assert_allclose(lo[2:4], np.deg2rad([-84.0, -178.0]))
    np.testing.assert_allclose(hi[2:4], np.deg2rad([116.0, 66.0]))
    assert not bool(ck.within_limits(jnp.array([0.0, 0, 0, 1.2, 0, 0])))  # θ4 > 66°


def test_bad_input():
    with pytest.raises(InputError):
        ck.forward_kinematics(jnp.zeros(5), P)
    with pytest.raises(ParameterError):
        ck.forward_kinematics(jnp.zeros(6), {"L1": 0.35})
