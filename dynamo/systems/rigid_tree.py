"""Kinematic trees of rigid bodies with 1-DOF joints: the structure behind robots read from
URDF or MJCF (:mod:`dynamo.systems.loaders`), and their :class:`~dynamo.systems.System`.

A :class:`RigidTree` holds plain numpy structure in SI units:

* ``n`` moving bodies, each with one joint to its parent (``parent[i] < i``; −1 is the
  fixed base, which is the world frame). Bodies welded to another (URDF fixed joints, MJCF
  bodies without a joint) are fused into it: their inertia is added to it, and their frames
  are kept as :attr:`RigidTree.frames_fixed` for kinematics.
* body ``i``'s frame in its parent's at joint value ``q_i``:
  ``(pos_i, rot_i) · T(jpos_i) · Rot(axis_i, q_i) · T(−jpos_i)`` for a revolute joint,
  ``(pos_i, rot_i) · T(axis_i q_i)`` for a prismatic one (``axis_i`` a unit vector and
  ``jpos_i`` a point on the axis, both in body axes; this is MuJoCo's convention, and a
  URDF joint is the case ``jpos = 0`` with the child link frame at the joint frame).

The parameters (the System's ``params``) are keyed by name:

* per body ``b`` (the file's link/body name), the 10 standard inertial parameters, in which
  the dynamics is linear: ``b/m`` (kg), the first moments ``b/mx, b/my, b/mz`` (``m c``,
  kg m, body axes) and the inertia about the BODY ORIGIN ``b/Ixx, b/Iyy, b/Izz, b/Ixy,
  b/Ixz, b/Iyz`` (kg m², body axes; the tensor's entries, not the negated products);
* per joint ``j``: ``j/armature`` (kg m² or kg, reflected rotor inertia, a term
  ``½ armature q̇_j²`` of the Lagrangian), ``j/damping`` (N m s/rad or N s/m) and
  ``j/friction`` (N m or N, friction loss);
* the gravity vector ``gx, gy, gz`` (m/s², base frame).

The passive force on joint ``j`` is ``−damping q̇_j − friction tanh(q̇_j / v_f)``: viscous
damping and a smooth friction loss, ``v_f`` = :attr:`RigidTree.friction_velocity` (rad/s or
m/s; 0.01 by default; the force reaches 76 % of the friction loss at ``q̇ = v_f``). The
Lagrangian is ``Σ_b T_b − V_b + Σ_j ½ armature_j q̇_j²`` with, for a body with world frame
``(R, x)`` moving with ``(Ṙ, ẋ)`` and body angular velocity ``ω = (Rᵀ Ṙ)^∨``:
``T = ½ m ẋ·ẋ + ẋ·(Ṙ h) + ½ ωᵀ I_o ω`` and ``V = −g·(m x + R h)``.

The rigid-body forms of :mod:`dynamo.forms` (``aba``: the articulated-body algorithm,
Newton–Euler and the composite-rigid-body algorithm over the tree; ``jacobian``) compute
with the same numbers; the engine differentiates the Lagrangian. All agree to ~1e-12.
"""

from __future__ import annotations

import dataclasses
from typing import Dict, Optional, Tuple

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core import inertia as _inertia
from dynamo._core.fastdyn import angular_velocities, matmul_trailing, matvec_trailing, spatial_inertias, tail
from dynamo.systems._system import IdentificationSpec, System

Array = jax.Array

__all__ = ["RigidTree", "INERTIAL_KEYS", "JOINT_KEYS", "TENSOR_INDEX", "build_system", "FRICTION_VELOCITY"]

#: the 10 standard inertial parameters of a body, as suffixes of ``"<body>/<key>"``
INERTIAL_KEYS = ("m", "mx", "my", "mz", "Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")
#: the passive joint parameters, as suffixes of ``"<joint>/<key>"``
JOINT_KEYS = ("armature", "damping", "friction")
#: default smoothing velocity of the friction loss, rad/s or m/s
FRICTION_VELOCITY = 1e-2
#: the (row, column) of each inertia key ``Ixx, Iyy, Izz, Ixy, Ixz, Iyz`` in the tensor
TENSOR_INDEX = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


def _skew_np(a) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


@dataclasses.dataclass(frozen=True, eq=False)
class RigidTree:
    """A kinematic tree of rigid bodies with revolute and prismatic joints (numpy structure).

    Attributes:
      name: model name.
      body_names, joint_names: ``(n,)`` the moving bodies and their joints (the file's names).
      joint_types: ``(n,)`` ``"revolute"`` or ``"prismatic"``.
      parent: ``(n,)`` parent body index (< i), −1 for the base.
      pos ``(n, 3)`` m, rot ``(n, 3, 3)``: body frame in the parent frame at q = 0.
      axis ``(n, 3)`` unit joint axes, jpos ``(n, 3)`` m points on them (body axes).
      ranges: ``(n, 2)`` joint limits (±inf where the file gives none).
      params: the published parameter values (module docstring).
      frames_fixed: ``name -> (body index or −1, R (3, 3), p (3,))``: every named frame of the
        file (fused links, sites) in the frame of the moving body it is welded to.
      friction_velocity: the smoothing velocity of the friction loss (rad/s or m/s).
      source: ``(kind, text)`` of the file it was read from (``"urdf"``/``"mjcf"``), or None.
    Hashable by identity (a valid ``jax.jit`` static argument).
    """

    name: str
    body_names: Tuple[str, ...]
    joint_names: Tuple[str, ...]
    joint_types: Tuple[str, ...]
    parent: Tuple[int, ...]
    pos: np.ndarray
    rot: np.ndarray
    axis: np.ndarray
    jpos: np.ndarray
    ranges: np.ndarray
    params: Dict[str, float]
    frames_fixed: Dict[str, tuple] = dataclasses.field(default_factory=dict)
    friction_velocity: float = FRICTION_VELOCITY
    source: Optional[Tuple[str, str]] = None

    @property
    def n_dof(self) -> int:
        return len(self.joint_names)

    # -- structure ------------------------------------------------------------------
    def motion_subspaces(self) -> np.ndarray:
        """``(n, 6)`` joint motion subspaces in body axes, angular part first: a hinge
        ``(axis, jpos × axis)``, a slide ``(0, axis)``."""
        revolute = np.array([t == "revolute" for t in self.joint_types])[:, None]
        hinge = np.concatenate([self.axis, np.cross(self.jpos, self.axis)], axis=1)
        slide = np.concatenate([np.zeros_like(self.axis), self.axis], axis=1)
        return np.where(revolute, hinge, slide)

    def joint_transform(self, i: int, qi: Array):
        """Body ``i``'s frame in its parent's at joint value ``qi`` (scalar or ``(*b)``):
        ``(R (3, 3, *b), t (3, *b))`` with ``x_parent = R x_body + t``."""
        nb = jnp.ndim(qi)
        c = lambda a: tail(jnp.asarray(a, qi.dtype), nb)  # noqa: E731
        rot, pos, axis = self.rot[i], self.pos[i], self.axis[i]
        if self.joint_types[i] == "prismatic":
            R = jnp.broadcast_to(c(rot), (3, 3) + jnp.shape(qi))
            return R, c(pos) + c(rot @ axis) * qi[None]
        K = _skew_np(axis)
        s, co = jnp.sin(qi)[None, None], jnp.cos(qi)[None, None]
        R = c(rot) + s * c(rot @ K) + (1 - co) * c(rot @ K @ K)
        jpos = self.jpos[i]
        return R, c(pos + rot @ jpos) - matvec_trailing(R, c(jpos))

    def frames(self, q: Array):
        """World frames of the n bodies, ``R (n, 3, 3, *b)``, ``x (n, 3, *b)``, for ``q (n,)``
        or a batch-last stack ``(n, *b)`` (unrolled over the tree, broadcast products)."""
        Rs, xs = [None] * self.n_dof, [None] * self.n_dof
        for i, p in enumerate(self.parent):
            R_rel, t = self.joint_transform(i, q[i])
            if p < 0:
                Rs[i], xs[i] = R_rel, t
            else:
                Rs[i], xs[i] = matmul_trailing(Rs[p], R_rel), xs[p] + matvec_trailing(Rs[p], t)
        return jnp.stack(Rs), jnp.stack(xs)

    # -- parameters -------------------------------------------------------------------
    def inertial_parameters(self, params, dtype):
        """``mass (n,)``, first moments ``h (n, 3)``, inertias about the body origins
        ``(n, 3, 3)``, gravity ``(3,)`` from params."""
        g = lambda k: jnp.asarray(params[k], dtype)  # noqa: E731
        mass = jnp.stack([g(f"{b}/m") for b in self.body_names])
        h = jnp.stack([jnp.stack([g(f"{b}/m{a}") for a in "xyz"]) for b in self.body_names])
        tensors = []
        for b in self.body_names:
            xx, yy, zz, xy, xz, yz = (g(f"{b}/{k}") for k in INERTIAL_KEYS[4:])
            tensors.append(jnp.stack([jnp.stack([xx, xy, xz]), jnp.stack([xy, yy, yz]), jnp.stack([xz, yz, zz])]))
        gravity = jnp.stack([g("gx"), g("gy"), g("gz")])
        return mass, h, jnp.stack(tensors), gravity

    def spatial_inertias(self, params, dtype):
        """``(n, 6, 6)`` spatial inertias at the body origins, and gravity ``(3,)``."""
        mass, h, inertia_o, gravity = self.inertial_parameters(params, dtype)
        return spatial_inertias(mass, h, inertia_o), gravity

    def inertial_arrays(self, params, dtype):
        """``mass (n,)``, centre of mass ``(n, 3)``, central inertia ``(n, 3, 3)``, gravity
        ``(3,)`` (the form :func:`dynamo._core.fastdyn.rigid_body_dynamics` takes; a
        massless body has its centre of mass at its origin)."""
        mass, h, inertia_o, gravity = self.inertial_parameters(params, dtype)
        safe = jnp.where(mass > 0, mass, 1.0)
        com = h / safe[:, None]
        inertia_c = inertia_o - mass[:, None, None] * (
            jnp.einsum("ki,ki->k", com, com)[:, None, None] * jnp.eye(3, dtype=dtype)
            - com[:, :, None] * com[:, None, :]
        )
        return mass, com, inertia_c, gravity

    def has_passive(self) -> bool:
        """A tree's forms always apply its joint terms (armature, damping, friction loss):
        the parameters may be changed from zero."""
        return True

    def joint_parameters(self, params, dtype):
        """``(armature, damping, friction)``, each ``(n,)``."""
        return tuple(jnp.stack([jnp.asarray(params[f"{j}/{k}"], dtype) for j in self.joint_names]) for k in JOINT_KEYS)

    def passive_force(self, q: Array, qd: Array, params) -> Array:
        """``−damping q̇ − friction tanh(q̇ / v_f)`` ``(n, *b)`` (elementwise: batch-last too)."""
        _, damping, friction = self.joint_parameters(params, qd.dtype)
        nb = qd.ndim - 1
        return -tail(damping, nb) * qd - tail(friction, nb) * jnp.tanh(qd / self.friction_velocity)

    # -- energy ---------------------------------------------------------------------
    def lagrangian(self, q: Array, qd: Array, params) -> Array:
        """``L = Σ T − V + Σ ½ armature q̇²`` (J) of one state ``q, qd (n,)``."""
        mass, h, inertia_o, gravity = self.inertial_parameters(params, q.dtype)
        armature, _, _ = self.joint_parameters(params, q.dtype)
        (R, x), (Rd, xd) = jax.jvp(self.frames, (q,), (qd,))
        omega = angular_velocities(R, Rd)  # (n, 3) body angular velocities
        Rd_h = jnp.einsum("kij,kj->ki", Rd, h)
        kinetic = (
            0.5 * jnp.sum(mass * jnp.sum(xd * xd, axis=1))
            + jnp.sum(xd * Rd_h)
            + 0.5 * jnp.einsum("ki,kij,kj->", omega, inertia_o, omega)
            + 0.5 * jnp.sum(armature * qd * qd)
        )
        potential = -jnp.dot(gravity, jnp.sum(mass[:, None] * x, axis=0) + jnp.einsum("kij,kj->i", R, h))
        return kinetic - potential


def _identification(tree: RigidTree) -> IdentificationSpec:
    """π: every body's 10 inertial parameters, then each joint's armature, damping and
    friction loss (τ is linear in all of them). The physical map: a log-Cholesky factor of
    each body's pseudo-inertia (positive definite: a realizable mass distribution) and the
    logarithms of the joint parameters (positive)."""
    names = tuple(f"{b}/{k}" for b in tree.body_names for k in INERTIAL_KEYS) + tuple(
        f"{j}/{k}" for j in tree.joint_names for k in JOINT_KEYS
    )
    nb = len(tree.body_names)

    def body_pi(P):
        m, h, I = _inertia.from_pseudo_inertia(P)  # noqa: E741
        return jnp.concatenate([jnp.stack([m]), h, jnp.stack([I[r, s] for r, s in TENSOR_INDEX])])

    def physical(theta, params):
        bodies = [body_pi(_inertia.log_cholesky_to_pseudo_inertia(theta[10 * k : 10 * k + 10])) for k in range(nb)]
        return jnp.concatenate(bodies + [jnp.exp(theta[10 * nb :])])

    def physical_inverse(params):
        thetas = []
        for b in tree.body_names:
            v = [float(params[f"{b}/{k}"]) for k in INERTIAL_KEYS]
            I = np.zeros((3, 3))  # noqa: E741
            for (r, s), val in zip(TENSOR_INDEX, v[4:]):
                I[r, s] = I[s, r] = val
            P = np.asarray(_inertia.pseudo_inertia(jnp.asarray(v[0]), jnp.asarray(v[1:4]), jnp.asarray(I)))
            w, V = np.linalg.eigh(P)
            P = V @ np.diag(np.maximum(w, 1e-9 * max(w.max(), 1e-12))) @ V.T  # nearest realizable
            thetas.append(np.asarray(_inertia.pseudo_inertia_to_log_cholesky(jnp.asarray(P))))
        joints = [np.log(max(float(params[f"{j}/{k}"]), 1e-9)) for j in tree.joint_names for k in JOINT_KEYS]
        return jnp.asarray(np.concatenate(thetas + [np.asarray(joints)]))

    return IdentificationSpec.from_names(
        names,
        physical=physical,
        physical_inverse=physical_inverse,
        note="10 standard inertial parameters per body (inertia about the body origin) and armature, damping, "
        "friction loss per joint; physical: positive definite pseudo-inertias, positive joint terms",
    )


def _units(tree: RigidTree) -> Dict[str, str]:
    units = {}
    for b in tree.body_names:
        units.update(
            {
                f"{b}/m": "kg",
                **{f"{b}/m{a}": "kg m" for a in "xyz"},
                **{f"{b}/{k}": "kg m^2" for k in INERTIAL_KEYS[4:]},
            }
        )
    for j, t in zip(tree.joint_names, tree.joint_types):
        rev = t == "revolute"
        units.update(
            {
                f"{j}/armature": "kg m^2" if rev else "kg",
                f"{j}/damping": "N m s/rad" if rev else "N s/m",
                f"{j}/friction": "N m" if rev else "N",
            }
        )
    units.update({f"g{a}": "m/s^2" for a in "xyz"})
    return units


def _sampler(ranges: np.ndarray, types):
    lo = np.where(np.isfinite(ranges[:, 0]), ranges[:, 0], [-np.pi if t == "revolute" else -1.0 for t in types])
    hi = np.where(np.isfinite(ranges[:, 1]), ranges[:, 1], [np.pi if t == "revolute" else 1.0 for t in types])

    def sample_q(key, shape=()):
        """Configurations uniform in the joint limits (±π rad or ±1 m where there are none)."""
        return jax.random.uniform(key, tuple(shape) + (len(lo),), minval=lo, maxval=hi)

    return sample_q


def build_system(tree: RigidTree, description: str = "") -> System:
    """The :class:`System` of a tree: its Lagrangian, the passive force (damping and
    friction loss; armature is in the Lagrangian), the parameters with units, an
    identification spec and a sampler of the joint ranges. ``System.chain`` is the tree, so
    ``forms.auto`` runs the rigid-body algorithms."""
    positive = tuple(f"{b}/m" for b in tree.body_names if tree.params[f"{b}/m"] > 0)
    return System(
        tree.lagrangian,
        q_names=tree.joint_names,
        params=tree.params,
        name=tree.name,
        param_units=_units(tree),
        force=tree.passive_force,
        positive_params=positive,
        description=description or f"{tree.n_dof}-joint rigid tree {tree.name!r}",
        sample_q=_sampler(tree.ranges, tree.joint_types),
        identification=_identification(tree),
        chain=tree,
    )
