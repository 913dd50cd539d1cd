"""GOLD C-Arm: autodiff dynamics against Appendix A and eqs 2.25–2.27, and against MuJoCo.

Everything runs in float64 over random states drawn uniformly inside the joint limits
(|q̇| ≤ 1 rad/s or m/s, |q̈| ≤ 2), in one jitted, vmapped call. Errors are per state:

* matrices: ``max_ij |ΔM_ij| / √(M_ii M_jj)`` with the diagonal of the thesis's general
  formula eq 2.25 (every entry is measured against its own natural scale, whatever its
  unit: kg, kg m or kg m²);
* vectors: ``max_i |Δv_i| / s_i`` with ``s_i = max over the batch of |v_i|`` of the
  reference, floored at 1e-3 of the largest entry's (G1 and G2 vanish identically).

Appendix A is printed only partly legibly (``dynamo.published.carm``): M22 and M23 and the
whole of V are illegible and are not compared with the Appendix (errata CA-4, CA-5); C q̇
is compared with the thesis's printed general formula eq 2.26 instead. The printed G3, G4
are wrong (erratum CA-1): they are shown to disagree with dynamo, MuJoCo and eq 2.27, and
to equal eq 2.27 evaluated with the COM padded by 0 instead of 1.
"""

from __future__ import annotations

import functools
import importlib.util

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core import engine
from dynamo.published import carm as published
from dynamo.systems import carm as model
from dynamo.verification import agreement, erratum

SYSTEM = "carm"
REL = 1e-10
_ENTRY_FLOOR = 1e-3
_LEGIBLE_M = np.ones((6, 6), bool)
for _ij in published.ILLEGIBLE_M_ENTRIES:
    _LEGIBLE_M[_ij] = False
_G_LEGIBLE_AND_RIGHT = np.array([0, 1, 4, 5])  # G1, G2, G5, G6 (0-based); G3, G4: erratum CA-1
_G_WRONG = np.array([2, 3])


def gravity_g3_g4_corrected(q, p):
    """Erratum CA-1, corrected form: the printed G (A.4) plus the frame-origin terms it drops.

    Frame 4's origin sits at Y_B = −C3 L1 and frames 5, 6 at Y_B = −(C3 L1 − S34 L2)
    (eq 2.3), so eq 2.27 with COM_j as a point adds −g̃ Σ_j m_j ∂Y_j/∂θ_i:
    G3 += −g ((m4 + m5 + m6) L1 S3 + (m5 + m6) L2 C34),  G4 += −g (m5 + m6) L2 C34.
    SI in and out (N m). ``(6,)``.
    """
    G = published.gravity_vector(q, p)
    S3, C34 = jnp.sin(q[2]), jnp.cos(q[2] + q[3])
    m456, m56 = p["m4"] + p["m5"] + p["m6"], p["m5"] + p["m6"]
    return G.at[2].add(-p["g"] * (m456 * p["L1"] * S3 + m56 * p["L2"] * C34)).at[3].add(-p["g"] * m56 * p["L2"] * C34)


def v6_corrected(q, qd, p):
    """Erratum CA-2, corrected form: V6 as read (A.3f) with its θ̇3 θ̇5 term doubled.

    The printed term is ``(1/32)·16·X35 θ̇3 θ̇5`` with
    ``X35 = 2 C5 (I6xz C6 − I6yz S6) − S5 (I6zz + (I6yy − I6xx) C66 − 2 I6xy S66)``;
    eq 2.26 gives ``X35 θ̇3 θ̇5``, so ``½ X35 θ̇3 θ̇5`` is added. SI (N m), scalar.
    """
    C5, S5, C6, S6 = jnp.cos(q[4]), jnp.sin(q[4]), jnp.cos(q[5]), jnp.sin(q[5])
    C66, S66 = jnp.cos(2 * q[5]), jnp.sin(2 * q[5])
    X35 = 2 * C5 * (p["I6xz"] * C6 - p["I6yz"] * S6) - S5 * (
        p["I6zz"] + (p["I6yy"] - p["I6xx"]) * C66 - 2 * p["I6xy"] * S66
    )
    return published.v6_best_reading(q, qd, p, s66_term=None) + 0.5 * X35 * qd[2] * qd[4]


def random_states(key, n):
    """``(q, qd, qdd)`` each ``(n, 6)``: q uniform in the joint limits, |q̇| ≤ 1, |q̈| ≤ 2."""
    kq, kv, ka = jax.random.split(key, 3)
    q = model.sample_q(kq, (n,))
    qd = jax.random.uniform(kv, (n, 6), q.dtype, -1.0, 1.0)
    qdd = jax.random.uniform(ka, (n, 6), q.dtype, -2.0, 2.0)
    return q, qd, qdd


@functools.partial(jax.jit, static_argnums=(1,))
def _values(key, n):
    """Per-state dynamo and published quantities, one compiled function."""
    L = model.lagrangian
    p = {k: jnp.asarray(v, jnp.float64) for k, v in model.PARAMS.items()}
    q, qd, qdd = random_states(key, n)
    qd_no35 = qd.at[:, 2].multiply(jnp.where(jnp.arange(n) % 2 == 0, 0.0, 1.0))
    qd_no35 = qd_no35.at[:, 4].multiply(jnp.where(jnp.arange(n) % 2 == 0, 1.0, 0.0))

    def per_state(q, qd, qdd, qd_no35):
        M = engine.mass_matrix(L, q, qd, p)
        C = engine.coriolis_matrix(L, q, qd, p)
        G = engine.gravity(L, q, p)
        Mdot = engine.mass_matrix_dot(L, q, qd, p)
        M25 = published.mass_matrix_eq2_25(q, p)
        V26 = published.coriolis_vector_eq2_26(q, qd, p)
        G27 = published.gravity_vector_eq2_27(q, p, com_homogeneous=1.0)
        return {
            "M": M,
            "C": C,
            "G": G,
            "Mdot": Mdot,
            "bias": engine.bias(L, q, qd, p),
            "tau": engine.inverse_dynamics(L, q, qd, qdd, p),
            "M_appendix": published.mass_matrix(q, p),
            "M_eq2_25": M25,
            "V_eq2_26": V26,
            "G_appendix": published.gravity_vector(q, p),
            "G_eq2_27": G27,
            "G_eq2_27_com_padded_0": published.gravity_vector_eq2_27(q, p, com_homogeneous=0.0),
            "tau_eq2_29": M25 @ qdd + V26 + G27,
            # V6 as read (A.3f; with the published I6xy = I6yz = 0 its three readings coincide)
            "V6_read": published.v6_best_reading(q, qd, p, s66_term=None),
            "V6_corrected": v6_corrected(q, qd, p),
            "G_corrected": gravity_g3_g4_corrected(q, p),
            "V6_read_no35": published.v6_best_reading(q, qd_no35, p, s66_term=None),
            "Cqd_no35": engine.bias(L, q, qd_no35, p) - G,
        }

    out = jax.vmap(per_state)(q, qd, qdd, qd_no35)
    out.update(q=q, qd=qd, qdd=qdd)
    return out


def _matrix_err(A, B, scale_matrix, mask=None):
    d = np.sqrt(np.einsum("bii->bi", scale_matrix))
    e = np.abs(A - B) / (d[:, :, None] * d[:, None, :])
    if mask is not None:
        e = e[:, mask]
    return e.reshape(len(A), -1).max(axis=1)


def _vector_err(x, ref, entries=None):
    x, ref = np.atleast_2d(x.T).T, np.atleast_2d(ref.T).T
    # An entry that vanishes identically (G1, G2) is measured against 1e-3 of the largest.
    scale = np.maximum(np.abs(ref).max(axis=0), _ENTRY_FLOOR * np.abs(ref).max())
    e = np.abs(x - ref) / scale
    if entries is not None:
        e = e[:, entries]
    return e.max(axis=1)


def _skew_residual(Mdot, C):
    S = Mdot - 2 * C
    scale = np.abs(Mdot).max(axis=(1, 2)) + 2 * np.abs(C).max(axis=(1, 2))
    return np.abs(S + np.swapaxes(S, 1, 2)).max(axis=(1, 2)) / scale


def mujoco_values(q, qd):
    """``M (n, 6, 6)``, ``qfrc_bias (n, 6)`` and gravity ``(n, 6)`` of MuJoCo on the exported MJCF."""
    import mujoco

    from dynamo import _mjcf

    m = _mjcf.mujoco_model(SYSTEM)
    d = mujoco.MjData(m)
    n = len(q)
    Ms, biases, gravs = np.zeros((n, 6, 6)), np.zeros((n, 6)), np.zeros((n, 6))
    for k in range(n):
        for vel, out in ((qd[k], biases), (np.zeros(6), gravs)):
            d.qpos[:], d.qvel[:] = q[k], vel
            mujoco.mj_forward(m, d)
            out[k] = d.qfrc_bias
        mujoco.mj_fullM(m, d, Ms[k])
    return Ms, biases, gravs


def checks(n_states: int = 1000, seed: int = 0):
    """The C-Arm rows of ``dynamo verify``: dynamics, plus the kinematics module's rows if present."""
    rows = dynamics_checks(n_states, seed)
    if importlib.util.find_spec("dynamo.verification.carm_kinematics") is not None:
        from dynamo.verification import carm_kinematics

        rows += list(carm_kinematics.checks(n_states=n_states, seed=seed))
    return rows


def dynamics_checks(n_states: int = 1000, seed: int = 0):
    """The dynamics rows: Appendix A, eqs 2.25-2.29, invariants, MuJoCo."""
    v = {k: np.asarray(x) for k, x in _values(jax.random.PRNGKey(seed), int(n_states)).items()}
    M25 = v["M_eq2_25"]
    rows = [
        agreement(
            SYSTEM,
            "M vs Appendix A.1 (legible: all but M22, M23)",
            _matrix_err(v["M"], v["M_appendix"], M25, _LEGIBLE_M),
            REL,
            "M22 (A.2h) and M23 = M32 (A.2g) are illegible (erratum CA-4); per entry / sqrt(Mii Mjj)",
        ),
        agreement(SYSTEM, "M vs eq 2.25 (all entries)", _matrix_err(v["M"], M25, M25), REL),
        agreement(
            SYSTEM,
            "C qd vs eq 2.26",
            _vector_err(np.einsum("bij,bj->bi", v["C"], v["qd"]), v["V_eq2_26"]),
            REL,
            "all of V in Appendix A.2 is illegible (erratum CA-5); eq 2.26 is the printed general form",
        ),
        agreement(
            SYSTEM, "G1, G2, G5, G6 vs Appendix A.3", _vector_err(v["G"], v["G_appendix"], _G_LEGIBLE_AND_RIGHT), REL
        ),
        agreement(SYSTEM, "G vs eq 2.27 (COM as a point, 4th component 1)", _vector_err(v["G"], v["G_eq2_27"]), REL),
        erratum(
            SYSTEM,
            "printed G3, G4 (A.4c, A.4d) vs dynamo G",
            _vector_err(v["G_appendix"], v["G"], _G_WRONG),
            1e-3,
            "erratum CA-1: the printed G3, G4 drop the L1, L2 terms (MuJoCo and Pinocchio side with dynamo)",
        ),
        agreement(
            SYSTEM,
            "G3, G4 corrected (CA-1: printed + frame-origin terms) vs dynamo G",
            _vector_err(v["G_corrected"], v["G"]),
            REL,
        ),
        agreement(
            SYSTEM,
            "printed G3, G4 = eq 2.27 with COM padded by 0 (origin of CA-1)",
            _vector_err(v["G_appendix"], v["G_eq2_27_com_padded_0"], _G_WRONG),
            REL,
        ),
        agreement(
            SYSTEM,
            "V6 as read (A.3f) vs C qd, states with qd3*qd5 = 0",
            _vector_err(v["V6_read_no35"], v["Cqd_no35"][:, 5]),
            REL,
            "V6 is officially illegible (one term ambiguous, erratum CA-5); informative",
        ),
        erratum(
            SYSTEM,
            "V6 as read (A.3f): qd3*qd5 term vs C qd",
            _vector_err(v["V6_read"], np.einsum("bij,bj->bi", v["C"], v["qd"])[:, 5]),
            1e-3,
            "erratum CA-2: the printed qd3*qd5 term of V6 has half the weight that eq 2.26 gives",
        ),
        agreement(
            SYSTEM,
            "V6 corrected (CA-2: qd3*qd5 term doubled) vs C qd",
            _vector_err(v["V6_corrected"], np.einsum("bij,bj->bi", v["C"], v["qd"])[:, 5]),
            REL,
        ),
        agreement(
            SYSTEM, "inverse dynamics vs eq 2.29 with eqs 2.25-2.27", _vector_err(v["tau"], v["tau_eq2_29"]), REL
        ),
        agreement(
            SYSTEM, "bias = C qd + G", _vector_err(v["bias"], np.einsum("bij,bj->bi", v["C"], v["qd"]) + v["G"]), 1e-12
        ),
        agreement(SYSTEM, "Mdot - 2C skew-symmetric", _skew_residual(v["Mdot"], v["C"]), 1e-12),
        agreement(
            SYSTEM,
            "M symmetric positive definite: min eigenvalue > 0 (kg, kg m^2)",
            [0.0 if np.linalg.eigvalsh(M25).min() > 0 and np.linalg.eigvalsh(v["M"]).min() > 0 else 1.0],
            0.0,
        ),
    ]
    Mm, bias_m, grav_m = mujoco_values(v["q"], v["qd"])
    rows += [
        agreement(SYSTEM, "M vs MuJoCo mj_fullM (exported MJCF)", _matrix_err(v["M"], Mm, M25), REL),
        agreement(SYSTEM, "bias vs MuJoCo qfrc_bias", _vector_err(v["bias"], bias_m), REL),
        agreement(SYSTEM, "G vs MuJoCo qfrc_bias at qd = 0", _vector_err(v["G"], grav_m), REL),
        erratum(
            SYSTEM,
            "printed G3, G4 vs MuJoCo gravity",
            _vector_err(v["G_appendix"], grav_m, _G_WRONG),
            1e-3,
            "erratum CA-1, independent engine",
        ),
    ]
    return rows
