"""PHANToM 1.5: the autodiff Lagrangian model against the paper's printed closed forms.

The heavy comparisons run once (1000 random workspace states, one vmapped, jitted call in
dynamo.verification.phantom) and each row is asserted here; the remaining tests pin down the
erratum and the paper's internal consistency.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dynamo
from dynamo.published import phantom as published
from dynamo.systems import phantom as model
from dynamo.verification import phantom as phantom_checks

CHECKS = [
    "M vs eqs 81-85",
    "C qd vs eqs 86-92 (PH-1 applied)",
    "C entries vs eqs 86-92 (PH-1 applied)",
    "N vs eqs 93-94",
    "inverse dynamics vs printed M qdd + C qd + N (PH-1)",
    "bias = C qd + N",
    "Mdot - 2C skew-symmetric (printed C, PH-1)",
    "C = Christoffel symbols of dM/dq",
    "M positive definite: condition number",
    "numeric Tau coefficients (appendix)",
    "torques lie in the printed Tau structure",
    "FK vs eq 10",
    "IK vs eqs 11-20",
    "FK(IK(p)) = p, m",
    "IK(FK(q)) = q, rad",
    "spatial Jacobian eq 21 vs autodiff FK",
    "body Jacobian eq 23 vs autodiff FK",
    "printed C32 (eq 92): Mdot - 2C skew residual",
    "system params = printed values (eqs 29-75)",
]


@pytest.fixture(scope="module")
def rows():
    return {r.check: r for r in phantom_checks.checks(n_states=1000, seed=0)}


def test_every_check_present(rows):
    assert sorted(rows) == sorted(CHECKS)


@pytest.mark.parametrize("check", CHECKS)
def test_check_passes(rows, check):
    row = rows[check]
    assert row.errors is not None and row.errors.size >= 1
    if check not in (
        "numeric Tau coefficients (appendix)",
        "torques lie in the printed Tau structure",
        "system params = printed values (eqs 29-75)",
    ):
        assert row.errors.size == 1000  # one error per random state
    assert row.passed, f"{check}: max error {row.max_error:.3e} vs tolerance {row.tolerance:.0e}"


def test_tolerances_are_the_issue_s(rows):
    """Guard against loosening: relative 1e-10 for M, C q̇, N; 1e-12 skew; 1e-5 numeric Tau."""
    assert rows["M vs eqs 81-85"].tolerance == 1e-10
    assert rows["C qd vs eqs 86-92 (PH-1 applied)"].tolerance == 1e-10
    assert rows["N vs eqs 93-94"].tolerance == 1e-10
    assert rows["Mdot - 2C skew-symmetric (printed C, PH-1)"].tolerance == 1e-12
    assert rows["C = Christoffel symbols of dM/dq"].tolerance == 1e-12
    assert rows["numeric Tau coefficients (appendix)"].tolerance == 1e-5


@pytest.fixture(scope="module")
def states():
    return phantom_checks.random_states(jax.random.PRNGKey(7), 64)


def test_erratum_ph1_c32_sign(phantom, states):
    """Printed C32 differs from the Christoffel C32 by exactly 2·½l1(l2ma+l3mc)cos(θ2−θ3)θ̇2."""
    q, qd, _ = states
    p = phantom.check_params()
    C = jax.jit(jax.vmap(lambda a, b: dynamo.coriolis_matrix(phantom.lagrangian, a, b, p)))(q, qd)
    C_printed = jax.jit(jax.vmap(lambda a, b: published.coriolis_matrix(a, b, p)))(q, qd)
    k = p["l1"] * (p["l2"] * p["ma"] + p["l3"] * p["mc"])
    expected_gap = 2 * 0.5 * k * jnp.cos(q[:, 1] - q[:, 2]) * qd[:, 1]
    np.testing.assert_allclose(C_printed[:, 2, 1] - C[:, 2, 1], expected_gap, atol=1e-17)
    # every other printed entry is the Christoffel one
    mask = np.ones((3, 3), bool)
    mask[2, 1] = False
    np.testing.assert_allclose(C_printed[:, mask], C[:, mask], atol=1e-17)
    # and the paper's own numeric Tau3 sides with the correction
    tau_num = jax.jit(jax.vmap(published.tau_numeric))(q, qd, jnp.zeros_like(q))
    p_num = {k_: jnp.asarray(v) for k_, v in published.MATHEMATICA_NUMERIC_PARAMS.items()}
    tau = jax.jit(jax.vmap(lambda a, b: dynamo.bias(phantom.lagrangian, a, b, p_num)))(q, qd)
    assert float(jnp.max(jnp.abs(tau - tau_num)) / jnp.max(jnp.abs(tau))) < 1e-5


def test_printed_symbolic_coefficients_match_printed_numbers():
    """The paper's symbolic M/C/N (at its listing's values) reproduce its numeric Tau to 1e-5."""
    for name, (number, expr) in published.TAU_NUMERIC_COEFFICIENTS.items():
        value = expr(published.MATHEMATICA_NUMERIC_PARAMS)
        assert abs(value - number) <= 1e-5 * abs(number), name


def test_iayy_discrepancy_is_below_print_precision():
    """Eq 41 (Iayy = 0.001843e-4) vs the listing (0.0018e-4): ≤ 6e-6 relative on any coefficient."""
    for name, (number, expr) in published.TAU_NUMERIC_COEFFICIENTS.items():
        a, b = expr(published.PAPER_PARAMS), expr(published.MATHEMATICA_NUMERIC_PARAMS)
        assert abs(a - b) <= 6e-6 * abs(b), name


def test_ik_is_the_physical_branch(phantom):
    """IK returns angles with γ > 0 and α > 0 (eqs 16, 19) for reachable points."""
    p = phantom.check_params()
    q = model.workspace_sample(jax.random.PRNGKey(11), (500,))
    tips = jax.jit(jax.vmap(lambda a: model.forward_kinematics(a, p)[:3, 3]))(q)
    q_back = jax.jit(jax.vmap(lambda x: model.inverse_kinematics(x, p)))(tips)
    alpha = q_back[:, 2] - q_back[:, 1] + jnp.pi / 2
    assert bool(jnp.all((alpha > 0) & (alpha < jnp.pi)))
    np.testing.assert_allclose(q_back, q, atol=1e-10)


def test_gradients_wrt_params_finite_and_correct(phantom):
    """∂τ/∂params by autodiff equals central differences (the base of identification)."""
    q, qd, qdd = jnp.array([0.2, 0.6, 0.1]), jnp.array([0.5, -0.3, 0.8]), jnp.array([1.0, -2.0, 0.5])
    p = phantom.check_params()
    f = jax.jit(lambda mbe: phantom.inverse_dynamics(q, qd, qdd, {**p, "mbe": mbe})[1])
    eps = 1e-6
    np.testing.assert_allclose(
        jax.jit(jax.grad(f))(p["mbe"]), (f(p["mbe"] + eps) - f(p["mbe"] - eps)) / (2 * eps), rtol=1e-8
    )


def test_registry(phantom):
    assert phantom is dynamo.systems.load("phantom")
    assert phantom.n_dof == 3 and phantom.q_names == ("theta1", "theta2", "theta3")
    assert set(phantom.params) == set(published.PARAM_NAMES)
    with pytest.raises(dynamo.errors.UnknownSystemError, match="unknown system 'phantomx'; known systems: .*phantom"):
        dynamo.systems.load("phantomx")
