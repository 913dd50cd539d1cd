"""Gain tuning (dynamo.tune): criteria against closed forms, the Hurwitz parametrization,
exact linear rollouts against scipy, gradients against finite differences, the tuner's batch
modes, the ITAE textbook experiment and a short differentiable flexpar rollout."""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from dynamo import tune as T
from dynamo.errors import ConfigError, InputError


# ------------------------------------------------------------------- criteria
@pytest.fixture(scope="module")
def grid():
    dt, H = 1e-3, 60.0
    return jnp.arange(int(round(H / dt)) + 1) * dt


@pytest.mark.parametrize("a", [0.7, 2.0])
def test_criteria_closed_forms(grid, a):
    e = jnp.exp(-a * grid)
    h = float(grid[1] - grid[0])
    # ∫ t e^{-at} = 1/a², ∫ e^{-at} = 1/a, ∫ e^{-2at} = 1/(2a), ∫ t e^{-2at} = 1/(4a²) (tails < 1e-15);
    # the trapezoid rule adds −h²/12 f'(0) (Euler–Maclaurin, f' of the integrand; O(h⁴) left)
    for fn, exact, fprime0 in (
        (T.itae, 1 / a**2, 1.0),
        (T.iae, 1 / a, -a),
        (T.ise, 1 / (2 * a), -2 * a),
        (T.itse, 1 / (4 * a**2), 1.0),
    ):
        np.testing.assert_allclose(fn(grid, e), exact - h**2 / 12 * fprime0, rtol=1e-9)
        np.testing.assert_allclose(fn(grid, e), exact, rtol=2e-6)


def test_vector_norms_and_surrogate(grid):
    a, b = 1.5, 0.8
    E = jnp.stack([jnp.exp(-a * grid), -jnp.exp(-b * grid)], axis=1)
    # l1 with weights: Σ w_i ∫ t|e_i|
    np.testing.assert_allclose(T.itae(grid, E, weights=[1.0, 2.0]), 1 / a**2 + 2 / b**2, rtol=1e-6)
    # l2 of (3, 4) e^{-at} is 5 e^{-at}; ISE with weights is Σ w_i ∫ e_i²
    E2 = jnp.stack([3 * jnp.exp(-a * grid), 4 * jnp.exp(-a * grid)], axis=1)
    np.testing.assert_allclose(T.itae(grid, E2, norm="l2"), 5 / a**2, rtol=1e-6)
    np.testing.assert_allclose(T.ise(grid, E, weights=[1.0, 3.0]), 1 / (2 * a) + 3 / (2 * b), rtol=1e-6)
    # a sign-changing error: e = e^{-t} cos t changes sign; |√(x²+ε²) − ε − |x|| ≤ ε
    e = jnp.exp(-grid) * jnp.cos(grid)
    eps = 1e-4
    gap = float(T.itae(grid, e) - T.itae(grid, e, smooth=eps))
    assert 0 <= gap <= eps * grid[-1] ** 2 / 2
    with pytest.raises(InputError):
        T.criterion(grid, e, "itea")
    with pytest.raises(InputError):
        T.itae(grid[:-1], e)


# ---------------------------------------------------------- Hurwitz parametrization
@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_parametrization_is_hurwitz_and_invertible(n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        theta = jnp.asarray(rng.normal(scale=2.0, size=n - 1))
        last = float(np.exp(rng.normal()))
        c = np.asarray(T.hurwitz_coefficients(theta, n, last))
        assert T.is_hurwitz(c)
        np.testing.assert_allclose(c[-1], last, rtol=1e-12)
        back = np.asarray(T.hurwitz_coefficients(jnp.asarray(T.hurwitz_parameters(c)), n, last))
        np.testing.assert_allclose(back, c, rtol=1e-8, atol=1e-12)
    w = 30.0
    theta = jnp.asarray(rng.normal(size=n - 1))
    np.testing.assert_allclose(
        T.hurwitz_coefficients(theta, n, 1.0, w),
        T.hurwitz_coefficients(theta, n) * w ** np.arange(1, n + 1),
        rtol=1e-13,
    )
    with pytest.raises(InputError):
        T.hurwitz_parameters([1.0, -1.0, 1.0])  # s³ + s² − s + 1 is not Hurwitz


def test_table_3_1_poles_match_the_printed_ones():
    """Table 3.1 as transcribed in flexpar_control vs the thesis's printed poles (eqs 3.41–3.45)."""
    from dynamo import flexpar_control as fc

    printed = {4: [-0.4240 + 1.2630j, -0.6260 + 0.4141j], 5: [-0.3764 + 1.2920j, -0.8955 + 0j, -0.5758 + 0.5339j]}
    for n, table in ((4, fc.ITAE_WITHOUT_INTEGRAL), (5, fc.ITAE_WITH_INTEGRAL)):
        roots = np.roots((1.0,) + table)
        for p in printed[n]:
            assert np.min(np.abs(roots - p)) < 1e-4


# ------------------------------------------------------------- linear rollouts
def test_linear_response_matches_scipy_expm():
    c = np.array([2.8, 5.0, 5.5, 3.4, 1.0])
    x0 = np.array([0.3, -0.1, 0.2, 0.5, -1.0])
    dt, steps = 0.05, 200
    xs = np.asarray(T.linear_response(jnp.asarray(c), x0, dt, steps))
    A = np.diag(np.ones(4), 1)
    A[-1] = -c[::-1]
    for k in (0, 1, 57, 200):
        np.testing.assert_allclose(xs[k], scipy.linalg.expm(A * k * dt) @ x0, rtol=1e-10, atol=1e-12)
    # order 1: the step error of a/(s + a) is e^{-a t}, so ITAE = 1/a²
    a = 1.7
    e = T.step_error(jnp.array([a]), 1e-3, 30000)
    np.testing.assert_allclose(T.itae(jnp.arange(30001) * 1e-3, e), 1 / a**2, rtol=1e-6)


def test_thesis_error_dynamics_match_flexpar_linear_solution():
    """Our eq 3.39 rollout (exact scan with the jerk kick) vs flexpar_control's scipy solution."""
    from dynamo.experiments.itae_textbook import thesis_problem
    from dynamo import flexpar_control as fc

    rng = np.random.default_rng(0)
    e0 = rng.normal(size=(4, 3)) * [[0.03], [0.0], [0.0], [50.0]]
    jump = -np.asarray(fc.desired_trajectory(jnp.asarray(fc.PERIOD)))[3]
    dt, steps = 1e-3, 1000
    gains = np.asarray(fc.itae_gains(30.0, False))
    x0, kicks, off = thesis_problem(4, e0, jump, dt, steps, fc.PERIOD)
    ours = np.asarray(T.linear_response(jnp.asarray(gains[:4]), x0, dt, steps, kicks))[:, off]
    t = dt * np.arange(steps + 1)
    keep = np.abs(t - fc.PERIOD) > 1e-9  # the two conventions differ only at the jump instant itself
    theirs = fc.linear_error_solution(t, e0, gains, period=fc.PERIOD)
    # 1000 products with e^{A dt} vs one expm per sample: the companion matrix at ω_o = 30 has
    # entries up to ω_o⁴ = 8.1e5 and the state mixes e (~1e-2) with e⃛ (~1e2): rounding ~1e-9 relative
    np.testing.assert_allclose(ours[keep], theirs[keep], atol=1e-9 * np.abs(theirs).max())


# ------------------------------------------------------------------ gradients
def _step_loss(theta, smooth=1e-3, n=4, dt=0.02, steps=1500):
    c = T.hurwitz_coefficients(theta, n, 1.0)
    return T.itae(dt * jnp.arange(steps + 1), T.step_error(c, dt, steps), smooth=smooth)


def test_gradients_finite_and_match_finite_differences():
    theta = jnp.asarray(T.hurwitz_parameters([2.1, 3.4, 2.7, 1.0]))
    loss = jax.jit(_step_loss)
    g = jax.grad(_step_loss)(theta)
    assert np.all(np.isfinite(g))
    h = 1e-5
    fd = np.array([(loss(theta + h * ei) - loss(theta - h * ei)) / (2 * h) for ei in np.eye(3)])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-9)
    # forward mode (the tuner's grad="forward") gives the same gradient
    from dynamo._tune import _value_and_grad

    v, gf = _value_and_grad(_step_loss, "forward")(theta)
    np.testing.assert_allclose(gf, g, rtol=1e-10)
    np.testing.assert_allclose(v, loss(theta), rtol=1e-14)


# ---------------------------------------------------------------------- tuner
def test_tuner_batch_modes():
    import optax

    loss = lambda p, d: jnp.sum((p - d) ** 2)  # noqa: E731
    data = jnp.array([[1.0], [3.0]])
    opt = optax.sgd(0.2)
    ind = T.tune(loss, jnp.zeros((2, 1)), steps=60, optimizer=opt, data=data, batch="independent")
    np.testing.assert_allclose(ind.params, data, atol=1e-6)
    assert ind.loss.shape == (2, 61)
    mean = T.tune(loss, jnp.zeros(1), steps=60, optimizer=opt, data=data, batch="mean")
    np.testing.assert_allclose(mean.params, [2.0], atol=1e-6)
    np.testing.assert_allclose(mean.best_loss, 1.0, atol=1e-6)
    worst = T.tune(
        loss,
        jnp.zeros(1),
        steps=300,
        optimizer=optax.sgd(optax.cosine_decay_schedule(0.1, 300)),
        data=data,
        batch="max",
    )
    np.testing.assert_allclose(worst.params, [2.0], atol=2e-2)  # minimax point
    assert float(worst.best_loss) <= float(worst.loss[0])
    with pytest.raises(InputError):
        T.tune(loss, jnp.zeros(1), data=data, batch="median")


# ----------------------------------------------------------- textbook experiment
SMALL = """
experiment = "itae_textbook"
orders = [4, 5]
[tuning]
steps = 250
learning_rate = 0.05
horizon = 40.0
dt = 0.02
[report]
dt = 2e-3
[thesis]
omega_o = [30.0, 50.0]
horizon = 1.2
dt = 2e-4
report_dt = 5e-5
steps = 60
"""


@pytest.fixture(scope="module")
def textbook(tmp_path_factory):
    from dynamo.experiments import run_config

    d = tmp_path_factory.mktemp("itae")
    cfg = d / "itae.toml"
    cfg.write_text(SMALL)
    out = run_config(str(cfg), str(d / "out"), progress=False)
    with open(os.path.join(out, "metrics.json")) as f:
        return out, json.load(f)


def test_textbook_tuned_beats_table(textbook):
    out, m = textbook
    assert [o["order"] for o in m["orders"]] == [4, 5]
    for o in m["orders"]:
        assert {"order", "coefficients_table", "coefficients_tuned", "itae_table", "itae_tuned"} <= set(o)
        n = o["order"]
        assert len(o["coefficients_table"]) == len(o["coefficients_tuned"]) == n
        assert o["coefficients_tuned"][-1] == pytest.approx(o["coefficients_table"][-1], rel=1e-12)  # bandwidth
        assert T.is_hurwitz(o["coefficients_tuned"])
        assert o["itae_tuned"] <= o["itae_table"]
        assert o["itae_tuned"] < o["itae_start"]
        # the reported ITAE is the fine-grid value of the listed coefficients, recomputed here
        dt, H = 2e-3, 40.0
        steps = int(round(H / dt))
        J = float(T.itae(dt * jnp.arange(steps + 1), T.step_error(jnp.asarray(o["coefficients_table"]), dt, steps)))
        assert J == pytest.approx(o["itae_table"], rel=1e-12)
    for name in ("convergence.png", "step_responses.png", "thesis_errors.png", "config.json"):
        assert os.path.exists(os.path.join(out, name))


def test_textbook_thesis_error_dynamics(textbook):
    _, m = textbook
    rows = m["thesis_error_dynamics"]
    assert {(r["order"], r["omega_o"]) for r in rows} == {(4, 30.0), (4, 50.0), (5, 30.0), (5, 50.0)}
    for r in rows:
        assert r["itae_tuned"] <= r["itae_table"]  # tuning starts at the table and keeps the best iterate
        assert T.is_hurwitz(r["coefficients_tuned"])
        w, n = r["omega_o"], r["order"]
        np.testing.assert_allclose(r["gains_tuned"], np.array(r["coefficients_tuned"]) * w ** np.arange(1, n + 1))
        assert r["gains_tuned"][-1] == pytest.approx(w**n)
        assert isinstance(r["table_is_optimal"], bool)


def test_textbook_config_validation(tmp_path):
    from dynamo.experiments import prepare_config

    bad = tmp_path / "bad.toml"
    bad.write_text('experiment = "itae_textbook"\norders = [3]\n')
    with pytest.raises(ConfigError, match="orders"):
        prepare_config(str(bad))
    bad.write_text('experiment = "itae_textbook"\n[tuning]\nhorizon = 1.0\ndt = 0.3\n')
    with pytest.raises(ConfigError, match="tuning.dt"):
        prepare_config(str(bad))


# ------------------------------------------------- flexpar and tracking configs (no rollouts)
def test_flexpar_gains_parametrization_reproduces_table():
    from dynamo.experiments.tune_flexpar import gains_of
    from dynamo import flexpar_control as fc

    for integral, table in ((False, fc.ITAE_WITHOUT_INTEGRAL), (True, fc.ITAE_WITH_INTEGRAL)):
        theta = jnp.asarray(T.hurwitz_parameters(table))
        for w in (30.0, 50.0):
            np.testing.assert_allclose(gains_of(theta, w, integral), fc.itae_gains(w, integral), rtol=1e-12)


def test_tune_configs_validate(tmp_path):
    from dynamo.experiments import prepare_config

    root = os.path.join(os.path.dirname(__file__), "..", "configs")
    for name in ("itae_textbook", "tune_flexpar", "tune_phantom", "tune_carm"):
        prepare_config(os.path.join(root, f"{name}.toml"))
    bad = tmp_path / "bad.toml"
    bad.write_text('experiment = "tune_flexpar"\nconditions = ["CT-4"]\n')
    with pytest.raises(ConfigError, match="conditions"):
        prepare_config(str(bad))
    bad.write_text(
        'experiment = "tune_tracking"\nsystem = "phantom"\n[trajectory]\ncenter = [0.0]\namplitude = [0.1]\n'
    )
    with pytest.raises(ConfigError, match="trajectory.center"):
        prepare_config(str(bad))
