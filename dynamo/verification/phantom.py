"""PHANToM 1.5: autodiff dynamics and kinematics against the paper's printed closed forms.

All comparisons are batched over random states of the physical workspace in one jitted,
vmapped call (float64). Relative errors are per state: ``max|Δ| / max|reference|`` over
the entries of the compared matrix or vector.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core import engine
from dynamo._core.kinematics import body_jacobian, spatial_jacobian
from dynamo.published import phantom as published
from dynamo.systems import phantom as model
from dynamo.verification import agreement, erratum

SYSTEM = "phantom"


def random_states(key, n):
    """``(q, qd, qdd)`` each ``(n, 3)``: workspace angles, |q̇| ≤ 2 rad/s, |q̈| ≤ 5 rad/s²."""
    kq, kv, ka = jax.random.split(key, 3)
    q = model.workspace_sample(kq, (n,))
    qd = jax.random.uniform(kv, (n, 3), minval=-2.0, maxval=2.0)
    qdd = jax.random.uniform(ka, (n, 3), minval=-5.0, maxval=5.0)
    return q, qd, qdd


def _rel(a, b):
    return jnp.max(jnp.abs(a - b)) / jnp.max(jnp.abs(b))


def _christoffel(L, q, qd, p):
    dM = jax.jacfwd(lambda q_: engine.mass_matrix(L, q_, qd, p))(q)  # dM[i, j, k] = ∂M_ij/∂q_k
    gamma = 0.5 * (dM + jnp.swapaxes(dM, 1, 2) - jnp.transpose(dM, (2, 1, 0)))
    return jnp.einsum("ijk,k->ij", gamma, qd)


def _condition(M):
    eig = jnp.linalg.eigvalsh(M)
    return jnp.where(eig[0] > 0, eig[-1] / jnp.where(eig[0] > 0, eig[0], 1.0), jnp.inf)


def _skew_residual(S, scale):
    return jnp.max(jnp.abs(S + S.T)) / scale


@functools.partial(jax.jit, static_argnums=(1,))
def _errors(key, n):
    """Every per-state error of the Phantom verification, one compiled function."""
    L = model.lagrangian
    p = {k: jnp.asarray(v) for k, v in model.PARAMS.items()}
    p_num = {k: jnp.asarray(v) for k, v in published.MATHEMATICA_NUMERIC_PARAMS.items()}
    q, qd, qdd = random_states(key, n)

    def per_state(q, qd, qdd):
        M = engine.mass_matrix(L, q, qd, p)
        C = engine.coriolis_matrix(L, q, qd, p)
        G = engine.gravity(L, q, p)
        Mdot = engine.mass_matrix_dot(L, q, qd, p)
        C_pub = published.coriolis_matrix_corrected(q, qd, p)
        C_printed = published.coriolis_matrix(q, qd, p)
        scale = jnp.max(jnp.abs(Mdot)) + 2 * jnp.max(jnp.abs(C))
        fk = lambda q_: model.forward_kinematics(q_, p)  # noqa: E731
        g = fk(q)
        p_tip = g[:3, 3]
        q_ik = model.inverse_kinematics(p_tip, p)
        return {
            "M vs eqs 81-85": _rel(M, published.mass_matrix(q, p)),
            "C qd vs eqs 86-92 (PH-1 applied)": _rel(C @ qd, C_pub @ qd),
            "C entries vs eqs 86-92 (PH-1 applied)": _rel(C, C_pub),
            "N vs eqs 93-94": _rel(G, published.gravity_vector(q, p)),
            "bias = C qd + N": _rel(engine.bias(L, q, qd, p), C @ qd + G),
            # (autodiff Ṁ − 2C is skew by construction of the engine's C, so check the
            # printed (corrected) C against the autodiff Ṁ, and the engine's C against the
            # Christoffel symbols of the n³ tensor ∂M/∂q — a different code path)
            "Mdot - 2C skew-symmetric (printed C, PH-1)": _skew_residual(Mdot - 2 * C_pub, scale),
            "C = Christoffel symbols of dM/dq": _rel(C, _christoffel(L, q, qd, p)),
            "inverse dynamics vs printed M qdd + C qd + N (PH-1)": _rel(
                engine.inverse_dynamics(L, q, qd, qdd, p),
                published.mass_matrix(q, p) @ qdd + C_pub @ qd + published.gravity_vector(q, p),
            ),
            "printed C32 (eq 92): Mdot - 2C skew residual": _skew_residual(Mdot - 2 * C_printed, scale),
            "FK vs eq 10": jnp.max(jnp.abs(g - published.forward_kinematics(q, p))),
            "IK vs eqs 11-20": jnp.max(jnp.abs(q_ik - published.inverse_kinematics(p_tip, p))),
            "FK(IK(p)) = p, m": jnp.max(jnp.abs(fk(q_ik)[:3, 3] - p_tip)),
            "IK(FK(q)) = q, rad": jnp.max(jnp.abs(q_ik - q)),
            "spatial Jacobian eq 21 vs autodiff FK": _rel(spatial_jacobian(fk, q), published.spatial_jacobian(q, p)),
            "body Jacobian eq 23 vs autodiff FK": _rel(body_jacobian(fk, q), published.body_jacobian(q, p)),
            "M positive definite: condition number": _condition(M),
        }

    errs = jax.vmap(per_state)(q, qd, qdd)

    # Numeric Tau1..Tau3: regress dynamo's torques (at the listing's parameter values) on the
    # printed term structure; the fitted coefficients are dynamo's, compared with the print.
    tau = jax.vmap(lambda a, b, c: engine.inverse_dynamics(L, a, b, c, p_num))(q, qd, qdd)
    fitted, printed, residual = [], [], []
    for row in range(3):
        terms = [(c, f) for r, c, f in published.TAU_NUMERIC_TERMS if r == row]
        basis = jnp.stack([jax.vmap(f)(q, qd, qdd) for _, f in terms], axis=1)
        coef, *_ = jnp.linalg.lstsq(basis, tau[:, row])
        fitted.append(coef)
        printed.append(jnp.array([c for c, _ in terms]))
        residual.append(jnp.max(jnp.abs(basis @ coef - tau[:, row])) / jnp.max(jnp.abs(tau[:, row])))
    fitted, printed = jnp.concatenate(fitted), jnp.concatenate(printed)
    errs["numeric Tau coefficients (appendix)"] = jnp.abs(fitted - printed) / jnp.abs(printed)
    errs["torques lie in the printed Tau structure"] = jnp.stack(residual)
    return errs


def checks(n_states: int = 1000, seed: int = 0):
    """The Phantom rows of ``dynamo verify`` (``n_states`` random states)."""
    errs = {k: np.asarray(v) for k, v in _errors(jax.random.PRNGKey(seed), int(n_states)).items()}
    rel = 1e-10
    rows = []
    for name, tol in [
        ("M vs eqs 81-85", rel),
        ("C qd vs eqs 86-92 (PH-1 applied)", rel),
        ("C entries vs eqs 86-92 (PH-1 applied)", rel),
        ("N vs eqs 93-94", rel),
        ("inverse dynamics vs printed M qdd + C qd + N (PH-1)", rel),
        ("bias = C qd + N", 1e-12),
        ("Mdot - 2C skew-symmetric (printed C, PH-1)", 1e-12),
        ("C = Christoffel symbols of dM/dq", 1e-12),
        ("M positive definite: condition number", 1e3),
        ("numeric Tau coefficients (appendix)", 1e-5),
        ("torques lie in the printed Tau structure", 1e-12),
        ("FK vs eq 10", 1e-12),
        ("IK vs eqs 11-20", 1e-10),
        ("FK(IK(p)) = p, m", 1e-12),
        ("IK(FK(q)) = q, rad", 1e-10),
        ("spatial Jacobian eq 21 vs autodiff FK", 1e-12),
        ("body Jacobian eq 23 vs autodiff FK", 1e-12),
    ]:
        rows.append(agreement(SYSTEM, name, errs[name], tol))
    rows.append(
        erratum(
            SYSTEM,
            "printed C32 (eq 92): Mdot - 2C skew residual",
            errs["printed C32 (eq 92): Mdot - 2C skew residual"],
            1e-6,
            "erratum PH-1 in docs/errata.md: the printed sign of C32 breaks skew-symmetry",
        )
    )
    params_equal = max(
        abs(model.PARAMS[k] - published.PAPER_PARAMS[k]) / abs(published.PAPER_PARAMS[k])
        for k in published.PAPER_PARAMS
    )
    rows.append(agreement(SYSTEM, "system params = printed values (eqs 29-75)", [params_equal], 0.0))
    return rows
