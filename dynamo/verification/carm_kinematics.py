"""C-Arm kinematics rows for ``dynamo verify carm`` (not registered on its own).

``dynamo.verification.carm`` (the dynamics checks) calls :func:`checks` and concatenates
the rows.  Oracles: the printed eqs 2.3-2.6, 2.19, 2.21 (``dynamo.published.carm``), a
product-of-exponentials model built from the zero pose, and the erratum checks of
Chapter 3 (``docs/errata.md (C-Arm kinematics)``).  Float64, one jitted vmapped call.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core.kinematics import prismatic_twist, product_of_exponentials, revolute_twist
from dynamo.published import carm as published
from dynamo.systems import carm_ik
from dynamo.systems import carm_kinematics as ck
from dynamo.systems.carm_params import PUBLISHED_PARAMS
from dynamo.verification import agreement, erratum

SYSTEM = "carm"


@functools.partial(jax.jit, static_argnums=(1,))
def _errors(key, n):
    P = {k: jnp.asarray(v) for k, v in PUBLISHED_PARAMS.items()}
    T0 = ck.link_transforms(jnp.zeros(6), P)
    twists = jnp.stack(
        [prismatic_twist(T0[0, :3, 2])] + [revolute_twist(T0[i, :3, 2], T0[i, :3, 3]) for i in range(1, 6)]
    )
    q = ck.sample_q(key, (n,))
    scale_det = P["L1"] * (P["L1"] + P["L2"])

    def one(q):
        T = ck.forward_kinematics(q, P)
        J = ck.jacobian(q, P)
        L1, L2 = P["L1"], P["L2"]
        s3, c3, s4, c4 = jnp.sin(q[2]), jnp.cos(q[2]), jnp.sin(q[3]), jnp.cos(q[3])
        u = jnp.cos(q[1]) * T[0, 3] + jnp.sin(q[1]) * (T[2, 3] - q[0])
        a, b = L1 - s4 * L2, c4 * L2
        return {
            "fk_vs_eq2.3": jnp.max(jnp.abs(T - published.forward_kinematics(q, P))),
            "fk_vs_poe": jnp.max(jnp.abs(T - product_of_exponentials(twists, q, T0[-1]))),
            "port_vs_eq2.5": jnp.max(jnp.abs(ck.base_to_port(q, P) - published.base_to_port(q, P))),
            "jacobian_vs_eq2.19": jnp.max(jnp.abs(J - published.jacobian(q, P))),
            "det_vs_eq2.21": jnp.abs(jnp.linalg.det(J) - published.jacobian_determinant(q, P)) / scale_det,
            "eq3.16b_printed": jnp.abs(a * c3 + b * s3 - u),
            "eq3.16b_corrected": jnp.abs(a * s3 + b * c3 - u),
        }

    return jax.vmap(one)(q)


def checks(n_states: int = 1000, seed: int = 0):
    """Kinematic verification rows (``CheckResult``) over ``n_states`` random joint vectors."""
    e = {k: np.asarray(v) for k, v in _errors(jax.random.PRNGKey(seed + 101), n_states).items()}
    rows = [
        agreement(SYSTEM, "FK: DH chain vs printed eq 2.3 (abs, m)", e["fk_vs_eq2.3"], 1e-13),
        agreement(SYSTEM, "FK: DH chain vs product of exponentials (abs, m)", e["fk_vs_poe"], 1e-13),
        agreement(SYSTEM, "port transform vs eq 2.4/2.5 (abs, m)", e["port_vs_eq2.5"], 1e-13),
        agreement(SYSTEM, "Jacobian: autodiff vs printed eq 2.19 (abs)", e["jacobian_vs_eq2.19"], 1e-13),
        agreement(SYSTEM, "det J vs printed eq 2.21 (rel. to L1(L1+L2))", e["det_vs_eq2.21"], 1e-13),
        agreement(SYSTEM, "eq 3.16b corrected: (L1-S4L2)S3+(C4L2)C3 (m)", e["eq3.16b_corrected"], 1e-13),
        erratum(
            SYSTEM,
            "eq 3.16b as printed: (L1-S4L2)C3+(C4L2)S3 (m)",
            e["eq3.16b_printed"],
            1e-6,
            "printed eq 3.16b swaps S3 and C3; eq 3.17 follows the corrected form",
        ),
    ]
    # Singular poses of Section 2.2.5: margin vanishes on one example per listed row.
    L1, L2 = PUBLISHED_PARAMS["L1"], PUBLISHED_PARAMS["L2"]
    a4 = float(np.arcsin(L1 / L2))
    t3p, t3m = float(np.arctan2(L2, -L1)), float(np.arctan2(-L2, -L1))
    examples = np.array(
        [
            [1, np.pi / 2, 0, 0.3, 0.4, 0.5],
            [1, 0, 0.2, np.pi / 2, 0.4, 0.5],
            [1, 0, 0.2, np.pi / 2 - 0.2, 0.4, 0.5],
            [1, 0, 0.2, 0.3, np.pi / 2, 0.5],
            [1, np.pi / 2, 0.2, 0.3, 0, 0.5],
            [1, 0.1, 0, np.pi / 2, 0.4, 0.5],
            [1, 0.1, 0, 0.3, np.pi / 2, 0.5],
            [1, 0.1, 0.2, np.pi / 2, 0, 0.5],
            [1, 0.1, 0.2, np.pi / 2 - 0.2, 0, 0.5],
            [1, np.pi / 2, np.pi / 2, a4, 0.4, 0.5],
            [1, 0.1, np.pi / 2, a4, np.pi / 2, 0.5],
            [1, 0, np.pi / 2, 0, 0.4, 0.5],
            [1, 0.1, np.pi / 2, 0, 0, 0.5],
            [1, np.pi / 2, t3p, 0, 0.4, 0.5],
            [1, 0.1, t3p, 0, np.pi / 2, 0.5],
            [1, np.pi / 2, t3m, np.pi, 0.4, 0.5],
            [1, 0.1, t3m, np.pi, np.pi / 2, 0.5],
        ]
    )
    margin = np.asarray(jax.jit(jax.vmap(lambda q: ck.singularity_margin(q, PUBLISHED_PARAMS)))(jnp.asarray(examples)))
    rows.append(agreement(SYSTEM, "det J = 0 on the 17 singular poses of Sec 2.2.5 (rel.)", margin, 1e-14))
    # Thesis IK on a few validation points (Table 3.3): FK(IK(x)) = x.
    qv = carm_ik.validation_joint_points()[:: max(1, 15900 // 32)][:32]
    Tv = jax.vmap(lambda q: ck.forward_kinematics(q, PUBLISHED_PARAMS))(jnp.asarray(qv))
    res = carm_ik.solve_batch(Tv, PUBLISHED_PARAMS, batch_size=32, chunk=32)
    rows.append(
        agreement(SYSTEM, "thesis IK on 32 validation points: J (eq 3.25)", np.asarray(res.best_J), carm_ik.J_THRESHOLD)
    )
    return rows
