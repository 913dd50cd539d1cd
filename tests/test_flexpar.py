"""flexpar (Korkmaz 2006): tree model vs printed forms, kinematics, singularities, snap-level control.

Heavy work is shared: the verification rows (1000 random states, one jitted call) and ONE
compiled closed-loop rollout (a batch of 3 conditions × 400 steps of the published
step), reused with a different singularity threshold for the singularity-reporting test.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dynamo
from dynamo.errors import ConfigError, InputError
from dynamo.published import flexpar as published
from dynamo.systems import flexpar as fp
from dynamo import flexpar_control as fc
from dynamo.verification import flexpar as flexpar_checks


@pytest.fixture(scope="module")
def rows():
    return {r.check: r for r in flexpar_checks.checks(n_states=1000, seed=0)}


def test_every_row_passes(rows):
    assert len(rows) == 29
    failed = [f"{k}: {r.max_error:.3e} vs {r.tolerance:.0e}" for k, r in rows.items() if not r.passed]
    assert not failed, failed


def test_tolerances_are_the_brief_s(rows):
    """Guard against loosening: tree M and constraint Jacobians at 1e-10 relative."""
    for name in (
        "tree M (links) vs eqs 5.108-5.116",
        "tree M (rotors) vs eqs 5.45-5.47",
        "constraint Jacobian vs eqs 5.92-5.101",
        "dU/dq vs eqs 5.65-5.72 (rows except 5.68)",
    ):
        assert rows[name].tolerance == 1e-10 and rows[name].errors.size == 1000


def test_errata_rows_present(rows):
    for name in (
        "FP-1 printed Q vs true bias - springs (links)",
        "FP-2 printed dU/dtheta4 (eq 5.68) vs autodiff",
        "FP-1/2 energy balance of the printed equations",
        "FP-2 initial torques, correct model vs eqs 5.169-5.171, N m",
    ):
        assert rows[name].kind == "erratum" and rows[name].passed


def test_registry_and_bad_input():
    s = dynamo.systems.load("flexpar")
    assert s is fp.SYSTEM and s.n_dof == 8 and s.n_inputs == 3
    assert s.q_names[:5] == ("theta1", "theta2", "theta3", "theta4", "theta5")
    with pytest.raises(InputError, match="variant must be"):
        fp.make_system("paper")
    with pytest.raises(InputError, match="on_singularity must be"):
        fc.simulate_ct(30.0, False, 0.0, on_singularity="ignore")
    with pytest.raises(dynamo.errors.ParameterError, match="unknown key"):
        s.check_params({**fp.PARAMS, "L6": 1.0})


def test_fk_both_branches_close_the_loop():
    p = fp.SYSTEM.check_params()
    qa = jnp.asarray(published.INITIAL_ACTIVE_DEG) * fp.DEG
    for branch in (1.0, -1.0):
        th = fp.forward_kinematics(qa, p, branch)
        assert float(jnp.max(jnp.abs(fp.constraints(th, p)))) < 1e-14
    a, b = fp.forward_kinematics(qa, p, 1.0), fp.forward_kinematics(qa, p, -1.0)
    assert abs(float(a[3] - b[3])) > 0.1  # two distinct assemblies


# ------------------------------------------------------------------------ singularities
def _drive_singular_configuration(p, reach, t1_deg):
    """Active angles with |D − E| = reach (links 4, 5 extended or folded), by bisection on θ2
    between the nearest (θ2 along B→E) and the farthest position of D from E."""
    t1, t3 = t1_deg * fp.DEG, -90.0 * fp.DEG
    E = np.asarray(fp.joint_points(jnp.array([t1, 0.0, t3, 0.0, 0.0]), p)["E"])
    dist = lambda t2: np.hypot(1.8 + np.cos(t2) - E[0], np.sin(t2) - E[1]) - reach  # noqa: E731
    lo = np.arctan2(E[1], E[0] - 1.8)
    hi = lo + np.pi
    assert dist(lo) < 0 < dist(hi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if dist(mid) < 0 else (lo, mid)
    return fp.forward_kinematics(jnp.array([t1, 0.5 * (lo + hi), t3]), p)


@pytest.mark.parametrize("reach, t1_deg", [(2.5, 135.0), (0.5, 90.0)], ids=["extended", "folded"])
def test_drive_singularity_detected(reach, t1_deg):
    p = fp.SYSTEM.check_params()
    th = _drive_singular_configuration(p, reach, t1_deg)
    assert float(jnp.max(jnp.abs(fp.constraints(th, p)))) < 1e-7
    m = fp.singularity_margin(th, p)
    assert float(m["drive"]) < 1e-6 and float(jnp.abs(fp.det_bu(th, p))) < 1e-5
    with pytest.raises(fp.SingularityError, match="drive singularity"):
        fp.check_not_singular(th, p)


@pytest.mark.parametrize("index, name", [(2, "ik_leg1"), (3, "ik_leg2")])
def test_ik_singularity_detected(index, name):
    p = fp.SYSTEM.check_params()
    th = jnp.array([2.0, 1.2, -1.0, 0.8, 0.3]).at[index].set(0.0)
    assert abs(float(fp.det_gamma(th, p))) < 1e-14  # autodiff det Γ vanishes (eq 5.156)
    with pytest.raises(fp.SingularityError, match=name):
        fp.check_not_singular(th, p)
    fp.check_not_singular(fp.initial_configuration(p), p)  # the thesis's start is regular


# ------------------------------------------------------------------------------ control
def test_gains_are_table_3_1():
    for w in (30.0, 50.0):
        np.testing.assert_allclose(fc.itae_gains(w, False)[:4], published.itae_gains(w, False), rtol=1e-15)
        np.testing.assert_allclose(fc.itae_gains(w, True), published.itae_gains(w, True), rtol=1e-15)
        assert float(fc.itae_gains(w, False)[4]) == 0.0


def test_desired_trajectory_and_derivatives():
    t = jnp.array([0.0, 0.1, 0.37, 0.6, 0.9])
    d = jax.jit(jax.vmap(fc.desired_trajectory))(t)
    printed = jax.jit(jax.vmap(published.desired_trajectory))
    np.testing.assert_allclose(d[:, 0], printed(t), atol=1e-15)
    h = 1e-5  # central differences of the printed closed form
    fd = (printed(t[1:3] + h) - printed(t[1:3] - h)) / (2 * h)
    np.testing.assert_allclose(d[1:3, 1], fd, rtol=1e-8)


def test_etdrk4_handles_the_stiff_torque_lag():
    """S Ṫ + T = r(t) with h/S = 21 (the thesis's ratio): ETDRK4 is accurate, RK4 diverges."""
    S, h, n = 7.1e-6, 1.5e-4, 200
    r = lambda t: jnp.sin(40 * t)  # noqa: E731
    L = jnp.array([[-1.0 / S]])
    coeffs = fc.etdrk4_coefficients(L, h)
    N = lambda t, x: jnp.array([r(t) / S])  # noqa: E731

    def exact(t):  # T(0) = 0
        w = 40.0
        a = 1.0 / S
        return a * (a * np.sin(w * t) - w * np.cos(w * t) + w * np.exp(-a * t)) / (a**2 + w**2)

    etd = jax.jit(lambda x0: jax.lax.fori_loop(0, n, lambda k, x: fc.etdrk4_step(N, k * h, x, h, coeffs), x0))
    x = etd(jnp.zeros(1))
    assert abs(float(x[0]) - exact(n * h)) < 1e-6
    f = lambda t, x: -x / S + r(t) / S  # noqa: E731
    rk4 = jax.jit(lambda y0: jax.lax.fori_loop(0, 20, lambda k, y: dynamo.rk4_step(f, k * h, y, h), y0))
    assert not abs(float(rk4(jnp.zeros(1))[0])) < 1e3  # explicit RK4 blows up


#: the batch of ct_rollouts: CT-1 ω_o = 30 and 50; CT-3 ω_o = 30; CT-3 without model error
#: (ω_o = 30, empty integrator; ω_o = 50, preloaded integrator)
CT_BATCH = dict(
    omega_o=[30.0, 50.0, 30.0, 30.0, 50.0],
    integral=[False, False, True, True, True],
    model_error=[0.0, 0.0, 0.1, 0.0, 0.0],
    preload_integral=[False, False, False, False, True],
)


@pytest.fixture(scope="module")
def ct_rollouts():
    """The runs of CT_BATCH for 400 published steps (0.06 s), one batch (one compiled program)."""
    kw = dict(t_stop=0.06, save_every=10, **CT_BATCH)
    ok = fc.simulate_ct(**kw)
    near = fc.simulate_ct(singularity_threshold=0.78, on_singularity="flag", **kw)
    return ok, near


def _initial_error(X0):
    """e, ė, ë, e⃛ (4, 3) at t = 0 from the initial closed-loop state X0 (22,)."""
    from dynamo.experiments.flexpar import initial_error

    return initial_error(np.asarray(fc.desired_trajectory(0.0)), np.asarray(X0), fp.SYSTEM.check_params())


def test_ct1_follows_linear_error_dynamics(ct_rollouts):
    """Eq 3.39: in CT-1 the task error is the solution of the linear ODE from e(0), to integration accuracy."""
    res, _ = ct_rollouts
    e0 = _initial_error(res.X[0, 0])
    for b, w in ((0, 30.0), (1, 50.0)):
        e_lin = fc.linear_error_solution(res.t, e0, np.asarray(fc.itae_gains(w, False)))
        dev = np.max(np.abs(np.asarray(res.error[b]) - e_lin), axis=0)
        # errors are 3-11 cm / rad and move by ~50 % over the window; agreement to 1e-8
        assert np.all(dev < 1e-8), (w, dev)
        assert np.max(np.abs(np.asarray(res.error[b])[-1] - e0[0])) > 1e-3  # the error really moved


def test_ct3_without_model_error_follows_fifth_order_error_dynamics(ct_rollouts):
    """With integral action the error solves e⁗ + C1 e⃛ + C2 ë + C3 ė + C4 e + C5 ∫e = 0
    (eq 3.39 with Table 3.1's second column), from ∫e(0) = 0 or the preloaded −(C4/C5) e(0)."""
    res, _ = ct_rollouts
    e0 = _initial_error(res.X[0, 0])
    for b, w, preload in ((3, 30.0, False), (4, 50.0, True)):
        gains = np.asarray(fc.itae_gains(w, True))
        start = np.asarray(fc.preloaded_integral(e0[0], gains)) if preload else np.zeros(3)
        np.testing.assert_allclose(np.asarray(res.X[b, 0, 19:22]), start, rtol=1e-12)
        e_lin = fc.linear_error_solution(res.t, e0, gains, integral_init=start)
        dev = np.max(np.abs(np.asarray(res.error[b]) - e_lin), axis=0)
        assert np.all(dev < 1e-8), (w, preload, dev)
        assert np.max(np.abs(np.asarray(res.error[b])[-1] - e0[0])) > 1e-3


def test_ct3_ideal_response_reaches_the_leg2_ik_singularity():
    """Why CT-3 cannot be run as printed (docs/errata.md): from the thesis's initial error
    with an empty integrator, the fifth-order response of eq 3.39 overshoots by 75 % and takes
    the platform to (ω_o = 30) or beyond (ω_o = 50) the leg-2 IK singularity — for any
    controller that realises eq 3.39. CT-1 and the preloaded CT-3 stay far from it."""
    p = fp.SYSTEM.check_params()
    e0 = _initial_error(fc.initial_state(fp.make_system("correct", fast=True), p))
    t = np.linspace(0.0, 0.3, 601)
    for w in (30.0, 50.0):
        gains = fc.itae_gains(w, True)
        preload = fc.preloaded_integral(e0[0], gains)
        empty = fc.ideal_response_margins(t, e0, gains, p)
        pre = fc.ideal_response_margins(t, e0, gains, p, integral_init=preload)
        ct1 = fc.ideal_response_margins(t, e0, fc.itae_gains(w, False), p)
        overshoot = lambda z: np.min(fc.linear_error_solution(t, e0, gains, integral_init=z) / e0[0])  # noqa: E731
        assert overshoot(None) < -0.7 and overshoot(preload) > -0.05, (overshoot(None), overshoot(preload))
        assert np.min(pre["ik_leg2"]) > 0.5 and np.min(ct1["ik_leg2"]) > 0.5
        if w == 30.0:
            assert 0.05 < np.min(empty["ik_leg2"]) < 0.1  # 0.097 at t = 0.126 s
        else:
            first_out = t[np.argmax(empty["leg_cosine"] > 1.0)]
            assert np.max(empty["leg_cosine"]) > 1.0 and 0.06 < first_out < 0.075  # out of reach at 0.068 s


def test_constraint_drift_and_finiteness(ct_rollouts):
    res, _ = ct_rollouts
    assert np.all(np.asarray(res.halted_at) == -1)
    assert float(np.max(np.asarray(res.constraint))) < 1e-10  # stated bound, m
    assert np.all(np.isfinite(np.asarray(res.X)))


def test_initial_torques_are_static(ct_rollouts):
    res, _ = ct_rollouts
    p = fp.SYSTEM.check_params()
    T0, phi0 = fp.static_torques(fp.SYSTEM, fp.initial_configuration(p), p)
    np.testing.assert_allclose(res.X[:, 0, 16:19], np.broadcast_to(T0, (5, 3)), rtol=1e-12)


def test_rollout_approaching_singularity_is_reported(ct_rollouts):
    """With the margin threshold at 0.78 the leg-2 IK margin (0.787 at start, falling) trips."""
    _, near = ct_rollouts
    halted = np.asarray(near.halted_at)
    assert np.all(halted > 0)
    assert [fc.HALT_REASONS[i] for i in np.asarray(near.halted_why)] == ["ik_leg2"] * 5
    assert np.all(np.isfinite(np.asarray(near.X)))  # frozen, not NaN
    with pytest.raises(fp.SingularityError, match=r"stopped at t = 0\.0\d+ s .*ik_leg2 singularity"):
        fc.raise_if_halted(near, fc.STEP)


def test_config_validation(tmp_path):
    from dynamo.experiments import prepare_config

    bad = tmp_path / "bad.toml"
    bad.write_text('experiment = "flexpar"\n[sweep]\ncondition = ["CT-4"]\n')
    with pytest.raises(ConfigError, match="sweep.condition"):
        prepare_config(str(bad))
    _, prepared = prepare_config("configs/flexpar_ct.toml")
    assert len(prepared["points"]) == 8
