"""Flexible-joint 2-RRR planar parallel manipulator (Korkmaz 2006, Chapter 5), system "flexpar".

Coordinates ``q = (θ1, θ2, θ3, θ4, θ5, φ1, φ2, φ3)`` (rad), eqs 5.1–5.6: the link-side
joint angles of the open tree obtained by disconnecting joint F (θ1 at A and θ2 at B
absolute, θ3, θ4, θ5 relative to the previous link) and the link-side rotor angles
φ_i = τ_i / r_i of the three flexible drives (eq 2.5). Actuated joints: θ1, θ2, θ3.

Model (written here from the geometry; the printed forms live in dynamo.published.flexpar)
----------------------------------------------------------------------------------------
* Links 1–4 are bodies with frames at their proximal joints A, B, C, D and centres of mass
  at mid-length; link 5 (the platform, frame at E) has its centre of mass at distance g5
  and angle β from EF. Each body's T and V come from ``rigid_body_energies``.
* Rotors (Chapter 2, Spong's assumptions 1–3): rotor i spins by r_i φ̇_i relative to the
  link it is mounted on; its kinetic energy is ½ r_i² I^r_i φ̇_i² (eq 2.20, the cross term
  with the carrier is neglected, assumption 2). Rotors 1, 2 sit on the base; rotor 3 (mass
  m3A) rides on link 1 at C, which adds ½(m3A L1² + I3r) θ̇1² (eq 5.38) and m3A g y_C.
* Drive springs ½ K_i (φ_i − θ_i)² (eqs 2.23, 5.61–5.63); gravity along −y (eq 5.56).
* Dissipation (eqs 5.73–5.77) is the passive force ``−∂D/∂q̇`` (autodiff of D), the
  torques after the speed reduction act on φ (eq 2.32): ``input_map`` = [0; I₃].
* Loop closure at F (eqs 5.86–5.87): ``constraints(q, p) = 0`` (2,), its Jacobian by
  autodiff. The constrained dynamics use Lagrange multipliers with Baumgarte
  stabilisation (dynamo._core.constraints): :func:`constrained_qdd`. Constraint drift
  along rollouts is tested (tests/test_flexpar.py): ≤ 1e-10 m over the CT runs.

Identification (:data:`IDENTIFICATION`, experiment ``identify_flexpar``)
-----------------------------------------------------------------------
π has 30 entries that enter τ of the tree linearly: masses and centroidal inertias of links
1–4 (centre of mass at mid-length, a model assumption), link 5's mass, first moments
``h5 = m5L g5 (cos β, sin β)`` and inertia about E ``I5E = I5zz + m5L g5²`` (g5 and β enter
non-linearly; this reparametrization makes them linear), the rotor carriers m1A..m3A, rotor
inertias I^r_i, springs K_i, dampers D1..D6 and rotor dampers D^r_i. Lengths, gear ratios
(they enter squared) and g are known. The loop-closure forces are not measured, so the
equations used are ``P Y π = P B u`` with ``P = Wᵀ`` (:func:`identification_projection`):
the link rows have right side 0, the rotor rows u. Rank: 26 for the tree, 25 for the closed
chain (tests/test_identify_flexpar.py derives the 5 null vectors: rotors 1, 2 on the base,
m3A and m5L as point masses at the ends of links 1 and 3, and a mass moved from E to F).

Variant "thesis" (:func:`make_system`): the thesis's generalized forces drop the Ṁθ̇ part of
d/dt ∂K/∂θ̇ (FP-1) and copy the θ2 gravity terms into the θ4 row (FP-2, eq 5.68). That
model is not Lagrangian; it is offered as a passive-force correction on top of the
correct one, only to say which thesis numbers it reproduces (docs/errata.md (flexpar)).
"""

from __future__ import annotations

import math
from typing import Dict

import jax
import jax.numpy as jnp

from dynamo._core import engine
from dynamo._core.constraints import constrained_forward_dynamics, constraint_bias
from dynamo._core.kinematics import rotation_about
from dynamo._core.rigid_body import parallel_axis, rigid_body_energies
from dynamo.errors import DynamoError, InputError
from dynamo.systems._system import IdentificationSpec, System

DEG = math.pi / 180.0

# Tables 5.2–5.4 (SI; α, β converted from degrees), keyed by the thesis's symbols
# (Table 5.4's D_i' are the rotor dampings Dr_i of eq 5.75).
PARAMS: Dict[str, float] = {
    "L1": 1.0,
    "L2": 1.0,
    "L3": 1.0,
    "L4": 1.0,
    "L5": 1.5,
    "d0": 1.8,
    "g5": 0.75,
    "d5": 0.8,
    "alpha": 20.0 * DEG,
    "beta": 7.0 * DEG,
    "m1L": 10.0,
    "m2L": 10.0,
    "m3L": 10.0,
    "m4L": 10.0,
    "m5L": 15.0,
    "m1A": 1.2,
    "m2A": 1.2,
    "m3A": 1.2,
    "I1r": 7.0e-5,
    "I2r": 8.0e-5,
    "I3r": 9.0e-5,
    "r1": 100.0,
    "r2": 100.0,
    "r3": 100.0,
    "D1": 0.0355,
    "D2": 0.0379,
    "D3": 0.0402,
    "D4": 0.0200,
    "D5": 0.0200,
    "D6": 0.0200,
    "Dr1": 0.0003,
    "Dr2": 0.0003,
    "Dr3": 0.0003,
    "K1": 5000.0,
    "K2": 5000.0,
    "K3": 5000.0,
    # --- CHOSEN: the thesis gives no values for these (override freely) ---------------
    # centroidal inertias: slender rods m L²/12 (links 1–4) and a rod of length L5 (link 5)
    "I1zz": 10.0 / 12.0,
    "I2zz": 10.0 / 12.0,
    "I3zz": 10.0 / 12.0,
    "I4zz": 10.0 / 12.0,
    "I5zz": 15.0 * 1.5**2 / 12.0,
    "g": 9.81,
}
CHOSEN = ("I1zz", "I2zz", "I3zz", "I4zz", "I5zz", "g")

UNITS = {k: "m" for k in ("L1", "L2", "L3", "L4", "L5", "d0", "g5", "d5")}
UNITS.update(alpha="rad", beta="rad", g="m/s^2", r1="1", r2="1", r3="1")
UNITS.update({k: "kg" for k in PARAMS if k.startswith("m")})
UNITS.update({k: "kg m^2" for k in ("I1zz", "I2zz", "I3zz", "I4zz", "I5zz", "I1r", "I2r", "I3r")})
UNITS.update({f"D{i}": "N m s/rad" for i in range(1, 7)})
UNITS.update({f"Dr{i}": "N m s/rad (motor side)" for i in range(1, 4)})
UNITS.update({f"K{i}": "N m/rad" for i in range(1, 4)})

Q_NAMES = ("theta1", "theta2", "theta3", "theta4", "theta5", "phi1", "phi2", "phi3")
ACTUATED = (0, 1, 2)
UNACTUATED = (3, 4)
Z_AXIS = jnp.array([0.0, 0.0, 1.0])


class SingularityError(DynamoError, FloatingPointError):
    """A configuration, rollout or controller reached a singularity (message names which)."""


# ----------------------------------------------------------------------------- geometry
def _e(angle):
    return jnp.stack([jnp.cos(angle), jnp.sin(angle)])


def absolute_angles(theta):
    """Absolute link angles ``(θ1, θ2, θ13, θ24, θ135)`` of links 1–5 (rad)."""
    return jnp.stack([theta[0], theta[1], theta[0] + theta[2], theta[1] + theta[3], theta[0] + theta[2] + theta[4]])


def joint_points(theta, p):
    """Planar points (2,) in m: A, B, C, D, E, F via leg 1 (E + L5 e135), F via leg 2, P, G5."""
    a1, a2, a13, a24, a135 = (absolute_angles(theta)[i] for i in range(5))
    zero = 0.0 * a1
    A = jnp.stack([zero, zero])
    B = jnp.stack([p["d0"] + zero, zero])
    C = A + p["L1"] * _e(a1)
    D = B + p["L2"] * _e(a2)
    E = C + p["L3"] * _e(a13)
    return {
        "A": A,
        "B": B,
        "C": C,
        "D": D,
        "E": E,
        "F1": E + p["L5"] * _e(a135),
        "F2": D + p["L4"] * _e(a24),
        "P": E + p["d5"] * _e(a135 + p["alpha"]),
        "G5": E + p["g5"] * _e(a135 + p["beta"]),
    }


def constraints(q, p):
    """Loop closure at F (eqs 5.86–5.87): F(leg 1) − F(leg 2) ``(2,)`` in m; ``q`` (5,) or (8,)."""
    pts = joint_points(q[:5], p)
    return pts["F1"] - pts["F2"]


def task_coordinates(theta, p):
    """Task coordinates x = (x_p, y_p, σ) (eqs 5.142–5.144): tip P (m) and platform angle (rad)."""
    pts = joint_points(theta[:5], p)
    return jnp.concatenate([pts["P"], absolute_angles(theta)[4:5]])


# ---------------------------------------------------------------------------- Lagrangian
def _pose(angle_fn, origin_fn):
    def pose(q):
        o = origin_fn(q)
        return rotation_about(Z_AXIS, angle_fn(q)), jnp.concatenate([o, jnp.zeros(1, o.dtype)])

    return pose


def _bodies(p, dtype):
    """``[(pose, mass, com (3,), inertia about frame origin (3, 3))]`` of the moving bodies.

    Each pose function computes only its own frame (small graphs compile fast).
    """

    def rod(m, length, izz):
        com = jnp.stack([length / 2, 0.0 * length, 0.0 * length]).astype(dtype)
        return m, com, parallel_axis(jnp.diag(jnp.stack([0.0 * izz, 0.0 * izz, izz])).astype(dtype), m, com)

    def frame(angle, origin):
        return rotation_about(Z_AXIS, angle), jnp.concatenate([origin, jnp.zeros(1, origin.dtype)])

    B = jnp.stack([p["d0"], 0.0 * p["d0"]])
    pose1 = lambda q: frame(q[0], jnp.zeros(2, q.dtype))  # noqa: E731
    pose2 = lambda q: frame(q[1], B.astype(q.dtype))  # noqa: E731
    C_of = lambda q: p["L1"] * _e(q[0])  # noqa: E731
    pose3 = lambda q: frame(q[0] + q[2], C_of(q))  # noqa: E731
    pose4 = lambda q: frame(q[1] + q[3], B + p["L2"] * _e(q[1]))  # noqa: E731
    pose5 = lambda q: frame(q[0] + q[2] + q[4], C_of(q) + p["L3"] * _e(q[0] + q[2]))  # noqa: E731
    pose_rotor3 = lambda q: frame(q[0], C_of(q))  # noqa: E731
    com5 = p["g5"] * jnp.stack([jnp.cos(p["beta"]), jnp.sin(p["beta"]), 0.0 * p["beta"]]).astype(dtype)
    I5 = parallel_axis(jnp.diag(jnp.stack([0.0 * p["I5zz"], 0.0 * p["I5zz"], p["I5zz"]])).astype(dtype), p["m5L"], com5)
    z3 = jnp.zeros(3, dtype)
    Ir3 = jnp.diag(jnp.stack([0.0 * p["I3r"], 0.0 * p["I3r"], p["I3r"]])).astype(dtype)
    return [
        (pose1, *rod(p["m1L"], p["L1"], p["I1zz"])),
        (pose2, *rod(p["m2L"], p["L2"], p["I2zz"])),
        (pose3, *rod(p["m3L"], p["L3"], p["I3zz"])),
        (pose4, *rod(p["m4L"], p["L4"], p["I4zz"])),
        (pose5, p["m5L"], com5, I5),
        # rotor 3 and its reducer ride on link 1 at C (eq 5.38); rotors 1, 2 are fixed.
        (pose_rotor3, p["m3A"], z3, Ir3),
    ]


def rotor_inertias(p):
    """``diag(r_i² I^r_i)`` entries (3,) of the rotor coordinates, kg·m² (eq 2.45)."""
    return jnp.stack([p["r1"] ** 2 * p["I1r"], p["r2"] ** 2 * p["I2r"], p["r3"] ** 2 * p["I3r"]])


def stiffness(p):
    return jnp.stack([p["K1"], p["K2"], p["K3"]])


def drive_damping(p):
    return jnp.stack([p["D1"], p["D2"], p["D3"]])


def rotor_damping(p):
    """``D^r_i r_i²`` (3,), N·m·s/rad on φ (eq 2.46)."""
    return jnp.stack([p["Dr1"] * p["r1"] ** 2, p["Dr2"] * p["r2"] ** 2, p["Dr3"] * p["r3"] ** 2])


def lagrangian(q, qd, p):
    """Tree Lagrangian L = T − V (J) of the disconnected chain; ``q, qd: (8,)``."""
    gravity_vector = jnp.stack([0.0, -p["g"], 0.0]).astype(q.dtype)
    total = jnp.zeros((), q.dtype)
    for pose, mass, com, inertia in _bodies(p, q.dtype):
        T, V = rigid_body_energies(pose, q, qd, mass, com, inertia, gravity_vector)
        total = total + T - V
    phid, deflection = qd[5:], q[5:] - q[:3]
    total = total + 0.5 * jnp.sum(rotor_inertias(p) * phid**2)
    return total - 0.5 * jnp.sum(stiffness(p) * deflection**2)


def lagrangian_planar(q, qd, p):
    """The same L as :func:`lagrangian`, written with planar vectors (J); ``q, qd: (8,)``.

    Why a second form: the controller differentiates L to 4th order (snap level) inside a
    rollout, and the 3×3 rotation algebra of ``rigid_body_energies`` makes those graphs ~5×
    slower to compile. This form is the hot-path copy only; tests and ``dynamo verify``
    check it equals :func:`lagrangian` (values, M, bias) to rounding.
    """
    a, w = absolute_angles(q), absolute_angles(qd)
    nrm = lambda t: jnp.stack([-jnp.sin(t), jnp.cos(t)])  # noqa: E731  d e(t)/dt per unit rate
    vC = p["L1"] * w[0] * nrm(a[0])
    vD = p["L2"] * w[1] * nrm(a[1])
    vE = vC + p["L3"] * w[2] * nrm(a[2])
    v_com = [
        0.5 * p["L1"] * w[0] * nrm(a[0]),
        0.5 * p["L2"] * w[1] * nrm(a[1]),
        vC + 0.5 * p["L3"] * w[2] * nrm(a[2]),
        vD + 0.5 * p["L4"] * w[3] * nrm(a[3]),
        vE + p["g5"] * w[4] * nrm(a[4] + p["beta"]),
        vC,
    ]
    masses = [p["m1L"], p["m2L"], p["m3L"], p["m4L"], p["m5L"], p["m3A"]]
    izz = [p["I1zz"], p["I2zz"], p["I3zz"], p["I4zz"], p["I5zz"], p["I3r"]]
    rates = [w[0], w[1], w[2], w[3], w[4], w[0]]
    T = sum(0.5 * m * v @ v + 0.5 * I * r**2 for m, v, I, r in zip(masses, v_com, izz, rates))
    T = T + 0.5 * jnp.sum(rotor_inertias(p) * qd[5:] ** 2)
    yC, yD = p["L1"] * jnp.sin(a[0]), p["L2"] * jnp.sin(a[1])
    yE = yC + p["L3"] * jnp.sin(a[2])
    heights = [
        0.5 * p["L1"] * jnp.sin(a[0]),
        0.5 * p["L2"] * jnp.sin(a[1]),
        yC + 0.5 * p["L3"] * jnp.sin(a[2]),
        yD + 0.5 * p["L4"] * jnp.sin(a[3]),
        yE + p["g5"] * jnp.sin(a[4] + p["beta"]),
        yC,
    ]
    V = p["g"] * sum(m * y for m, y in zip(masses, heights))
    return T - V - 0.5 * jnp.sum(stiffness(p) * (q[5:] - q[:3]) ** 2)


def dissipation(qd, p):
    """Rayleigh dissipation function D (W) of eq 5.77."""
    rel = qd[:3] - qd[5:]
    return 0.5 * (
        jnp.sum(drive_damping(p) * rel**2)
        + p["D4"] * qd[3] ** 2
        + p["D5"] * qd[4] ** 2
        + p["D6"] * (qd[3] - qd[4]) ** 2
        + jnp.sum(rotor_damping(p) * qd[5:] ** 2)
    )


def passive_force(q, qd, p):
    """``−∂D/∂q̇`` (8,), N·m (eqs 5.78–5.85 with the sign of a force)."""
    return -jax.grad(dissipation)(qd, p)


def input_map(q, p):
    """Torques after speed reduction act on φ (eq 2.32): B = [0₅ₓ₃; I₃]."""
    return jnp.concatenate([jnp.zeros((5, 3), q.dtype), jnp.eye(3, dtype=q.dtype)])


def thesis_defect_force(q, qd, p):
    """Variant "thesis": minus the difference between the thesis's and the correct generalized
    forces, so that ``M q̈ + b_correct = Q − defect`` reproduces eqs 5.107, 5.117–5.121.

    The thesis's left side lacks Ṁθ̇ (FP-1) and has the extra θ4 gravity terms of eq 5.68
    (FP-2): force = +Ṁθ̇ (link block) − ΔG₄.
    """
    # Ṁ q̇ = d/dt(∂L/∂q̇) at q̈ = 0 (one JVP of the momentum; L is natural)
    M_dot_qd = jax.jvp(lambda q_: jax.grad(lagrangian_planar, argnums=1)(q_, qd, p), (q,), (qd,))[1]
    c2 = jnp.cos(q[1])
    extra_g4 = p["g"] * (p["m2L"] * p["L2"] / 2 * c2 + p["m4L"] * p["L2"] * c2)
    link = M_dot_qd[:5].at[3].add(-extra_g4)
    return jnp.concatenate([link, jnp.zeros(3, q.dtype)])


def _force_thesis(q, qd, p):
    return passive_force(q, qd, p) + thesis_defect_force(q, qd, p)


def constrained_qdd(system: System, q, qd, u, p, baumgarte: float = 50.0):
    """Accelerations ``(q̈ (8,), λ (2,))`` of the closed chain under the torques ``u`` (3,), N·m.

    Lagrange multipliers with Baumgarte stabilisation at ``baumgarte`` rad/s (critically
    damped); λ are the x, y joint forces at F (N), acting on leg 1 as +λ and leg 2 as −λ.
    """
    return constrained_forward_dynamics(
        system.lagrangian, constraints, q, qd, u, p, system.force, system.input_map, baumgarte
    )


# ---------------------------------------------------------------------------- kinematics
THESIS_BRANCH = (-1.0, 1.0)  # sign of θ3 and of θ4 in the thesis's configuration (eqs 5.159–5.160)


def _two_link(target, l1, l2, elbow):
    c = (target @ target - l1**2 - l2**2) / (2 * l1 * l2)
    t_rel = elbow * jnp.arccos(jnp.clip(c, -1.0, 1.0))
    t_abs = jnp.arctan2(target[1], target[0]) - jnp.arctan2(l2 * jnp.sin(t_rel), l1 + l2 * jnp.cos(t_rel))
    return t_abs, t_rel, c


def inverse_kinematics(x, p, branch=THESIS_BRANCH):
    """Closed-form IK: platform pose ``x = (x_p, y_p, σ)`` → ``θ (5,)`` (rad).

    E = P − d5 e(σ + α) and F = E + L5 e(σ) fix both legs; each leg is a two-link arm
    solved by the law of cosines with elbow sign ``branch = (sign θ3, sign θ4)`` (the
    thesis's branch by default). Outside the reachable set the cosines are clipped (use
    :func:`ik_reachability` to detect it).
    """
    a, sig = p["alpha"], x[2]
    E = x[:2] - p["d5"] * _e(sig + a)
    F = E + p["L5"] * _e(sig)
    t1, t3, _ = _two_link(E, p["L1"], p["L3"], branch[0])
    t2, t4, _ = _two_link(F - jnp.stack([p["d0"], 0.0 * p["d0"]]), p["L2"], p["L4"], branch[1])
    return jnp.stack([t1, t2, t3, t4, sig - t1 - t3])


def ik_reachability(x, p):
    """Cosines (2,) of θ3 and θ4 required by the pose ``x``; |c| > 1 is unreachable."""
    a, sig = p["alpha"], x[2]
    E = x[:2] - p["d5"] * _e(sig + a)
    F = E + p["L5"] * _e(sig) - jnp.stack([p["d0"], 0.0 * p["d0"]])
    return jnp.stack([_two_link(E, p["L1"], p["L3"], 1.0)[2], _two_link(F, p["L2"], p["L4"], 1.0)[2]])


def forward_kinematics(q_act, p, branch: float = 1.0):
    """Loop closure solved for the passive joints: ``(θ1, θ2, θ3)`` → ``θ (5,)`` (rad).

    E (leg 1) and D (leg 2) are known; F lies on the circles |F − E| = L5 and |F − D| = L4,
    whose two intersections are the two assembly branches: ``branch = +1`` puts F to the
    left of the ray E → D (the thesis's configuration, eqs 5.160–5.161), −1 to the right.
    At the drive singularity (eq 5.152) the branches merge.
    """
    t1, t2, t3 = q_act[0], q_act[1], q_act[2]
    zeros = jnp.zeros(2, q_act.dtype)
    pts = joint_points(jnp.stack([t1, t2, t3, zeros[0], zeros[1]]), p)
    E, D = pts["E"], pts["D"]
    ed = D - E
    d2 = ed @ ed
    d = jnp.sqrt(d2)
    along = (p["L5"] ** 2 - p["L4"] ** 2 + d2) / (2 * d)
    across = jnp.sqrt(jnp.maximum(p["L5"] ** 2 - along**2, 0.0))
    unit = ed / d
    perp = jnp.stack([-unit[1], unit[0]])
    F = E + along * unit + branch * across * perp
    a135 = jnp.arctan2(F[1] - E[1], F[0] - E[0])
    a24 = jnp.arctan2(F[1] - D[1], F[0] - D[0])
    wrap = lambda a: jnp.arctan2(jnp.sin(a), jnp.cos(a))  # noqa: E731
    return jnp.stack([t1, t2, t3, wrap(a24 - t2), wrap(a135 - t1 - t3)])


# ------------------------------------------------------------------------- singularities
def det_bu(theta, p):
    """``det B^u`` (m²) of the passive-joint columns of ∂φ/∂θ (eqs 4.1, 5.152), by autodiff."""
    A = jax.jacfwd(constraints)(theta[:5], p)
    return jnp.linalg.det(A[:, 3:5])


def det_gamma(theta, p):
    """``det Γ`` of eq 4.2 (Γ = [∂φ/∂θ; ∂x/∂θ], 5×5), by autodiff."""
    A = jax.jacfwd(constraints)(theta[:5], p)
    G = jax.jacfwd(task_coordinates)(theta[:5], p)
    return jnp.linalg.det(jnp.concatenate([A, G]))


SINGULARITY_CONDITIONS = ("drive", "ik_leg1", "ik_leg2")


def singularity_margin(q, p):
    """Distances to the singularities of Chapter 4 (dimensionless, 0 = singular), dict of scalars.

    ``drive``: |det B^u| / (L4 L5) = |sin(θ24 − θ135)| (eq 5.152: links 4 and 5 aligned).
    ``ik_leg1``, ``ik_leg2``: |sin θ3|, |sin θ4| (eq 5.156: a leg stretched or folded; the
    closed-form factorisation is checked against det Γ = det B^u det J by autodiff in the
    verification). ``min`` is the smallest of the three.
    """
    theta = q[:5]
    drive = jnp.abs(det_bu(theta, p)) / (p["L4"] * p["L5"])
    out = {"drive": drive, "ik_leg1": jnp.abs(jnp.sin(theta[2])), "ik_leg2": jnp.abs(jnp.sin(theta[3]))}
    out["min"] = jnp.minimum(drive, jnp.minimum(out["ik_leg1"], out["ik_leg2"]))
    return out


def check_not_singular(q, p, threshold: float = 1e-3, where: str = "configuration") -> None:
    """Raise :class:`SingularityError` if any margin of ``q`` is below ``threshold`` (concrete q)."""
    margins = {k: float(v) for k, v in singularity_margin(jnp.asarray(q), p).items()}
    for name in SINGULARITY_CONDITIONS:
        if margins[name] < threshold:
            deg = ", ".join(f"{v:.2f}" for v in (jnp.asarray(q[:5]) / DEG).tolist())
            raise SingularityError(
                f"{where} is at the {name} singularity (margin {margins[name]:.2e} < {threshold:g}) "
                f"at theta = ({deg}) deg"
            )


# ------------------------------------------------------------------------ initial state
def initial_configuration(p, q_act_deg=(135.0, 75.0, -90.0)):
    """θ (5,) of eqs 5.157–5.161: the given active angles (deg), passive ones by the loop closure."""
    return forward_kinematics(jnp.asarray(q_act_deg) * DEG, p, branch=1.0)


def static_torques(system: System, theta, p):
    """Torques T (3,) after speed reduction holding the chain at rest at ``theta`` (5,), N·m.

    At rest φ̈ = 0 gives T = K(φ − θ_a) (rotor rows) and the link rows give
    M θ̈ + b = passive + Aᵀλ with θ̈ = 0; both together are linear in (T, λ).
    Also returns φ (3,). (Eqs 5.169–5.174 report these values.)
    """
    q = jnp.concatenate([theta, theta[:3]])
    zero = jnp.zeros(8, q.dtype)
    # generalized force needed at rest without springs deflected: rows 0..4 of the bias
    bias = engine.bias(system.lagrangian, q, zero, p) - system.force(q, zero, p)
    A = jax.jacfwd(constraints)(theta, p)  # (2, 5)
    # rows 0..2: bias_a + K(θa − φ) = (Aᵀλ)_a ; rows 3, 4: bias_u = (Aᵀλ)_u ; T = K(φ − θa)
    lam = jnp.linalg.solve(A[:, 3:5].T, bias[3:5])
    T = A[:, :3].T @ lam - bias[:3]
    T = -T  # K(θa − φ) = (Aᵀλ)_a − bias_a  →  T = K(φ − θa) = bias_a − (Aᵀλ)_a
    phi = theta[:3] + T / stiffness(p)
    return T, phi


def sample_configurations(key, shape=(), p=None):
    """Random assembled configurations ``q (*shape, 8)`` around the thesis's deployment motion.

    Platform poses on the segment from x^d(0) to x^d(T) (eqs 5.165–5.167) plus uniform
    noise (±3 cm, ±3°), joint angles by the closed-form IK (thesis branch) — so every
    sample closes the loop and stays away from the singularities (margins > 0.3);
    rotor angles = active angles + U(−0.05, 0.05) rad.
    """
    p = PARAMS if p is None else p
    p = {k: jnp.asarray(v) for k, v in p.items()}
    k1, k2, k3 = jax.random.split(key, 3)
    start = jnp.array([0.70, 1.90, 20.0 * DEG])
    end = jnp.array([1.20, 1.40, 35.0 * DEG])
    s = jax.random.uniform(k1, (*shape, 1))
    noise = jax.random.uniform(k2, (*shape, 3), minval=-1.0, maxval=1.0) * jnp.array([0.03, 0.03, 3.0 * DEG])
    x = start + s * (end - start) + noise
    theta = jnp.reshape(jax.vmap(lambda x_: inverse_kinematics(x_, p))(x.reshape(-1, 3)), (*shape, 5))
    phi = theta[..., :3] + jax.random.uniform(k3, (*shape, 3), minval=-0.05, maxval=0.05)
    return jnp.concatenate([theta, phi], axis=-1)


# ------------------------------------------------------------------------ identification
#: π of the identification (30 entries). Linear in τ of the tree (tested to 1e-12):
#: links 1–4: mass and centroidal inertia (centre of mass at mid-length: a model assumption);
#: link 5 (the platform): mass, first moments h5 = m5L g5 (cos β, sin β) (kg·m) and inertia
#: about E, I5E = I5zz + m5L g5² — g5 and β enter τ NON-linearly (through m5L g5 and
#: m5L g5²), this standard reparametrization makes them linear; rotor carriers m1A, m2A, m3A,
#: rotor inertias I^r_i, springs K_i, dampers D1..D6 and rotor dampers D^r_i.
#: Kept known (they enter non-linearly): lengths L1..L5, d0, gear ratios r_i (squared: r²I^r,
#: r²D^r), g; d5 and α do not enter the dynamics (tip kinematics only).
IDENTIFICATION_NAMES = (
    "m1L",
    "I1zz",
    "m2L",
    "I2zz",
    "m3L",
    "I3zz",
    "m4L",
    "I4zz",
    "m5L",
    "h5x",
    "h5y",
    "I5E",
    "m1A",
    "m2A",
    "m3A",
    "I1r",
    "I2r",
    "I3r",
    "K1",
    "K2",
    "K3",
    "D1",
    "D2",
    "D3",
    "D4",
    "D5",
    "D6",
    "Dr1",
    "Dr2",
    "Dr3",
)
_DIRECT = tuple(k for k in IDENTIFICATION_NAMES if k not in ("h5x", "h5y", "I5E"))


def _pi_to_params(pi, p):
    """``(π (30,), params) -> params``: link 5's (m5L, h5, I5E) back to (m5L, g5, β, I5zz)."""
    out = dict(p)
    v = {k: pi[i] for i, k in enumerate(IDENTIFICATION_NAMES)}
    out.update({k: v[k] for k in _DIRECT})
    hx, hy, m5 = v["h5x"], v["h5y"], v["m5L"]
    h2 = hx**2 + hy**2
    # π = 0 (τ₀ = τ(0)) has no platform at all: g5 = 0 there instead of 0/0. The polar form
    # (g5, β) is what the Lagrangian takes; its derivatives need h5 ≠ 0 (published: 0.75 m).
    empty = m5 == 0
    m_safe = jnp.where(empty, 1.0, m5)
    out["g5"] = jnp.where(empty, 0.0, jnp.sqrt(jnp.where(h2 > 0, h2, 1.0)) * (h2 > 0) / m_safe)
    out["beta"] = jnp.arctan2(hy, hx)
    out["I5zz"] = v["I5E"] - jnp.where(empty, 0.0, h2 / m_safe)
    return out


def _params_to_pi(p):
    v = {k: jnp.asarray(p[k], float) for k in _DIRECT}
    m5, g5, beta = (jnp.asarray(p[k], float) for k in ("m5L", "g5", "beta"))
    v["h5x"], v["h5y"] = m5 * g5 * jnp.cos(beta), m5 * g5 * jnp.sin(beta)
    v["I5E"] = jnp.asarray(p["I5zz"], float) + m5 * g5**2
    return jnp.stack([v[k] for k in IDENTIFICATION_NAMES])


def _physical_pi(theta, p):
    """Unconstrained θ (30,) → a realizable π: every mass, centroidal inertia, rotor
    inertia, spring and damper ``exp(θ)`` > 0; link 5: ``h5 = θ`` (any centre of mass) and
    ``I5E = |h5|²/m5L + exp(θ)`` (positive centroidal inertia of the platform)."""
    i = {k: j for j, k in enumerate(IDENTIFICATION_NAMES)}
    pos = jnp.exp(theta)
    h = jnp.stack([theta[i["h5x"]], theta[i["h5y"]]])
    pi = pos.at[i["h5x"]].set(h[0]).at[i["h5y"]].set(h[1])
    return pi.at[i["I5E"]].set(jnp.dot(h, h) / pos[i["m5L"]] + pos[i["I5E"]])


def _physical_inverse(p):
    pi = _params_to_pi(p)
    i = {k: j for j, k in enumerate(IDENTIFICATION_NAMES)}
    theta = jnp.log(jnp.where(pi > 0, pi, 1.0))
    theta = theta.at[i["h5x"]].set(pi[i["h5x"]]).at[i["h5y"]].set(pi[i["h5y"]])
    return theta.at[i["I5E"]].set(jnp.log(jnp.asarray(p["I5zz"], float)))


def identification_projection(q, p):
    """``P = Wᵀ`` ``(6, 8)``: the equations of the closed chain without the unmeasured
    constraint forces at F.

    The tree's equations are ``M q̈ + b − Q = B u + Aᵀλ`` with ``A = ∂φ/∂q`` (2×8). ``W`` maps
    the independent velocities (θ̇1, θ̇2, θ̇3, φ̇) to q̇ (``W = [I 0; −(A_u)⁻¹A_a 0; 0 I]``,
    ``A W = 0``), so ``Wᵀ(M q̈ + b − Q) = Wᵀ B u`` holds without λ: three link-side rows
    (right side 0: the link dynamics balance the drive springs and dampers) and the three
    rotor rows (right side u). Identification uses these (:func:`dynamo.identify.equations`).
    """
    A = jax.jacfwd(constraints)(q[:5], p)  # (2, 5)
    passive = -jnp.linalg.solve(A[:, 3:5], A[:, :3])  # (2, 3): θ̇_u = passive θ̇_a
    W = jnp.zeros((8, 6), q.dtype)
    W = W.at[:3, :3].set(jnp.eye(3, dtype=q.dtype)).at[3:5, :3].set(passive)
    return W.at[5:, 3:].set(jnp.eye(3, dtype=q.dtype)).T


def consistent_motion(q, v, a, p):
    """Velocities and accelerations ``(q̇ (8,), q̈ (8,))`` of the assembled chain at ``q``
    from independent ones ``v, a (6,)`` (θ̇1..3, φ̇1..3 and their rates): ``q̇ = W v`` and
    ``q̈ = W a`` corrected on the passive joints so that ``A q̈ = −Ȧ q̇`` (exactly on the
    constraint manifold to second order; ``W`` as in :func:`identification_projection`)."""
    W = identification_projection(q, p).T
    qd = W @ v
    qdd = W @ a
    A = jax.jacfwd(constraints)(q, p)
    fix = jnp.linalg.solve(A[:, 3:5], -constraint_bias(constraints, q, qd, p) - A @ qdd)
    return qd, qdd.at[3:5].add(fix)


IDENTIFICATION = IdentificationSpec(
    names=IDENTIFICATION_NAMES,
    to_params=_pi_to_params,
    from_params=_params_to_pi,
    physical=_physical_pi,
    physical_inverse=_physical_inverse,
    projection=identification_projection,
    note="links 1-4: mass + centroidal inertia (COM at mid-length assumed); link 5: m5L, "
    "h5 = m5L*g5*(cos beta, sin beta), I5E = I5zz + m5L*g5^2 (g5, beta enter tau "
    "non-linearly: reparametrized); rotor carriers, rotor inertias, springs, dampers. "
    "Known: lengths, gear ratios (enter squared), g. Identified on the closed chain "
    "through P = W^T (no constraint forces): link rows = 0, rotor rows = u.",
)

_SYSTEMS: Dict[tuple, System] = {}


def make_system(variant: str = "correct", fast: bool = False) -> System:
    """The flexpar :class:`System`: ``variant="correct"`` (default, Lagrangian) or ``"thesis"``.

    ``fast=True`` uses :func:`lagrangian_planar` (same L, cheaper to compile) for hot loops.
    The same object is returned for the same arguments (Systems are jit-static by identity).
    """
    if variant not in ("correct", "thesis"):
        raise InputError(f"variant must be 'correct' or 'thesis', got {variant!r}")
    key = (variant, bool(fast))
    if key in _SYSTEMS:
        return _SYSTEMS[key]
    _SYSTEMS[key] = System(
        name="flexpar" if variant == "correct" else "flexpar_thesis",
        q_names=Q_NAMES,
        lagrangian=lagrangian_planar if fast else lagrangian,
        params=PARAMS,
        param_units=UNITS,
        force=passive_force if variant == "correct" else _force_thesis,
        input_map=input_map,
        positive_params=tuple(k for k in PARAMS if k not in ("alpha", "beta")),
        description="flexible-joint 2-RRR planar parallel manipulator (Korkmaz 2006), open tree + 2 loop constraints",
        sample_q=lambda key, shape=(): sample_configurations(key, shape),
        identification=IDENTIFICATION,
    )
    return _SYSTEMS[key]


SYSTEM = make_system("correct")
SYSTEM_THESIS = make_system("thesis")
