"""Rollouts: energy conservation, power balance, differentiability, batching, bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dynamo
from dynamo import System
from dynamo.errors import InputError, NonFiniteStateError

DT, STEPS = 1e-4, 10_000


@pytest.fixture(scope="module")
def passive(phantom):
    q0 = phantom.sample_q(jax.random.PRNGKey(0), (4,))
    qd0 = jax.random.uniform(jax.random.PRNGKey(1), (4, 3), minval=-1.5, maxval=1.5)
    return q0, qd0, dynamo.simulate(phantom, q0, qd0, dt=DT, steps=STEPS, save_every=100)


def test_passive_phantom_conserves_energy(phantom, passive):
    """10⁴ RK4 steps at dt = 1e-4 s: |E − E0| ≤ 1e-9 of the rollout's peak kinetic energy."""
    _, _, traj = passive
    assert traj.q.shape == (4, STEPS // 100 + 1, 3)
    drift = dynamo.energy_drift(phantom, traj)
    assert float(drift.max()) <= 1e-9
    # ... and the motion is not trivial: it moved and exchanged energy with gravity
    assert float(jnp.max(jnp.abs(traj.q[:, -1] - traj.q[:, 0]))) > 0.1


def test_rollout_matches_single_steps(phantom, passive):
    """The scan equals repeated calls of rk4_step on the system's vector field."""
    q0, qd0, traj = passive
    p = phantom.check_params()
    f = lambda t, x: jnp.concatenate([x[3:], phantom.forward_dynamics(x[:3], x[3:], jnp.zeros(3), p)])  # noqa: E731
    step = jax.jit(lambda x: dynamo.rk4_step(f, 0.0, x, DT))
    x = jnp.concatenate([q0[0], qd0[0]])
    for _ in range(100):
        x = step(x)
    np.testing.assert_allclose(x[:3], traj.q[0, 1], rtol=1e-13, atol=1e-13)


def forcing(t, x, gains):
    """An open-loop input plus a little velocity feedback: u = g0 (sin 3t, cos 2t, ½) − g1 q̇."""
    return gains[0] * jnp.array([0.02 * jnp.sin(3 * t), 0.03 * jnp.cos(2 * t), 0.01]) - gains[1] * x[3:]


def test_power_balance_under_input(phantom):
    """E(t) − E(0) = ∫ q̇·τ dt along a forced rollout (Simpson's rule on the saved states)."""
    q0 = phantom.sample_q(jax.random.PRNGKey(2), (3,))
    qd0 = jnp.zeros((3, 3))
    gains = jnp.array([1.0, 0.002])
    traj = dynamo.simulate(phantom, q0, qd0, dt=1e-3, steps=2000, policy=forcing, policy_params=gains)
    E = jax.jit(jax.vmap(jax.vmap(phantom.energy)))(traj.q, traj.qd)
    power = jnp.sum(traj.qd * traj.u, axis=-1)
    h = 1e-3
    simpson = h / 3 * (power[:, 0:-1:2] + 4 * power[:, 1::2] + power[:, 2::2])
    work = jnp.concatenate([jnp.zeros((3, 1)), jnp.cumsum(simpson, axis=1)], axis=1)
    dE = E[:, ::2] - E[:, :1]
    scale = jnp.max(jnp.abs(work))
    assert float(scale) > 1e-4  # the input did real work
    assert float(jnp.max(jnp.abs(dE - work)) / scale) < 1e-8


def _pendulum():
    """Planar pendulum with a viscous joint (cheap to compile): tests of the rollout machinery."""
    L = lambda q, qd, p: 0.5 * p["m"] * p["l"] ** 2 * qd[0] ** 2 + p["m"] * 9.81 * p["l"] * jnp.cos(q[0])  # noqa: E731
    damping = lambda q, qd, p: -p["c"] * qd  # noqa: E731
    return System("pendulum", ("phi",), L, {"m": 1.0, "l": 0.5, "c": 0.1}, force=damping)


PENDULUM = _pendulum()


def feedback(t, x, gains):
    return -gains[0] * x[:1] - gains[1] * x[1:] + 0.2 * jnp.sin(2 * t)


def test_grad_through_rollout():
    """jax.grad of a trajectory loss w.r.t. params and controller gains = central differences."""
    q0, qd0 = jnp.array([[0.5], [1.0]]), jnp.zeros((2, 1))
    p = PENDULUM.check_params()

    def loss(mass, gains):
        traj = dynamo.simulate(
            PENDULUM,
            q0,
            qd0,
            dt=1e-2,
            steps=200,
            save_every=10,
            params={**p, "m": mass},
            policy=feedback,
            policy_params=gains,
        )
        return jnp.sum(traj.q**2) + jnp.sum(traj.qd[:, -1])

    gains = jnp.array([2.0, 0.5])
    loss_jit = jax.jit(loss)
    g_mass, g_gains = jax.jit(jax.grad(loss, argnums=(0, 1)))(1.0, gains)
    eps = 1e-6
    fd_mass = (loss_jit(1.0 + eps, gains) - loss_jit(1.0 - eps, gains)) / (2 * eps)
    fd_gain = (loss_jit(1.0, gains + jnp.array([0.0, eps])) - loss_jit(1.0, gains - jnp.array([0.0, eps]))) / (2 * eps)
    np.testing.assert_allclose(g_mass, fd_mass, rtol=1e-6)
    np.testing.assert_allclose(g_gains[1], fd_gain, rtol=1e-6)


def test_batched_params():
    """A parameter batch is vmapped: each rollout equals the same rollout run alone."""
    q0, qd0 = jnp.array([[0.5], [1.0]]), jnp.zeros((2, 1))
    p = PENDULUM.check_params()
    batch = {"m": jnp.array([1.0, 2.0]), "l": jnp.array([0.5, 0.5]), "c": jnp.array([0.1, 0.3])}
    traj = dynamo.simulate(PENDULUM, q0, qd0, dt=1e-2, steps=200, save_every=10, params=batch, batch_params=True)
    alone = dynamo.simulate(
        PENDULUM, q0[1], qd0[1], dt=1e-2, steps=200, save_every=10, params={**p, "m": 2.0, "c": 0.3}
    )
    np.testing.assert_allclose(traj.q[1], alone.q, rtol=1e-12)
    assert not np.allclose(traj.q[0], traj.q[1])
    with pytest.raises(InputError, match="state batch 2 and parameter batch 3 differ"):
        dynamo.simulate(PENDULUM, q0, qd0, dt=1e-2, steps=10, params={k: jnp.ones(3) for k in p}, batch_params=True)


def test_damping_dissipates_at_the_rate_of_its_power():
    """With viscous damping, dE/dt = −c q̇² (power balance with dissipation)."""
    traj = dynamo.simulate(PENDULUM, jnp.array([1.0]), jnp.array([0.0]), dt=1e-3, steps=2000)
    E = jax.jit(jax.vmap(PENDULUM.energy))(traj.q, traj.qd)
    power = -0.1 * traj.qd[:, 0] ** 2
    simpson = 1e-3 / 3 * (power[0:-1:2] + 4 * power[1::2] + power[2::2])
    np.testing.assert_allclose(E[::2][1:] - E[0], jnp.cumsum(simpson), rtol=1e-7, atol=1e-10)
    assert float(E[-1]) < float(E[0]) - 0.1


def _runaway():
    """1-DOF particle in the potential V = −q⁴: reaches infinity in finite time."""
    return System("runaway", ("x",), lambda q, qd, p: 0.5 * p["m"] * qd @ qd + q[0] ** 4, {"m": 1.0})


def test_non_finite_state_reports_step_and_batch():
    s = _runaway()
    q0 = jnp.array([[0.1], [3.0], [0.2]])
    with pytest.raises(
        NonFiniteStateError,
        match=r"runaway rollout produced its first non-finite state at step \d+ in batch element 1;",
    ):
        dynamo.simulate(s, q0, jnp.zeros_like(q0), dt=0.01, steps=400)


def test_simulate_bad_input(phantom):
    q0 = jnp.zeros(3)
    with pytest.raises(InputError, match=r"q0 must have shape \(3,\) or \(batch, 3\), got \(4,\)"):
        dynamo.simulate(phantom, jnp.zeros(4), jnp.zeros(4), dt=1e-3, steps=10)
    with pytest.raises(InputError, match="q0 and qd0 must have the same shape"):
        dynamo.simulate(phantom, jnp.zeros((2, 3)), q0, dt=1e-3, steps=10)
    with pytest.raises(InputError, match="dt must be a positive"):
        dynamo.simulate(phantom, q0, q0, dt=-1.0, steps=10)
    with pytest.raises(InputError, match="steps must be a positive integer"):
        dynamo.simulate(phantom, q0, q0, dt=1e-3, steps=0)
    with pytest.raises(InputError, match="save_every must be a positive divisor"):
        dynamo.simulate(phantom, q0, q0, dt=1e-3, steps=10, save_every=3)
    with pytest.raises(InputError, match="qd0 contains a non-finite value"):
        dynamo.simulate(phantom, q0, jnp.array([0.0, jnp.inf, 0.0]), dt=1e-3, steps=10)
    with pytest.raises(dynamo.errors.ParameterError, match="miss key"):
        dynamo.simulate(phantom, q0, q0, dt=1e-3, steps=10, params={"g": 9.81})


# -- forms: simulate's q̈ from dynamo.fast ---------------------------------------------


def _drive(t, x, k):
    """A policy that exercises every term: PD towards a point plus a sinusoid."""
    n = x.shape[0] // 2
    return -k * (x[:n] - 0.3) - 0.1 * x[n:] + jnp.sin(5.0 * t) * jnp.arange(1.0, n + 1.0)


@pytest.fixture(scope="module")
def phantom_forms(phantom):
    q0 = phantom.sample_q(jax.random.PRNGKey(5), (3,))
    qd0 = jax.random.uniform(jax.random.PRNGKey(6), (3, 3), minval=-1.0, maxval=1.0)
    run = lambda form: dynamo.simulate(
        phantom,
        q0,
        qd0,
        dt=1e-3,
        steps=300,
        save_every=10,  # noqa: E731
        policy=_drive,
        policy_params=2.0,
        form=form,
    )
    # (linearized is checked against the engine in test_fast; auto is trigonometric here)
    return {form: run(form) for form in ("engine", "auto", "trigonometric", "trigonometric_compact")}


@pytest.mark.parametrize("form", ["auto", "trigonometric", "trigonometric_compact"])
def test_simulate_forms_match_the_engine(phantom_forms, form):
    """Every form rolls out the engine's trajectory (300 RK4 steps under a policy) to 1e-12."""
    ref, got = phantom_forms["engine"], phantom_forms[form]
    assert float(jnp.max(jnp.abs(ref.q[:, -1] - ref.q[:, 0]))) > 0.1  # it moved
    for a, b in ((ref.q, got.q), (ref.qd, got.qd), (ref.u, got.u)):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * float(jnp.max(jnp.abs(a))))


def test_simulate_auto_gradient_and_parameter_batch_match_the_engine():
    """auto with traced parameters (jax.grad) and with batch_params takes the trigonometric
    form in the graph (a 1-DOF pendulum with damping): same values and gradients as the engine."""
    q0, qd0 = jnp.array([[0.5], [1.0]]), jnp.zeros((2, 1))
    p = PENDULUM.check_params()

    def loss(mass, form):
        traj = dynamo.simulate(
            PENDULUM,
            q0,
            qd0,
            dt=1e-2,
            steps=100,
            save_every=10,
            params={**p, "m": mass},
            policy=feedback,
            policy_params=jnp.array([2.0, 0.5]),
            form=form,
        )
        return jnp.sum(traj.q**2) + jnp.sum(traj.qd[:, -1])

    g_auto = jax.jit(jax.grad(lambda m: loss(m, "auto")))(1.3)
    g_engine = jax.jit(jax.grad(lambda m: loss(m, "engine")))(1.3)
    np.testing.assert_allclose(g_auto, g_engine, rtol=1e-11)
    batch = {"m": jnp.array([1.0, 2.0]), "l": jnp.array([0.5, 0.7]), "c": jnp.array([0.1, 0.3])}
    runs = [
        dynamo.simulate(PENDULUM, q0, qd0, dt=1e-2, steps=100, params=batch, batch_params=True, form=f)
        for f in ("auto", "engine")
    ]
    np.testing.assert_allclose(runs[0].q, runs[1].q, rtol=0, atol=1e-12)


def test_simulate_bad_form(phantom):
    q0 = jnp.zeros(3)
    with pytest.raises(
        InputError,
        match="form must be one of auto, engine, linearized, jacobian, aba, trigonometric, trigonometric_compact or a dynamo.forms.Form, got 'fast'",
    ):
        dynamo.simulate(phantom, q0, q0, dt=1e-3, steps=10, form="fast")
    # the particle's V = −x⁴ is not of degree ≤ 2: the trigonometric form refuses it, auto falls back
    with pytest.raises(InputError, match="form 'trigonometric' does not apply to 'runaway'"):
        dynamo.simulate(_runaway(), jnp.zeros(1), jnp.zeros(1), dt=1e-3, steps=10, form="trigonometric")
    form, why = dynamo.forms.auto(_runaway(), forward_dynamics_only=True, explain=True)
    assert form == dynamo.forms.Linearized() and "does not apply" in why
