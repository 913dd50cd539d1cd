"""Removable singularities and edge cases: finite values and finite (checked) gradients where
the mathematics is finite, a clear error or flag where it is not.

* Continuum at zero curvature κ = 0 (and |κ| ≤ 1e-3): covered in tests/test_continuum.py
  (``test_near_zero_curvature_*``: values and ∂M/∂q against 120-digit mpmath, gradients
  against finite differences, the straight-section formula at κ = 0); not repeated here.
* C-Arm at wrist and arm singular poses (Section 2.2.5): the kinematic singularity is
  flagged (``singularity_margin`` = 0, ``is_singular``, J loses rank) while the dynamics
  (a Lagrangian knows no kinematic singularity) stay finite with correct gradients.
* flexpar at its drive singularity (links 4, 5 aligned) and IK singularities (a leg
  stretched): flagged by ``singularity_margin`` / ``check_not_singular``; the controller
  refuses such poses (``check_pose``: SingularityError); the open-tree dynamics and the
  constrained (Lagrange-multiplier) dynamics remain finite there, since A keeps full rank.
* PHANToM at its workspace boundary: the corners of the sampled joint box and the
  linkage's stretched and folded limits (dynamics finite, gradients checked); at the
  Cartesian reach boundary the IK is finite but its derivative is not, so
  ``ik_reachability`` flags it (|c| = 1; > 1 beyond reach).
* Zero velocities (C = 0 exactly, bias = G, gradients checked at q̇ = 0) and very large
  velocities (×10³ and ×10⁶ the sampled scale: every identity still holds to 1e-12;
  at 1e160 rad/s the bias overflows and a rollout raises NonFiniteStateError).

The dynamics checks run through the programs compiled once per process in
tests/_dynamics_kit.py (shared with tests/test_properties.py).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dynamo
from _dynamics_kit import BATCH, NAMES, VARIANTS, check_residuals, grad_check, job, record, sampler, scale, spec, start
from dynamo.errors import NonFiniteStateError
from dynamo.systems import carm_kinematics as ck
from dynamo.systems import flexpar as fp
from dynamo import flexpar_control as fc
from dynamo.systems import phantom as phantom_model


@pytest.fixture(scope="module", autouse=True)
def _compile_ahead():
    start("invariants", "grads")


def residuals(name, q, qd_scale=1.0, seed=0):
    """Every invariant at the BATCH states ``q`` with drawn q̇, q̈, u (q̇ times ``qd_scale``)."""
    _, damped, _ = VARIANTS[name]
    sp, n, m = spec(name), damped.n_dof, damped.n_inputs
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(seed), 3)
    qd = qd_scale * scale(sp.qd, n) * jax.random.uniform(k1, (BATCH, n), minval=-1, maxval=1)
    qdd = scale(sp.qdd, n) * jax.random.uniform(k2, (BATCH, n), minval=-1, maxval=1)
    u = sp.u * jax.random.uniform(k3, (BATCH, m), minval=-1, maxval=1)
    return check_residuals(name, job("invariants", name)(jnp.asarray(q), qd, qdd, u))


def grads_at(name, q, qd):
    job("grads", name)  # the programs are compiled
    for i in range(q.shape[0]):
        grad_check(name, q[i], qd[i])


# ------------------------------------------------------------------------------ C-Arm
def carm_singular_poses():
    """Joint vectors (inside the joint limits) on rows of SINGULAR_POSES: wrist rows (C4 = 0 or
    C34 = 0 with S5 = 0) and arm rows (C2 = 0 with S3 = 0, S3 = 0 with C5 = 0)."""
    deg = math.pi / 180
    return jnp.array(
        [
            [0.5, 0.7, 0.4, -90 * deg, 0.0, 0.3],  # C4 = 0, S5 = 0 (wrist)
            [1.2, -1.0, 30 * deg, -120 * deg, math.pi, -2.0],  # C34 = 0, S5 = 0 (wrist)
            [0.9, math.pi / 2, 0.0, -0.5, 1.1, 0.4],  # C2 = 0, S3 = 0
            [0.2, 0.3, 0.0, -1.5, math.pi / 2, 2.5],  # S3 = 0, C5 = 0
        ]
    )


@pytest.fixture(scope="module")
def carm_poses():
    P = VARIANTS["carm"][0].check_params()
    q = carm_singular_poses()
    assert bool(jnp.all(ck.within_limits(q)))
    near = q + 1e-6 * jnp.array([0.0, 1.0, -1.0, 1.0, 1.0, 0.0])
    f = jax.jit(
        jax.vmap(
            lambda x: (
                ck.singularity_margin(x, P),
                ck.is_singular(x, P),
                jnp.linalg.svd(ck.jacobian(x, P), compute_uv=False),
            )
        )
    )
    return q, near, f(q), f(near)


def test_carm_singular_poses_are_flagged(carm_poses):
    _, _, (margin, singular, sv), (margin_near, singular_near, sv_near) = carm_poses
    assert np.all(np.asarray(margin) < 1e-14) and np.all(np.asarray(singular))
    sv, sv_near = np.asarray(sv), np.asarray(sv_near)
    assert np.all(np.isfinite(sv)) and np.all(sv[:, -1] / sv[:, 0] < 1e-14)  # J loses one rank
    assert np.all(sv[:, -2] / sv[:, 0] > 1e-3)  # ... only one
    # 1e-6 rad away: not flagged, J finite and invertible, the margin grows linearly
    assert not np.any(np.asarray(singular_near)) and np.all(np.isfinite(sv_near))
    assert np.all((np.asarray(margin_near) > 1e-9) & (np.asarray(margin_near) < 1e-4))
    record("carm", "edge: singular-pose margin (max)", float(np.max(margin)))


def test_carm_dynamics_at_singular_poses(carm_poses):
    q, near, _, _ = carm_poses
    residuals("carm", q)
    residuals("carm", near)
    qd = scale(spec("carm").qd, 6) * 0.5 * jnp.ones((BATCH, 6))
    grads_at("carm", q[:2], qd[:2])  # the wrist rows


# ---------------------------------------------------------------------------- flexpar
FP = fp.SYSTEM.check_params()


def _bisect(f, lo, hi, n=200):
    assert f(lo) * f(hi) < 0
    for _ in range(n):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(lo) * f(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def flexpar_singular_configurations():
    """Assembled configurations (8,) at the drive singularity (|D − E| = L4 + L5: links 4 and
    5 aligned) and at the two IK singularities (θ3 = 0: leg 1 stretched; θ4 = 0: leg 2)."""
    t1, t3 = 2.2, -1.2
    E = np.asarray(fp.joint_points(jnp.array([t1, 0.0, t3, 0.0, 0.0]), FP)["E"])
    reach = lambda t2: np.hypot(FP["d0"] + np.cos(t2) - E[0], np.sin(t2) - E[1]) - 2.5  # noqa: E731
    towards_E = math.atan2(E[1], E[0] - FP["d0"])  # D nearest to E there (|D − E| < 2.5)
    drive = fp.forward_kinematics(jnp.array([t1, _bisect(reach, 0.0, towards_E), t3]), FP)
    leg1 = fp.forward_kinematics(jnp.array([1.8, 2.0, 0.0]), FP)
    # leg 2 stretched: a platform angle σ that puts F at |F − B| = L2 + L4 (θ4 = 0 by the IK)
    E2 = np.asarray(fp.joint_points(jnp.array([2.0, 0.0, -1.0, 0.0, 0.0]), FP)["E"])
    gap = lambda s: np.hypot(E2[0] + FP["L5"] * np.cos(s) - FP["d0"], E2[1] + FP["L5"] * np.sin(s)) - 2.0  # noqa: E731
    sigma = _bisect(gap, -1.5, 0.5)
    x = jnp.asarray(E2) + FP["d5"] * jnp.array([math.cos(sigma + FP["alpha"]), math.sin(sigma + FP["alpha"])])
    leg2 = fp.inverse_kinematics(jnp.array([x[0], x[1], sigma]), FP)
    theta = jnp.stack([drive, leg1, leg2])
    return jnp.concatenate([theta, theta[:, :3]], axis=1)  # relaxed drives (φ = θ_a)


@pytest.fixture(scope="module")
def flexpar_poses():
    q = flexpar_singular_configurations()
    margins = jax.vmap(lambda x: fp.singularity_margin(x, FP))(q)
    return q, {k: np.asarray(v) for k, v in margins.items()}


@pytest.mark.parametrize("i, condition", [(0, "drive"), (1, "ik_leg1"), (2, "ik_leg2")])
def test_flexpar_singularities_are_flagged(flexpar_poses, i, condition):
    q, margins = flexpar_poses
    assert float(jnp.max(jnp.abs(fp.constraints(q[i], FP)))) < 1e-9  # assembled
    assert margins[condition][i] < 1e-7, margins
    with pytest.raises(fp.SingularityError, match=condition):
        fp.check_not_singular(q[i], FP)
    # the controller refuses the pose instead of returning NaN torques
    with pytest.raises(fp.SingularityError, match=rf"pose x = \(.*\) is at the {condition} singularity"):
        fc.check_pose(fp.task_coordinates(q[i, :5], FP), FP)
    record("flexpar", f"edge: {condition} margin at its singular pose", margins[condition][i])


def test_flexpar_dynamics_finite_at_singularities(flexpar_poses):
    """Tree and constrained dynamics at the singular configurations (padded to the batch with
    the thesis's start): every identity of tests/test_properties.py holds, A has full rank."""
    q, _ = flexpar_poses
    start = jnp.concatenate([fp.initial_configuration(FP), fp.initial_configuration(FP)[:3]])
    batch = jnp.concatenate([q, start[None]])
    out = residuals("flexpar", batch)
    assert np.all(out["closed: A qdd = -Adot qd"] <= 1e-12)
    A = jax.vmap(lambda x: jax.jacfwd(fp.constraints)(x, FP))(q)
    sv = np.asarray(jnp.linalg.svd(A, compute_uv=False))
    assert np.all(sv[:, -1] / sv[:, 0] > 1e-2), sv  # the multipliers stay well posed
    qd = 0.5 * jnp.ones((3, 8))
    grads_at("flexpar", q[:1], qd[:1])  # drive singularity


# ---------------------------------------------------------------------------- PHANToM
PH = phantom_model.SYSTEM.check_params()


def phantom_boundary_poses():
    """Corners of the sampled joint box (θ1 = ±1, θ2 ∈ {−0.3, 1.2}, θ3 − θ2 = ±1.2) and the
    linkage's folded / stretched limits α = θ3 − θ2 + π/2 ∈ {0, π} (beyond the box)."""
    return jnp.array(
        [
            [1.0, -0.3, -1.5],
            [-1.0, 1.2, 2.4],
            [0.4, 0.5, 0.5 - math.pi / 2],  # α = 0: folded
            [-0.4, 0.5, 0.5 + math.pi / 2],  # α = π: stretched
        ]
    )


def test_phantom_dynamics_at_the_workspace_boundary():
    q = phantom_boundary_poses()
    residuals("phantom", q)
    qd = scale(spec("phantom").qd, 3) * jnp.array([0.3, -0.5, 0.8])
    grads_at("phantom", q, jnp.broadcast_to(qd, q.shape))


def test_phantom_reach_boundary_is_flagged():
    """At the stretched pose the IK cosine is −1 (flagged), the IK value is finite and right,
    its derivative is not finite; beyond reach |c| > 1 and the IK returns the stretched pose."""
    q = jnp.array([-0.4, 0.5, 0.5 + math.pi / 2])
    tip = phantom_model.forward_kinematics(q, PH)[:3, 3]
    reach = np.asarray(phantom_model.ik_reachability(tip, PH))
    assert abs(reach[1] + 1.0) < 1e-12 and abs(reach[0]) <= 1.0 + 1e-12
    q_ik = phantom_model.inverse_kinematics(tip, PH)
    assert float(jnp.max(jnp.abs(phantom_model.forward_kinematics(q_ik, PH)[:3, 3] - tip))) < 1e-6
    J = np.asarray(jax.jacfwd(lambda x: phantom_model.inverse_kinematics(x, PH))(tip))
    assert not np.all(np.isfinite(J))  # the math is infinite here (arccos' at -1)
    inside = phantom_model.forward_kinematics(phantom_boundary_poses()[0], PH)[:3, 3]
    assert np.all(np.abs(np.asarray(phantom_model.ik_reachability(inside, PH))) < 1.0)
    J_in = np.asarray(jax.jacfwd(lambda x: phantom_model.inverse_kinematics(x, PH))(inside))
    assert np.all(np.isfinite(J_in)) and np.max(np.abs(J_in)) < 1e3
    beyond = tip + 0.05 * tip / jnp.linalg.norm(tip)
    assert float(jnp.max(jnp.abs(phantom_model.ik_reachability(beyond, PH)))) > 1.0
    assert np.all(np.isfinite(np.asarray(phantom_model.inverse_kinematics(beyond, PH))))


# ----------------------------------------------------------------------- velocities
@pytest.mark.parametrize("name", NAMES)
def test_zero_velocity(name):
    """q̇ = 0: C = 0 exactly, bias = G, power and dissipation 0; gradients checked there."""
    q = sampler(name)(jax.random.PRNGKey(3))
    out = residuals(name, q, qd_scale=0.0)
    assert np.all(out["C at qd = 0 (abs)"] == 0.0)
    grads_at(name, q[:1], jnp.zeros((1, q.shape[1])))


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("factor", [1e3, 1e6])
def test_large_velocity(name, factor):
    """Velocities 10³ and 10⁶ times the sampled scale: the identities are homogeneous in q̇,
    so they hold to the same relative 1e-12; everything finite; gradients checked at 10³."""
    q = sampler(name)(jax.random.PRNGKey(4))
    out = residuals(name, q, qd_scale=factor, seed=1)
    record(name, f"edge: power balance at qd x{factor:g}", out["power balance"].max())
    if factor == 1e3:
        _, damped, _ = VARIANTS[name]
        grads_at(name, q[:1], factor * scale(spec(name).qd, damped.n_dof)[None] * 0.5)


def test_overflowing_velocity_raises_in_a_rollout():
    """At 1e160 rad/s the bias (∝ q̇²) overflows float64: the one-state methods return inf
    (IEEE's flag), a rollout raises NonFiniteStateError naming the step and batch element."""
    s = VARIANTS["phantom"][0]
    q = s.sample_q(jax.random.PRNGKey(5), (2,))
    qd = jnp.array([[0.1, 0.2, 0.3], [1e160, 0.0, 1e160]])
    zeros = jnp.zeros((BATCH, 3))
    out = job("invariants", "phantom")(jnp.concatenate([q, q]), jnp.concatenate([qd, qd]), zeros, zeros)
    assert not np.isfinite(np.asarray(out["bias = C qd + G"])[1])  # inf - inf: not a silent number
    with pytest.raises(
        NonFiniteStateError,
        match=r"phantom rollout produced its first non-finite state at step 1 "
        r"in batch element 1",
    ):
        dynamo.simulate(s, q, qd, dt=1e-3, steps=2)
