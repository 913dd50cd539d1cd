"""PHANToM 1.5 haptic interface (Çavuşoğlu & Feygin 2001), q = (θ1, θ2, θ3).

The Lagrangian is assembled from the paper's segment definitions (Section 3, eqs 25–77):
each segment's rotation and position are products of exponentials of the twists of
eqs 25–28 (all axes through the dynamics frame's origin), its kinetic energy is
``½ v·M v + ½ ω_bᵀ I ω_b`` and its potential energy ``m g y`` (the y axis points up).
The printed M, C and N (eqs 80–95) are NOT used here; they live in
``dynamo.published.phantom`` and serve as the oracle in the tests.

Segments (Figure 4):
  A    rotation e^{ŵ1θ1}e^{ŵ3θ3}; centre of mass at e^{ξ̂1θ1}e^{ξ̂2θ2}(0, 0, l1) + R_a(0, −l2/2, 0)
  C    rotation e^{ŵ1θ1}e^{ŵ2θ2}; centre of mass at e^{ξ̂1θ1}e^{ξ̂3θ3}(0, −l3, 0) + R_c(0, 0, l1/2)
       (the sign of l1/2 follows the paper's Mathematica listing, not the OCR of eq 44;
       see docs/errata.md)
  BE   rotation e^{ŵ1θ1}e^{ŵ2θ2}, frame fixed at the origin, centre of mass (0, 0, l5)
  DF   rotation e^{ŵ1θ1}e^{ŵ3θ3}, frame fixed at the origin, centre of mass (0, l6, 0)
  base rotation e^{ŵ1θ1}, only I_base,yy matters (eq 74)
The BE and DF inertias are about the fixed frame origin (eqs 56, 66: T = ½ωᵀIω), so the
centre-of-mass offsets l5, l6 enter the potential energy only (eqs 55, 65).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from dynamo._core.inertia import diagonal_body, diagonal_body_inverse
from dynamo._core.kinematics import product_of_exponentials, revolute_twist, rotation_about
from dynamo._core.rigid_body import rigid_body_energies
from dynamo._core.validation import is_concrete
from dynamo.errors import ParameterError
from dynamo.systems import _kinematics
from dynamo.systems._system import IdentificationSpec, System

MM = 1e-3  # the paper gives l5 and l6 in mm (eqs 63, 73)

# Published values (SI), keyed by the paper's symbols: eqs 29–31, 38–42, 49–53, 58–63,
# 68–73, 75, and g of the Mathematica listing.
PARAMS = {
    "l1": 0.215,
    "l2": 0.170,
    "l3": 0.0325,
    "l5": -36.8 * MM,
    "l6": 52.7 * MM,
    "ma": 0.0202,
    "Iaxx": 0.4864e-4,
    "Iayy": 0.001843e-4,
    "Iazz": 0.4864e-4,
    "mc": 0.0249,
    "Icxx": 0.959e-4,
    "Icyy": 0.959e-4,
    "Iczz": 0.0051e-4,
    "mbe": 0.2359,
    "Ibexx": 11.09e-4,
    "Ibeyy": 10.06e-4,
    "Ibezz": 0.591e-4,
    "mdf": 0.1906,
    "Idfxx": 7.11e-4,
    "Idfyy": 0.629e-4,
    "Idfzz": 6.246e-4,
    "Ibaseyy": 11.87e-4,
    "g": 9.81,
}

UNITS = {k: "m" for k in ("l1", "l2", "l3", "l5", "l6")}
UNITS.update({k: "kg" for k in ("ma", "mc", "mbe", "mdf")})
UNITS.update({k: "kg m^2" for k in PARAMS if k.startswith("I")})
UNITS["g"] = "m/s^2"

# Twists of the dynamics frame (eqs 25–28): all three axes pass through the origin.
W1 = jnp.array([0.0, 1.0, 0.0])
W2 = jnp.array([-1.0, 0.0, 0.0])
W3 = W2
ORIGIN = jnp.zeros(3)
XI1, XI2, XI3 = (revolute_twist(w, ORIGIN) for w in (W1, W2, W3))
UP = jnp.array([0.0, 1.0, 0.0])


def _point(twists, thetas, offset):
    """Position part of e^{ξ̂θ}⋯ applied to the point ``offset``."""
    g = product_of_exponentials(jnp.stack(twists), jnp.stack(thetas))
    return g[:3, :3] @ offset + g[:3, 3]


def segment_poses(q, p):
    """Frame poses ``{segment: q ↦ (R, p)}`` used by the Lagrangian (for plots and tests)."""

    def pose_a(q):
        R = rotation_about(W1, q[0]) @ rotation_about(W3, q[2])
        base = _point((XI1, XI2), (q[0], q[1]), jnp.array([0.0, 0.0, 1.0]) * p["l1"])
        return R, base + R @ (jnp.array([0.0, -0.5, 0.0]) * p["l2"])

    def pose_c(q):
        R = rotation_about(W1, q[0]) @ rotation_about(W2, q[1])
        base = _point((XI1, XI3), (q[0], q[2]), jnp.array([0.0, -1.0, 0.0]) * p["l3"])
        return R, base + R @ (jnp.array([0.0, 0.0, 0.5]) * p["l1"])

    def pose_be(q):
        return rotation_about(W1, q[0]) @ rotation_about(W2, q[1]), jnp.zeros(3, q.dtype)

    def pose_df(q):
        return rotation_about(W1, q[0]) @ rotation_about(W3, q[2]), jnp.zeros(3, q.dtype)

    def pose_base(q):
        return rotation_about(W1, q[0]), jnp.zeros(3, q.dtype)

    return {"A": pose_a, "C": pose_c, "BE": pose_be, "DF": pose_df, "base": pose_base}


def _bodies(p, dtype):
    """``{segment: (mass, com, inertia about frame origin)}`` from the parameters."""
    zero = jnp.zeros((), dtype)
    diag = lambda a, b, c: jnp.diag(jnp.stack([a, b, c]).astype(dtype))  # noqa: E731
    z3 = jnp.zeros(3, dtype)
    return {
        "A": (p["ma"], z3, diag(p["Iaxx"], p["Iayy"], p["Iazz"])),
        "C": (p["mc"], z3, diag(p["Icxx"], p["Icyy"], p["Iczz"])),
        "BE": (p["mbe"], jnp.stack([zero, zero, p["l5"] + zero]), diag(p["Ibexx"], p["Ibeyy"], p["Ibezz"])),
        "DF": (p["mdf"], jnp.stack([zero, p["l6"] + zero, zero]), diag(p["Idfxx"], p["Idfyy"], p["Idfzz"])),
        # The base only rotates about y; its potential energy is zero (eq 74).
        "base": (zero, z3, diag(zero, p["Ibaseyy"], zero)),
    }


def lagrangian(q, qd, p):
    """L = Σ_segments (T − V), J. ``q, qd: (3,)``; ``p``: dict of :data:`PARAMS` keys."""
    poses = segment_poses(q, p)
    gravity_vector = -p["g"] * UP.astype(q.dtype)
    total = jnp.zeros((), q.dtype)
    for name, (mass, com, inertia) in _bodies(p, q.dtype).items():
        T, V = rigid_body_energies(poses[name], q, qd, mass, com, inertia, gravity_vector)
        total = total + T - V
    return total


def forward_kinematics(q, p):
    """End-effector pose g_st(θ) ``(4, 4)`` of eqs 7–9 (kinematics frame, eqs 2–6).

    ``R = e^{ŵ1θ1}e^{ŵ3θ3}``, ``p = e^{ξ̂1θ1}e^{ξ̂2θ2}(0, l2, 0) + R (0, −l2, 0)`` with the
    kinematics twists through q1 = (0, 0, −l1) and q2 = q3 = (0, l2, −l1).
    """
    l1, l2 = p["l1"], p["l2"]
    q1 = jnp.stack([0.0 * l1, 0.0 * l1, -l1])
    q2 = jnp.stack([0.0 * l1, l2, -l1])
    xi1, xi2 = revolute_twist(W1, q1), revolute_twist(W2, q2)
    R = rotation_about(W1, q[0]) @ rotation_about(W3, q[2])
    base = _point((xi1, xi2), (q[0], q[1]), jnp.stack([0.0 * l2, l2, 0.0 * l2]))
    pos = base + R @ jnp.stack([0.0 * l2, -l2, 0.0 * l2])
    top = jnp.concatenate([R, pos[:, None]], axis=1)
    return jnp.concatenate([top, jnp.array([[0.0, 0.0, 0.0, 1.0]], R.dtype)], axis=0)


def inverse_kinematics(position, p):
    """Joint angles ``(3,)`` reaching the end-effector ``position`` ``(3,)`` (m).

    Geometric solution on the physical branch (γ > 0, α > 0 of eqs 16, 19): θ1 from the
    azimuth about the base axis, then the law of cosines in the triangle formed by the
    l1 link, the l2 link and the shoulder-to-tip segment.
    """
    l1, l2 = p["l1"], p["l2"]
    x, y, z = position[0], position[1], position[2]
    theta1 = jnp.arctan2(x, z + l1)
    horizontal = jnp.sqrt(x**2 + (z + l1) ** 2)
    dist_sq = horizontal**2 + (y - l2) ** 2
    dist = jnp.sqrt(dist_sq)
    elevation = jnp.arctan2(y - l2, horizontal)
    gamma = jnp.arccos(jnp.clip((l1**2 + dist_sq - l2**2) / (2 * l1 * dist), -1.0, 1.0))
    alpha = jnp.arccos(jnp.clip((l1**2 + l2**2 - dist_sq) / (2 * l1 * l2), -1.0, 1.0))
    theta2 = gamma + elevation
    theta3 = theta2 + alpha - jnp.pi / 2
    return jnp.stack([theta1, theta2, theta3])


def ik_reachability(position, p):
    """Cosines ``(cos γ, cos α)`` (2,) that :func:`inverse_kinematics` needs for ``position`` (m).

    ``|c| ≤ 1``: reachable; ``|c| = 1``: on the workspace boundary (l1 and l2 stretched or
    folded: a singularity where the IK's derivatives are infinite); ``|c| > 1``: out of
    reach (the IK clips the cosines and returns the nearest stretched/folded pose). Those
    two cases are flags, not errors, so batched IK never stops on one bad target.
    """
    l1, l2 = p["l1"], p["l2"]
    x, y, z = position[0], position[1], position[2]
    dist_sq = x**2 + (z + l1) ** 2 + (y - l2) ** 2
    cos_gamma = (l1**2 + dist_sq - l2**2) / (2 * l1 * jnp.sqrt(dist_sq))
    cos_alpha = (l1**2 + l2**2 - dist_sq) / (2 * l1 * l2)
    return jnp.stack([cos_gamma, cos_alpha])


def workspace_sample(key, shape=()):
    """Random joint states inside the physical workspace, ``(*shape, 3)`` (rad).

    θ1 ∈ [−1, 1], θ2 ∈ [−0.3, 1.2], and θ3 − θ2 ∈ [−1.2, 1.2] (so that α = θ3 − θ2 + π/2
    of eq 20 stays in (0, π)).
    """
    k1, k2, k3 = jax.random.split(key, 3)
    t1 = jax.random.uniform(k1, shape, minval=-1.0, maxval=1.0)
    t2 = jax.random.uniform(k2, shape, minval=-0.3, maxval=1.2)
    t3 = t2 + jax.random.uniform(k3, shape, minval=-1.2, maxval=1.2)
    return jnp.stack([t1, t2, t3], axis=-1)


# -- identification ---------------------------------------------------------------------
# The torques are linear in the masses and inertias; lengths and g are fixed geometry.
INERTIAL_PARAMS = (
    "ma",
    "Iaxx",
    "Iayy",
    "Iazz",
    "mc",
    "Icxx",
    "Icyy",
    "Iczz",
    "mbe",
    "Ibexx",
    "Ibeyy",
    "Ibezz",
    "mdf",
    "Idfxx",
    "Idfyy",
    "Idfzz",
    "Ibaseyy",
)
N_PHYSICAL_THETA = 19


def physical_parameters(theta, p):
    """Unconstrained ``θ (19,)`` → the 17 :data:`INERTIAL_PARAMS`, physically realizable.

    Segments A and C (frames at their centres of mass) and the rigid parts of BE and DF
    (known centres of mass (0, 0, l5) and (0, l6, 0)) come from
    :func:`dynamo._core.inertia.diagonal_body` (positive mass, positive definite
    pseudo-inertia). The published x-inertias of BE and DF also hold the REFLECTED MOTOR
    inertia (footnotes ‡ and § of eqs 60 and 70: rotor × 11.6²). That part is not a rigid-body
    inertia, so it is a separate positive term ``exp(θ)``: with it, the published values are
    realizable. Without it they break the triangle inequality (11.09 > 10.06 + 0.591).
    The base's ``Ibaseyy`` is ``exp(θ18)``.
    """
    z = jnp.zeros((), theta.dtype)
    out = {}
    for (m_key, keys), sl, com in (
        (("ma", ("Iaxx", "Iayy", "Iazz")), slice(0, 4), jnp.stack([z, z, z])),
        (("mc", ("Icxx", "Icyy", "Iczz")), slice(4, 8), jnp.stack([z, z, z])),
        (("mbe", ("Ibexx", "Ibeyy", "Ibezz")), slice(8, 12), jnp.stack([z, z, p["l5"] + z])),
        (("mdf", ("Idfxx", "Idfyy", "Idfzz")), slice(12, 16), jnp.stack([z, p["l6"] + z, z])),
    ):
        m, inertia = diagonal_body(theta[sl], com)
        out[m_key] = m
        out.update(dict(zip(keys, inertia)))
    out["Ibexx"] = out["Ibexx"] + jnp.exp(theta[16])  # reflected rotor inertia, axis 2
    out["Idfxx"] = out["Idfxx"] + jnp.exp(theta[17])  # reflected rotor inertia, axis 3
    out["Ibaseyy"] = jnp.exp(theta[18])
    return out


def physical_parameters_inverse(params, rigid_fraction: float = 0.98):
    """A ``θ`` with ``physical_parameters(θ) == params`` (for starting a fit at given values).

    The x-inertias of BE and DF are split into a rigid part (``rigid_fraction`` of the
    largest realizable value) and the reflected rotor inertia, which takes the rest.

    Raises:
      ParameterError: (concrete inputs) a segment is not physically realizable.
    """
    p = params
    thetas = []
    for m_key, keys, com in (
        ("ma", ("Iaxx", "Iayy", "Iazz"), (0.0, 0.0, 0.0)),
        ("mc", ("Icxx", "Icyy", "Iczz"), (0.0, 0.0, 0.0)),
        ("mbe", ("Ibexx", "Ibeyy", "Ibezz"), (0.0, 0.0, p["l5"])),
        ("mdf", ("Idfxx", "Idfyy", "Idfzz"), (0.0, p["l6"], 0.0)),
    ):
        inertia = jnp.stack([jnp.asarray(p[k], float) for k in keys])
        if m_key in ("mbe", "mdf"):  # keep the rigid x-inertia realizable; the rest is rotor
            inertia = inertia.at[0].set(jnp.minimum(inertia[0], rigid_fraction * (inertia[1] + inertia[2])))
        thetas.append(diagonal_body_inverse(jnp.asarray(p[m_key], float), inertia, jnp.asarray(com, float)))
    rigid = physical_parameters(jnp.concatenate(thetas + [jnp.zeros(3)]), p)
    rotor_be = jnp.asarray(p["Ibexx"], float) - (rigid["Ibexx"] - 1.0)
    rotor_df = jnp.asarray(p["Idfxx"], float) - (rigid["Idfxx"] - 1.0)
    theta = jnp.concatenate(thetas + [jnp.log(jnp.stack([rotor_be, rotor_df, jnp.asarray(p["Ibaseyy"], float)]))])
    if is_concrete(theta) and not bool(jnp.all(jnp.isfinite(theta))):
        # a log of a non-positive mass, central second moment or rotor inertia
        parts = (
            "A",
            "A",
            "A",
            "A",
            "C",
            "C",
            "C",
            "C",
            "BE",
            "BE",
            "BE",
            "BE",
            "DF",
            "DF",
            "DF",
            "DF",
            "BE rotor",
            "DF rotor",
            "base",
        )
        bad = sorted({parts[i] for i in range(len(parts)) if not bool(jnp.isfinite(theta[i]))}, key=parts.index)
        raise ParameterError(
            f"phantom segment(s) {', '.join(bad)} are not physically realizable (a mass, a central "
            "second moment or a rotor inertia is not positive); the physical parametrization "
            "cannot represent them"
        )
    return theta


def _physical_pi(theta, p):
    out = physical_parameters(theta, p)
    return jnp.stack([out[k] for k in INERTIAL_PARAMS])


IDENTIFICATION = IdentificationSpec.from_names(
    INERTIAL_PARAMS,
    physical=_physical_pi,
    physical_inverse=physical_parameters_inverse,
    note="BE and DF x-inertias include reflected rotor inertia (not a rigid-body inertia)",
)

SYSTEM = System(
    name="phantom",
    q_names=("theta1", "theta2", "theta3"),
    lagrangian=lagrangian,
    params=PARAMS,
    param_units=UNITS,
    positive_params=("l1", "l2", "l3", "ma", "mc", "mbe", "mdf", "g"),
    description="PHANToM 1.5 haptic interface (Cavusoglu & Feygin 2001), 3 revolute joints",
    sample_q=workspace_sample,
    identification=IDENTIFICATION,
    kinematics=_kinematics.phantom_kinematics(),
)
