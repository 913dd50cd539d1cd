r"""Continuum robot (Tatlicioglu, Walker & Dawson 2006): autodiff dynamics of the
quadrature Lagrangian against the printed closed forms M (eqs 29, 32–78) and V (eqs 30,
79–114), plus the invariants of both continuum systems.

States (float64, one vmapped, jitted call): ``d_i ~ U(0.1, 0.4)`` m, ``|κ_i|`` log-uniform
in [1, 10] 1/m with random signs, ``q̇ ~ N(0, 1)``. This is the range where the closed
form itself is reliable in float64: it divides by up to κ⁴ and cancels, and its error is
governed by ``x = min_i |κ_i| d_i``. Measured (4000 states, |κ| log-uniform in
[0.05, 10]; worst normalised M error / per-entry relative M error / relative V q̇ error):
x ≥ 1: 3e-15 / 4e-14 / 5e-15; [0.2, 0.5): 5e-12 / 6e-11 / 4e-13; [0.1, 0.2): 9e-11 /
2e-10 / 1e-11; [0.05, 0.1): 2e-9 / 6e-9 / 2e-10; [0.02, 0.05): 9e-8 / 2e-5 / 4e-8. So the
1e-9 tolerance holds for x ≥ 0.1, which ``|κ_i| ≥ 1/m`` guarantees for d_i ≥ 0.1 m. (That
the disagreement below x = 0.1 is the closed form's float64 error and not the quadrature's
is shown in tests/test_continuum.py against a 80-digit mpmath evaluation of the same
closed form.)

Error measures (per state): M entries ``|ΔM_ij| / |M_ij|`` (worst entry) and, scale-free
across the blocks of different units, ``|ΔM_ij| / sqrt(M_ii M_jj)``; vectors
``max|Δ| / max|reference|``; skew residuals ``max|S + Sᵀ| / max|Ṁ|``.

V and dynamo's C
----------------
dynamo's ``coriolis_matrix`` is the Christoffel-symbol matrix
``C_ij = Σ_k ½(∂M_ij/∂q_k + ∂M_ik/∂q_j − ∂M_jk/∂q_i) q̇_k``. The paper's V (Appendix B) is
another factorisation of the same Coriolis/centripetal force. Both satisfy
``V q̇ = C q̇ = Ṁ q̇ − ∂K/∂q`` (the Euler–Lagrange bias; there is no gravity) and
``V + Vᵀ = C + Cᵀ = Ṁ`` (hence Ṁ − 2V and Ṁ − 2C are skew, Remark 1 / Appendix C).
Their difference ``W = V − C`` is therefore skew-symmetric and annihilates q̇
(``W q̇ = 0``) without being zero: the rows below check each of these facts.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core import engine
from dynamo.published import continuum as published
from dynamo.systems import continuum as model
from dynamo.systems import continuum_cc as model_cc
from dynamo.verification import agreement

SYSTEM = "continuum"
SYSTEM_CC = "continuum_cc"

#: |κ_i| range (1/m) and d_i range (m) of the compared states: min |κ_i| d_i ≥ 0.1.
KAPPA_RANGE = (1.0, 10.0)
D_RANGE = (0.1, 0.4)


def random_states(key, n):
    """``(q, qd)`` each ``(n, 6)`` in the closed form's reliable range (module docstring)."""
    kd, kk, ks, kv = jax.random.split(key, 4)
    d = jax.random.uniform(kd, (n, 3), minval=D_RANGE[0], maxval=D_RANGE[1])
    log_k = jax.random.uniform(kk, (n, 3), minval=np.log(KAPPA_RANGE[0]), maxval=np.log(KAPPA_RANGE[1]))
    sign = jnp.where(jax.random.bernoulli(ks, 0.5, (n, 3)), 1.0, -1.0)
    q = jnp.concatenate([d, sign * jnp.exp(log_k)], axis=1)
    qd = jax.random.normal(kv, (n, 6))
    return q, qd


def _rel(a, b):
    return jnp.max(jnp.abs(a - b)) / jnp.max(jnp.abs(b))


def _skew(S, scale):
    return jnp.max(jnp.abs(S + S.T)) / scale


def _invariants(L, q, qd, p):
    M = engine.mass_matrix(L, q, qd, p)
    C = engine.coriolis_matrix(L, q, qd, p)
    Mdot = engine.mass_matrix_dot(L, q, qd, p)
    b = engine.bias(L, q, qd, p)
    return M, C, Mdot, b


#: States per evaluation call. The 1000-state batch in one piece wedged XLA:CPU in 2 of 4
#: full test runs (before dynamo._runtime set PJRT_NPROC=1; the batched determinants below
#: are batched LAPACK LU calls, the deadlock described there). Chunks also bound memory.
CHUNK = 100


@functools.partial(jax.jit, static_argnums=(1,))
def _states(key, n):
    q, qd = random_states(key, n)
    key_cc = jax.random.fold_in(key, 1)
    q_cc = model.sample_q(key_cc, (n,))
    qd_cc = jax.random.normal(jax.random.fold_in(key_cc, 1), (n, 6))
    return q, qd, q_cc, qd_cc


def _errors(key, n):
    """Per-state errors of both models, evaluated ``CHUNK`` states per call (NumPy dicts)."""
    states = [np.asarray(x) for x in _states(key, n)]
    parts = [_chunk_errors(*(x[i : i + CHUNK] for x in states)) for i in range(0, n, CHUNK)]
    return tuple({k: np.concatenate([np.asarray(part[j][k]) for part in parts]) for k in parts[0][j]} for j in range(2))


@jax.jit
def _chunk_errors(q, qd, q_cc, qd_cc):
    p = {k: jnp.asarray(v) for k, v in model.PARAMS.items()}

    def per_state(q, qd):
        M, C, Mdot, b = _invariants(model.lagrangian, q, qd, p)
        Mp = published.mass_matrix(q, p)
        V = published.v_matrix(q, qd, p)
        diag = jnp.sqrt(jnp.abs(jnp.diag(Mp)))
        W = V - C
        return {
            "M entries vs eqs 32-78 (per-entry relative)": jnp.max(jnp.abs(M - Mp) / jnp.abs(Mp)),
            "M vs eqs 32-78 (normalised by sqrt(M_ii M_jj))": jnp.max(jnp.abs(M - Mp) / jnp.outer(diag, diag)),
            "V qd (eqs 79-114) vs dynamo bias": _rel(b, V @ qd),
            "C qd (Christoffel) vs V qd": _rel(C @ qd, V @ qd),
            "bias = C qd": _rel(b, C @ qd),
            "Mdot - 2V skew-symmetric (printed V, Remark 1)": _skew(Mdot - 2 * V, jnp.max(jnp.abs(Mdot))),
            "Mdot - 2C skew-symmetric": _skew(Mdot - 2 * C, jnp.max(jnp.abs(Mdot))),
            "V - C skew-symmetric": _skew(W, jnp.max(jnp.abs(Mdot))),
            "M symmetric": jnp.max(jnp.abs(M - M.T)) / jnp.max(jnp.abs(M)),
            "det M > 0 (1 where det M <= 0, else 0)": (jnp.linalg.det(M) <= 0).astype(q.dtype),
            "printed det M > 0 (1 where det <= 0, else 0)": (jnp.linalg.det(Mp) <= 0).astype(q.dtype),
            # informational size of V − C (it is not zero): max|W| / max|C|
            "V - C differs from 0 (max|V - C| / max|C|)": jnp.max(jnp.abs(W)) / jnp.max(jnp.abs(C)),
        }

    def per_state_cc(q, qd):
        M, C, Mdot, b = _invariants(model_cc.lagrangian, q, qd, p)
        return {
            "bias = C qd": _rel(b, C @ qd),
            "Mdot - 2C skew-symmetric": _skew(Mdot - 2 * C, jnp.max(jnp.abs(Mdot))),
            "M symmetric": jnp.max(jnp.abs(M - M.T)) / jnp.max(jnp.abs(M)),
            "det M > 0 (1 where det M <= 0, else 0)": (jnp.linalg.det(M) <= 0).astype(q.dtype),
            "energy = 1/2 qd M qd": jnp.abs(engine.energy(model_cc.lagrangian, q, qd, p) - 0.5 * qd @ M @ qd)
            / (0.5 * qd @ M @ qd),
        }

    return jax.vmap(per_state)(q, qd), jax.vmap(per_state_cc)(q_cc, qd_cc)


#: (check, tolerance) of the paper comparison; the tolerances are the issue's.
TOLERANCES = {
    "M entries vs eqs 32-78 (per-entry relative)": 1e-9,
    "M vs eqs 32-78 (normalised by sqrt(M_ii M_jj))": 1e-9,
    "V qd (eqs 79-114) vs dynamo bias": 1e-9,
    "C qd (Christoffel) vs V qd": 1e-9,
    "bias = C qd": 1e-12,
    "Mdot - 2V skew-symmetric (printed V, Remark 1)": 1e-9,
    "Mdot - 2C skew-symmetric": 1e-12,
    "V - C skew-symmetric": 1e-9,
    "M symmetric": 1e-14,
    "det M > 0 (1 where det M <= 0, else 0)": 0.5,
    "printed det M > 0 (1 where det <= 0, else 0)": 0.5,
}

TOLERANCES_CC = {
    "bias = C qd": 1e-12,
    "Mdot - 2C skew-symmetric": 1e-12,
    "M symmetric": 1e-14,
    "det M > 0 (1 where det M <= 0, else 0)": 0.5,
    "energy = 1/2 qd M qd": 1e-12,
}


def checks(n_states: int = 1000, seed: int = 0):
    """The continuum rows of ``dynamo verify`` (``n_states`` random states per system)."""
    errs, errs_cc = _errors(jax.random.PRNGKey(seed), int(n_states))
    errs = {k: np.asarray(v) for k, v in errs.items()}
    errs_cc = {k: np.asarray(v) for k, v in errs_cc.items()}
    note_range = "states: d_i in [0.1, 0.4] m, |kappa_i| in [1, 10] 1/m (min |kappa_i| d_i >= 0.1)"
    rows = [agreement(SYSTEM, name, errs[name], tol, note_range) for name, tol in TOLERANCES.items()]
    # V ≠ C, yet V qd = C qd: in every state max|V − C| is a visible fraction of max|C|.
    rows.append(
        agreement(
            SYSTEM,
            "V differs from C (max|C| / max|V - C| per state)",
            1.0 / errs["V - C differs from 0 (max|V - C| / max|C|)"],
            1e3,
            "V is not the Christoffel C (S5); V - C is skew and annihilates qd",
        )
    )
    note_cc = "states: the system sampler, d_i in [0.1, 0.4] m, kappa_i in [-10, 10] 1/m"
    rows += [agreement(SYSTEM_CC, name, errs_cc[name], tol, note_cc) for name, tol in TOLERANCES_CC.items()]
    return rows
