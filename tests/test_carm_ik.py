"""C-Arm inverse kinematics: the thesis's Chapter 3 method and dynamo's generic solver.

Oracle: the forward kinematics (itself checked against eq 2.3 and a PoE model in
test_carm_kinematics.py): every IK answer is pushed back through FK.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dynamo import solve_ik
from dynamo._ik import pose_errors
from dynamo.errors import InputError
from dynamo.experiments.carm_ik import make_carm_dls_solver
from dynamo.systems import carm_ik
from dynamo.systems import carm_kinematics as ck
from dynamo.systems.carm_params import PUBLISHED_PARAMS as P

fk_batch = jax.jit(jax.vmap(lambda q: ck.forward_kinematics(q, P)))
errors_batch = jax.jit(jax.vmap(pose_errors))


def _unreachable():
    """Two poses out of reach: 2 m sideways of the rail, and beyond its head end."""
    T = np.tile(np.eye(4), (2, 1, 1))
    T[0, :3, 3] = [2.0, 0.0, 1.0]
    T[1, :3, 3] = [0.2, -0.2, 3.5]
    return T


@pytest.fixture(scope="module")
def cases():
    """Validation-style points (d1 on the 10 mm grid): 24 with S5 != 0, 8 with S5 = 0."""
    rng = np.random.default_rng(1)
    q = np.array(ck.sample_q(jax.random.PRNGKey(11), (32,)))
    q[:, 0] = rng.integers(10, 190, 32) * 0.010
    q[:, 2:4] = np.clip(q[:, 2:4], np.radians([-80, -170]), np.radians([110, 60]))
    q[24:, 4] = rng.choice([0.0, math.pi], 8)  # S5 = 0
    q[24:, 1] = rng.uniform(-1.2, 1.2, 8)  # keep away from C2 = 0 (a continuum of d1)
    T = np.asarray(fk_batch(jnp.asarray(q)))
    return q, np.concatenate([T, _unreachable()])


@pytest.fixture(scope="module")
def thesis_result(cases):
    _, T = cases
    return carm_ik.solve_batch(jnp.asarray(T), P, batch_size=34, chunk=34)


def test_candidates_contain_the_true_solution(cases):
    # At the true d1 one closed-form candidate (Tables 3.1 / 3.2) IS the joint vector.
    q, T = cases
    cand = jax.jit(jax.vmap(lambda d, t: carm_ik.closed_form_candidates(d, t, P)))(
        jnp.asarray(q[:, 0]), jnp.asarray(T[:32])
    )
    d = np.abs(np.asarray(cand) - q[:, None, :])
    d[..., 1:] = np.abs((d[..., 1:] + np.pi) % (2 * np.pi) - np.pi)
    worst = d.max(-1)  # (32, 8)
    assert np.max(worst[:24, :4].min(1)) < 1e-9  # S5 != 0: a Table 3.1 candidate
    # S5 = 0: θ3+θ4±θ6 is all that matters for the pose; compare poses of Table 3.2 rows
    Tc = np.asarray(jax.vmap(fk_batch)(cand[24:, 4:]))
    err = np.abs(Tc - T[24:32, None]).max((-1, -2))
    assert np.max(err.min(1)) < 1e-12


def test_thesis_round_trip_and_branches(cases, thesis_result):
    q, T = cases
    r = thesis_result
    assert bool(np.all(np.asarray(r.success)[:32]))
    assert np.max(np.asarray(r.best_J)[:32]) < carm_ik.J_THRESHOLD
    dp, dth = errors_batch(fk_batch(r.best_q[:32]), jnp.asarray(T[:32]))
    assert np.max(np.asarray(dp)) < 1e-8 and np.max(np.asarray(dth)) < 1e-8
    branch = np.asarray(r.best_branch)[:32]
    assert np.all(branch[:24] == carm_ik.BRANCH_S5_NONZERO)
    assert np.all(branch[24:] == carm_ik.BRANCH_S5_ZERO)


def test_thesis_unreachable_flagged_and_limits(thesis_result):
    r = thesis_result
    assert not np.any(np.asarray(r.success)[32:])
    assert not np.any(np.asarray(r.reachable)[32:])
    assert np.all(np.isinf(np.asarray(r.best_J)[32:]))
    J = np.asarray(r.J)[:32]
    qs = np.asarray(r.q)[:32]
    finite = np.isfinite(J)
    assert np.all(np.asarray(ck.within_limits(jnp.asarray(qs[finite]), atol=1e-12)))


def test_thesis_error_metric():
    # J = 0 for identical poses, also at β = 0 where α, γ alone are noise (eq 3.24).
    T0 = ck.forward_kinematics(jnp.zeros(6), P)  # zero pose: β = 0 exactly
    Tn = T0.at[0, 2].set(1e-17).at[2, 0].set(-1e-17)
    J, Jp, Jo = carm_ik.thesis_error(Tn, T0)
    assert float(J) < 1e-12
    # 1e-3 rad about Z_B at β = 0 is a pure γ error of 1e-3 rad.
    c, s = math.cos(1e-3), math.sin(1e-3)
    Rz = jnp.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    J, Jp, Jo = carm_ik.thesis_error(T0.at[:3, :3].set(Rz @ T0[:3, :3]), T0)
    assert abs(float(Jo) - 1e-3) < 1e-12 and abs(float(J) - 0.1) < 1e-9
    # 1 mm of position only: J = 1 (thesis units)
    J, Jp, Jo = carm_ik.thesis_error(T0.at[0, 3].add(1e-3), T0)
    assert abs(float(J) - 1.0) < 1e-9


def test_eq_3_16b_printed_form_is_wrong(cases):
    # Erratum: (3.16b) must read (L1 - S4 L2) S3 + (C4 L2) C3 = C2 Px + S2 (Pz - d1).
    q, T = cases
    L1, L2 = P["L1"], P["L2"]
    d1, t2, t3, t4 = q[:24, 0], q[:24, 1], q[:24, 2], q[:24, 3]
    Px, Pz = T[:24, 0, 3], T[:24, 2, 3]
    rhs = np.cos(t2) * Px + np.sin(t2) * (Pz - d1)
    a, b = L1 - np.sin(t4) * L2, np.cos(t4) * L2
    corrected = a * np.sin(t3) + b * np.cos(t3)
    printed = a * np.cos(t3) + b * np.sin(t3)
    assert np.max(np.abs(corrected - rhs)) < 1e-14
    assert np.max(np.abs(printed - rhs)) > 0.05


@pytest.fixture(scope="module")
def dls_solver():
    # restarts with the first pass's static settings and shape: one compilation only
    return make_carm_dls_solver(
        jacobian="autodiff", restarts=3, restart_seeds=4, restart_iterations=8, restart_chunk=64, chunk=64
    )


def test_dls_round_trip_limits_and_unreachable(dls_solver):
    q = ck.sample_q(jax.random.PRNGKey(5), (62,))
    T = jnp.concatenate([fk_batch(q), jnp.asarray(_unreachable())])
    r = dls_solver(T, jax.random.PRNGKey(0))
    ok = np.asarray(r.success)
    assert ok[:62].mean() >= 60 / 62  # random targets: ≥ 99.9 % over 10⁴ in the benchmark
    dp, dth = errors_batch(fk_batch(r.q), T)
    assert np.max(np.asarray(dp)[:62][ok[:62]]) <= 1e-8
    assert np.max(np.asarray(dth)[:62][ok[:62]]) <= 1e-8
    np.testing.assert_allclose(np.asarray(dp), np.asarray(r.position_error), atol=1e-15)
    # unreachable: flagged, with the (large, finite) best residual and an in-limit q
    assert not np.any(ok[62:])
    assert np.all(np.isfinite(np.asarray(r.cost)[62:])) and np.all(np.asarray(r.position_error)[62:] > 0.1)
    assert bool(np.all(np.asarray(ck.within_limits(r.q))))


def test_generic_solver_other_robot_and_bad_input():
    # Robot-agnostic: a planar 2R arm (in-plane targets; 1 rad ~ 1 m).
    def fk2(q):
        c1, s1 = jnp.cos(q[0]), jnp.sin(q[0])
        c12, s12 = jnp.cos(q[0] + q[1]), jnp.sin(q[0] + q[1])
        T = jnp.eye(4, dtype=q.dtype)
        T = T.at[:2, :2].set(jnp.array([[c12, -s12], [s12, c12]]))
        return T.at[:2, 3].set(jnp.array([c1 + c12, s1 + s12]))

    lo, hi = np.array([-np.pi, -2.5]), np.array([np.pi, 2.5])
    q = jnp.array([[0.3, 1.0], [-2.0, -0.7], [3.0, 2.4]])
    T = jax.vmap(fk2)(q)
    r = solve_ik(
        fk2,
        T,
        lo,
        hi,
        n_seeds=2,
        n_candidates=64,
        restarts=2,
        restart_seeds=2,
        restart_iterations=8,
        restart_chunk=3,
        chunk=3,
    )
    assert bool(np.all(np.asarray(r.success)))
    assert np.all(np.asarray(r.q) >= lo) and np.all(np.asarray(r.q) <= hi)
    with pytest.raises(InputError):
        solve_ik(fk2, T[0], lo, hi)
    with pytest.raises(InputError):
        solve_ik(fk2, T, hi, lo)


def test_dls_geometric_jacobian_path_matches_autodiff_path(dls_solver):
    # joint_frames: the geometric Jacobian of the link frames replaces jax.jacfwd of FK;
    # it is the same Jacobian (test_kinematics checks it against autodiff), so from the
    # same seeds both solvers walk the same LM path.
    geo = make_carm_dls_solver(restarts=3, restart_seeds=4, restart_iterations=8, restart_chunk=64, chunk=64)
    q = ck.sample_q(jax.random.PRNGKey(5), (62,))
    T = jnp.concatenate([fk_batch(q), jnp.asarray(_unreachable())])
    ra, rg = dls_solver(T, jax.random.PRNGKey(0)), geo(T, jax.random.PRNGKey(0))
    ok = np.asarray(rg.success)
    np.testing.assert_array_equal(ok, np.asarray(ra.success))
    assert ok[:62].mean() >= 60 / 62 and not np.any(ok[62:])
    dp, dth = errors_batch(fk_batch(rg.q), T)
    assert np.max(np.asarray(dp)[ok]) <= 1e-8 and np.max(np.asarray(dth)[ok]) <= 1e-8
    np.testing.assert_allclose(np.asarray(rg.cost)[62:], np.asarray(ra.cost)[62:], rtol=1e-9)
    assert bool(np.all(np.asarray(ck.within_limits(rg.q))))
    rounds = geo.last_rounds  # (targets, chunks) per stage: the two unreachable always restart
    assert rounds[0] == (64, 1) and all(r[0] >= 2 for r in rounds[1:]) and len(rounds) == 4
    with pytest.raises(InputError):
        make_carm_dls_solver(jacobian="autodiff", joint_frames=lambda q: ck.link_transforms(q, P))
    with pytest.raises(InputError, match="jacobian"):
        make_carm_dls_solver(jacobian="numeric")
