"""dynamo.fast: every fast path against the straightforward engine path, float64, CPU.

Fast forms: "jacobian" (M in Jacobian form, Newton–Euler bias from forward JVPs; serial
arms) and "aba" (articulated-body algorithm for q̈, Newton–Euler and CRBA for τ, bias and M; rigid trees), in both layouts
(vmapped batch-first and batch-last broadcast), "linearized" (any
Lagrangian; PHANToM and C-Arm), the unrolled Cholesky, and unrolled RK4 stages. The
reference is form="engine" (jax Hessian-style M, JVP bias, LAPACK Cholesky, scanned RK4 —
the same numbers as dynamo.simulate, which is checked too). Relative errors ≤ 1e-12.
"""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.scipy.linalg import cho_factor, cho_solve

from dynamo._core.fastdyn import cholesky_solve
import dynamo
from dynamo import errors, fast, systems
from dynamo.systems import serial_arm

REL = 1e-12
ARM6 = os.path.join(os.path.dirname(os.path.dirname(__file__)), "benchmarks", "models", "arm6.xml")
B = 6

TRIG_FORMS = ("trigonometric", "trigonometric_compact")


def _rel(a, ref):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(ref))) / np.max(np.abs(np.asarray(ref))))


@pytest.fixture(scope="module")
def arm6():
    return serial_arm.from_mjcf(ARM6)


@pytest.fixture(scope="module", params=["arm6", "arm12"])
def arm_case(request, arm6):
    arm = arm6 if request.param == "arm6" else serial_arm.generate(12, seed=5)
    rng = np.random.default_rng(1)
    n = arm.n_dof
    q, qd, u = (jnp.asarray(rng.uniform(-2, 2, (B, n))) for _ in range(3))
    M, b = fast.dynamics(arm, q, qd, form="engine")
    qdd = fast.forward_dynamics(arm, q, qd, u, form="engine")
    return arm, q, qd, u, M, b, qdd


def test_jacobian_form_batch_first(arm_case):
    arm, q, qd, u, M, b, qdd = arm_case
    M1, b1 = fast.dynamics(arm, q, qd, form="jacobian")
    assert _rel(M1, M) <= REL and _rel(b1, b) <= REL
    assert _rel(fast.forward_dynamics(arm, q, qd, u, form="jacobian"), qdd) <= REL


def test_jacobian_form_batch_last(arm_case):
    arm, q, qd, u, M, b, qdd = arm_case
    M2, b2 = fast.dynamics(arm, q.T, qd.T, form="jacobian", layout="batch_last")
    assert M2.shape == (arm.n_dof, arm.n_dof, B)
    assert _rel(jnp.moveaxis(M2, -1, 0), M) <= REL and _rel(b2.T, b) <= REL
    qdd2 = fast.forward_dynamics(arm, q.T, qd.T, u.T, form="jacobian", layout="batch_last")
    assert _rel(qdd2.T, qdd) <= REL


def test_jacobian_form_one_state(arm_case):
    arm, q, qd, u, M, b, qdd = arm_case
    M1, b1 = fast.dynamics(arm, q[0], qd[0], form="jacobian")
    assert _rel(M1, M[0]) <= REL and _rel(b1, b[0]) <= REL


def test_articulated_body_form(arm_case):
    """q̈ by the articulated-body algorithm (no M, no factorization) in both layouts and for
    one state, against the engine's M⁻¹ (u − b)."""
    arm, q, qd, u, M, b, qdd = arm_case
    assert _rel(fast.forward_dynamics(arm, q, qd, u, form="aba"), qdd) <= REL
    assert _rel(fast.forward_dynamics(arm, q, qd, u), qdd) <= REL  # auto = aba for q̈ of a SerialArm
    qdd2 = fast.forward_dynamics(arm, q.T, qd.T, u.T, form="aba", layout="batch_last")
    assert qdd2.shape == (arm.n_dof, B) and _rel(qdd2.T, qdd) <= REL
    assert _rel(fast.forward_dynamics(arm, q[0], qd[0], u[0], form="aba"), qdd[0]) <= REL
    # M by the composite-rigid-body algorithm, the bias by Newton–Euler
    M3, b3 = fast.dynamics(arm, q.T, qd.T, form="aba", layout="batch_last")
    assert _rel(jnp.moveaxis(M3, -1, 0), M) <= REL and _rel(b3.T, b) <= REL


@pytest.mark.parametrize("name", ["phantom", "carm"])
def test_linearized_form(name):
    """q̈ (which needs both M and the bias) of the linearized form vs the engine."""
    s = systems.load(name)
    rng = np.random.default_rng(2)
    q = s.sample_q(jax.random.PRNGKey(4), (B,))
    qd, u = jnp.asarray(rng.uniform(-1, 1, (B, s.n_dof))), jnp.asarray(rng.uniform(-1, 1, (B, s.n_inputs)))
    ref = fast.forward_dynamics(s, q, qd, u, form="engine")
    assert _rel(fast.forward_dynamics(s, q, qd, u, form="linearized"), ref) <= REL


def test_inverse_dynamics_every_form():
    """fast.inverse_dynamics (and its one-state function) = System.inverse_dynamics (the
    engine's M q̈ + b − passive force) for the PHANToM and a damped double pendulum, every
    Lagrangian form and both layouts; and it inverts forward_dynamics."""
    damped = dynamo.System(
        "damped_double_pendulum",
        ("a", "b"),
        lambda q, qd, p: (
            0.5 * p["m"] * (qd[0] ** 2 + 0.5 * (qd[0] + qd[1]) ** 2 + jnp.cos(q[1]) * qd[0] * (qd[0] + qd[1]))
            + p["m"] * 9.81 * (jnp.cos(q[0]) + 0.5 * jnp.cos(q[0] + q[1]))
        ),
        {"m": 1.2, "c": 0.3},
        force=lambda q, qd, p: -p["c"] * qd,
    )
    rng = np.random.default_rng(7)
    for s in (systems.load("phantom"), damped):
        n = s.n_dof
        q, qd, qdd = (jnp.asarray(rng.uniform(-1, 1, (B, n))) for _ in range(3))
        ref = jax.vmap(s.inverse_dynamics)(q, qd, qdd)
        for form in ("auto", "engine", "linearized", "trigonometric", "trigonometric_compact"):
            assert _rel(fast.inverse_dynamics(s, q, qd, qdd, form=form), ref) <= REL, (s.name, form)
        for form in TRIG_FORMS:
            got = fast.inverse_dynamics(s, q.T, qd.T, qdd.T, form=form, layout="batch_last")
            assert got.shape == (n, B) and _rel(got.T, ref) <= REL, (s.name, form)
        tau = jax.jit(fast.inverse_dynamics_function(s))
        assert _rel(tau(q[0], qd[0], qdd[0]), ref[0]) <= REL
        back = fast.forward_dynamics(s, q, qd, ref, form="engine")
        assert _rel(back, qdd) <= 1e-10  # through M⁻¹: the condition number of M
    with pytest.raises(errors.InputError, match=r"qdd must have shape \(3,\) or \(\.\.\., 3\)"):
        fast.inverse_dynamics(systems.load("phantom"), jnp.zeros(3), jnp.zeros(3), jnp.zeros(2))


def test_batch_last_with_a_passive_force_written_for_one_state():
    """A passive force written for one state (``qd @ D.T``, a matrix product that would mix
    the states of a broadcast (n, B) stack with B = n): the Lagrangian forms vmap it in the
    batch_last layout, so q̈, τ and a rollout equal the batch_first ones."""
    D = jnp.asarray([[0.3, 0.1], [-0.2, 0.4]])
    coupled = dynamo.System(
        "coupled_damping_pendulum",
        ("a", "b"),
        lambda q, qd, p: (
            0.5 * p["m"] * (qd[0] ** 2 + 0.5 * (qd[0] + qd[1]) ** 2 + jnp.cos(q[1]) * qd[0] * (qd[0] + qd[1]))
            + p["m"] * 9.81 * (jnp.cos(q[0]) + 0.5 * jnp.cos(q[0] + q[1]))
        ),
        {"m": 1.2},
        force=lambda q, qd, p: -(qd @ D.T),
    )
    rng = np.random.default_rng(12)
    q, qd, u = (jnp.asarray(rng.uniform(-1, 1, (2, 2))) for _ in range(3))  # B = n = 2
    ref = jax.vmap(coupled.forward_dynamics)(q, qd, u)
    for form in ("linearized", *TRIG_FORMS):
        assert _rel(fast.forward_dynamics(coupled, q, qd, u, form=form), ref) <= REL, form
        assert _rel(fast.forward_dynamics(coupled, q.T, qd.T, u.T, form=form, layout="batch_last").T, ref) <= REL, form
        tau = fast.inverse_dynamics(coupled, q.T, qd.T, ref.T, form=form, layout="batch_last").T
        assert _rel(tau, u) <= 1e-10, form
        first = fast.rollout(coupled, q, qd, dt=1e-3, steps=5, form=form)
        last = fast.rollout(coupled, q.T, qd.T, dt=1e-3, steps=5, form=form, layout="batch_last")
        assert all(_rel(b.T, a) <= REL for a, b in zip(first, last)), form


def test_published_and_explicit_parameters():
    """params=None (the published values, prepared once and cached) and the same values
    given explicitly (checked and converted per call, as NumPy) run the same program: equal
    results; other values give the engine's dynamics at those values, and do not disturb
    the cached default; float32 states keep float32 parameters."""
    s = systems.load("phantom")
    rng = np.random.default_rng(11)
    q, qd, u = (jnp.asarray(rng.uniform(-1, 1, (B, 3))) for _ in range(3))
    heavier = {**s.params, "mbe": 2.0 * s.params["mbe"], "l2": 1.1 * s.params["l2"]}
    ref_heavy = fast.forward_dynamics(s, q, qd, u, heavier, form="engine")
    for form in ("engine", "linearized", *TRIG_FORMS):
        default = fast.forward_dynamics(s, q, qd, u, form=form)
        assert np.array_equal(fast.forward_dynamics(s, q, qd, u, dict(s.params), form=form), default), form
        assert _rel(fast.forward_dynamics(s, q, qd, u, heavier, form=form), ref_heavy) <= REL, form
        assert _rel(default, ref_heavy) > 1e-3  # the parameters matter
        assert np.array_equal(fast.forward_dynamics(s, q, qd, u, form=form), default), form
        low = fast.forward_dynamics(s, *(x.astype(jnp.float32) for x in (q, qd, u)), form=form)
        assert low.dtype == jnp.float32 and _rel(low, default) <= 1e-4, form
    with pytest.raises(errors.ParameterError, match="param 'mbe' of system 'phantom' must be positive"):
        fast.forward_dynamics(s, q, qd, u, {**s.params, "mbe": -1.0})


@pytest.mark.parametrize("n", [1, 2, 5, 12])
def test_unrolled_cholesky(n):
    rng = np.random.default_rng(n)
    A = rng.normal(size=(4, n, n))
    M = jnp.asarray(A @ np.swapaxes(A, 1, 2) + n * np.eye(n))
    r = jnp.asarray(rng.normal(size=(4, n)))
    ref = jax.vmap(lambda a, c: cho_solve(cho_factor(a, lower=True), c))(M, r)
    assert _rel(jax.vmap(cholesky_solve)(M, r), ref) <= REL
    assert _rel(cholesky_solve(jnp.moveaxis(M, 0, -1), r.T).T, ref) <= REL  # batch-last


@pytest.fixture(scope="module")
def rollouts(arm6):
    rng = np.random.default_rng(3)
    q0, qd0 = (jnp.asarray(rng.uniform(-1, 1, (4, 6))) for _ in range(2))
    ref = fast.rollout(arm6, q0, qd0, dt=1e-3, steps=20, form="engine", save=True)
    return q0, qd0, ref


def test_rollout_engine_is_simulate(arm6, rollouts):
    q0, qd0, ref = rollouts
    tr = dynamo.simulate(arm6.system, q0, qd0, dt=1e-3, steps=20, form="engine")
    assert _rel(ref[0], tr.q[:, -1]) <= REL and _rel(ref[1], tr.qd[:, -1]) <= REL
    assert _rel(jnp.swapaxes(ref[2], 0, 1), tr.q[:, 1:]) <= REL


@pytest.mark.parametrize(
    "form, layout, unroll",
    [("jacobian", "batch_first", False), ("jacobian", "batch_last", True), ("aba", "batch_last", False)],
)
def test_fast_rollouts(arm6, rollouts, form, layout, unroll):
    q0, qd0, ref = rollouts
    if layout == "batch_last":
        out = fast.rollout(arm6, q0.T, qd0.T, dt=1e-3, steps=20, form=form, layout=layout, unroll_stages=unroll)
        out = [o.T for o in out]
    else:
        out = fast.rollout(arm6, q0, qd0, dt=1e-3, steps=20, form=form, layout=layout, unroll_stages=unroll)
    assert _rel(out[0], ref[0]) <= REL and _rel(out[1], ref[1]) <= REL


def test_rollout_gradient_matches_engine(arm6):
    """∂/∂params of a rollout loss by the jacobian form (reverse over forward), projected on a
    random direction, vs the engine path's forward-mode derivative along that direction."""
    rng = np.random.default_rng(4)
    x0 = jnp.asarray(rng.uniform(-1, 1, (3, 12)))
    p = {k: jnp.asarray(v) for k, v in arm6.system.params.items()}
    v = {k: jnp.asarray(rng.normal()) for k in p}
    dt = jnp.asarray(1e-3)

    def loss(form):
        roll = fast.rollout_function(arm6, steps=5, form=form)
        return lambda pp: jnp.sum(roll(pp, x0, dt)[0] ** 2)

    g = jax.jit(jax.grad(loss("jacobian")))(p)
    directional = sum(g[k] * v[k] for k in p)
    _, ref = jax.jit(lambda pp, vv: jax.jvp(loss("engine"), (pp,), (vv,)))(p, v)
    assert abs(float(directional - ref)) <= REL * max(abs(float(ref)), 1.0)


def test_explicit_rk_step_unrolled_is_the_scan():
    f = lambda t, x: jnp.stack([x[1], -jnp.sin(x[0]) + 0.1 * t])  # noqa: E731
    x = jnp.array([0.3, -0.2])
    for method in dynamo._simulate.TABLEAUS:
        a = dynamo.explicit_rk_step(f, 0.1, x, 0.01, method)
        b = dynamo.explicit_rk_step(f, 0.1, x, 0.01, method, unroll=True)
        assert _rel(b, a) <= 1e-15


def test_bad_input_is_one_line(arm6):
    s = systems.load("phantom")
    with pytest.raises(errors.InputError, match="form 'jacobian' needs a rigid-body tree"):
        fast.dynamics(s, jnp.zeros(3), jnp.zeros(3), form="jacobian")
    with pytest.raises(errors.InputError, match="form 'aba' needs a rigid-body tree"):
        fast.forward_dynamics(s, jnp.zeros(3), jnp.zeros(3), jnp.zeros(3), form="aba")
    with pytest.raises(errors.InputError, match="form must be one of"):
        fast.dynamics(arm6, jnp.zeros(6), jnp.zeros(6), form="hessian")
    with pytest.raises(errors.InputError, match="layout must be one of"):
        fast.dynamics(arm6, jnp.zeros(6), jnp.zeros(6), layout="soa")
    with pytest.raises(errors.InputError, match=r"shape \(6,\) or \(6, B\) \(batch_last"):
        fast.dynamics(arm6, jnp.zeros((4, 6)), jnp.zeros((4, 6)), layout="batch_last")
    with pytest.raises(errors.InputError, match="steps must be a positive integer"):
        fast.rollout(arm6, jnp.zeros(6), jnp.zeros(6), dt=1e-3, steps=0)


def test_solve_past_the_unrolled_size_takes_trailing_batch_axes():
    """n > UNROLL_MAX goes to LAPACK Cholesky, also for a batch-last stack (n, n, B)."""
    from dynamo._core.fastdyn import UNROLL_MAX, solve

    n = UNROLL_MAX + 2
    rng = np.random.default_rng(5)
    A = rng.normal(size=(3, n, n))
    M = A @ np.swapaxes(A, 1, 2) + n * np.eye(n)
    r = rng.normal(size=(3, n))
    ref = np.linalg.solve(M, r[..., None])[..., 0]
    assert _rel(solve(jnp.moveaxis(jnp.asarray(M), 0, -1), jnp.asarray(r).T).T, ref) <= 1e-13
    assert _rel(solve(jnp.asarray(M[0]), jnp.asarray(r[0])), ref[0]) <= 1e-13
