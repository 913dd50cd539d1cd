"""Generic n-link serial arms of revolute (hinge) joints, read from MJCF or generated.

A :class:`SerialArm` is the structure of a chain of rigid bodies in MuJoCo's convention
(plain numpy data, SI units), together with the :class:`~dynamo.systems.System` built from
the same numbers:

* body ``i``'s frame at joint value ``q_i`` is ``parent · (pos_i, R_i) · T(jpos_i) ·
  Rot(axis_i, q_i) · T(−jpos_i)`` (``pos_i``, ``R_i``: the body frame in its parent's at
  ``q = 0``; the hinge axis ``axis_i`` passes through ``jpos_i``, both in body axes);
* its inertial parameters are the System's params, keyed ``m{i}`` (kg), ``c{i}x/y/z`` (m,
  centre of mass in body axes) and ``I{i}xx, I{i}yy, I{i}zz, I{i}xy, I{i}xz, I{i}yz``
  (kg m², the inertia TENSOR about the centre of mass in body axes), ``i = 1..n``, plus the
  gravity vector ``gx, gy, gz`` (m/s²).  The geometry is fixed structure.

The Lagrangian is ``Σ_i T_i − V_i`` with each body's ``(T_i, V_i)`` from
:func:`dynamo._core.rigid_body.rigid_body_energies`; the chain of frames is one
``lax.scan`` over the links written with broadcast products (no ``dot_general``), so that
the same function runs on one state ``q (n,)`` or on a batch-last stack ``q (n, *batch)``
(see :mod:`dynamo.fast`).

``from_mjcf(path_or_xml)`` reads any MJCF chain of hinge joints (one per body, each
body's parent the previous one) through MuJoCo's compiler, so the numbers are exactly
those MuJoCo, MJX and Pinocchio use; ``generate(n, seed)`` writes a random physical
``n``-link arm (n = 2..12) as MJCF (explicit full inertias, contact off, RK4, dt = 1 ms,
like ``arm6.xml``) and reads it back the same way.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core.fastdyn import matmul_trailing, matvec_trailing, tail
from dynamo._core.rigid_body import parallel_axis, rigid_body_energies
from dynamo.errors import InputError
from dynamo.systems._system import System

Array = jax.Array

__all__ = [
    "SerialArm",
    "from_mjcf",
    "generate",
    "frames",
    "joint_transform",
    "motion_subspaces",
    "inertial_arrays",
    "N_MIN",
    "N_MAX",
]

N_MIN, N_MAX = 2, 12
_INERTIA_KEYS = ("xx", "yy", "zz", "xy", "xz", "yz")


def _quat_to_mat(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


# Broadcast algebra on (3, 3, *batch) / (3, *batch) arrays (batch axes TRAILING) lives in
# dynamo._core.fastdyn: matmul_trailing, matvec_trailing, tail.


def _axis_matrices(arm: "SerialArm"):
    """Skew matrices ``K_i`` of the hinge axes and ``K_i²`` (numpy, ``(n, 3, 3)`` each)."""
    K = np.stack([np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]]) for a in arm.axis])
    return K, np.einsum("kij,kjl->kil", K, K)


def _joint_transform(pos, rot, K1, K2, jpos, qi):
    """Body frame in its parent's at joint value ``qi (*b)``: ``(R (3, 3, *b), t (3, *b))``,
    ``x_parent = R x_body + t``, i.e. ``(pos, rot) · T(jpos) · Rot(axis, qi) · T(−jpos)``
    (Rodrigues: ``Rot = 1 + sin qi K + (1 − cos qi) K²``)."""
    nb = jnp.ndim(qi)
    s, c = jnp.sin(qi)[None, None], jnp.cos(qi)[None, None]
    rotation = tail(jnp.eye(3, dtype=qi.dtype), nb) + s * tail(K1, nb) + (1 - c) * tail(K2, nb)
    R = matmul_trailing(tail(rot, nb), rotation)
    t = tail(pos + rot @ jpos, nb) - matvec_trailing(R, tail(jpos, nb))
    return R, t


def joint_transform(arm: "SerialArm", i: int, qi: Array):
    """Body ``i``'s frame in its parent's (the world for ``i = 0``) at joint value ``qi``:
    ``(R (3, 3, *b), t (3, *b))`` with ``x_parent = R x_body + t``; ``qi`` scalar or ``(*b)``."""
    K1, K2 = _axis_matrices(arm)
    c = lambda a: jnp.asarray(a, qi.dtype)  # noqa: E731
    return _joint_transform(c(arm.pos[i]), c(arm.rot[i]), c(K1[i]), c(K2[i]), c(arm.jpos[i]), qi)


def motion_subspaces(arm: "SerialArm") -> np.ndarray:
    """Joint motion subspaces ``S_i = (axis_i, jpos_i × axis_i)`` in body axes, ``(n, 6)``
    (angular part first; the hinge's velocity at the body origin per unit q̇_i)."""
    return np.concatenate([arm.axis, np.cross(arm.jpos, arm.axis)], axis=1)


def frames(arm: "SerialArm", q: Array):
    """World frames of the n bodies: ``R (n, 3, 3, *b)``, ``x (n, 3, *b)``.

    ``q``: ``(n,)`` one state, or ``(n, *b)`` a batch-last stack. One ``lax.scan`` over
    the links, broadcast products only.
    """
    dtype = q.dtype
    nb = q.ndim - 1
    batch = q.shape[1:]
    c = lambda a: jnp.asarray(a, dtype)  # noqa: E731
    K1, K2 = _axis_matrices(arm)
    xs = (c(arm.pos), c(arm.rot), c(K1), c(K2), c(arm.jpos), q)

    def link(carry, x):
        R, p = carry
        R_rel, t = _joint_transform(*x)
        p = p + matvec_trailing(R, t)
        R = matmul_trailing(R, R_rel)
        return (R, p), (R, p)

    R0 = jnp.broadcast_to(tail(jnp.eye(3, dtype=dtype), nb), (3, 3) + batch)
    p0 = jnp.zeros((3,) + batch, dtype)
    _, (R, p) = jax.lax.scan(link, (R0, p0), xs)
    return R, p


def inertial_arrays(n: int, params, dtype):
    """``mass (n,)``, ``com (n, 3)``, central inertia ``(n, 3, 3)``, gravity ``(3,)`` from params."""
    g = lambda k: jnp.asarray(params[k], dtype)  # noqa: E731
    mass = jnp.stack([g(f"m{i}") for i in range(1, n + 1)])
    com = jnp.stack([jnp.stack([g(f"c{i}{a}") for a in "xyz"]) for i in range(1, n + 1)])
    inertia = []
    for i in range(1, n + 1):
        xx, yy, zz, xy, xz, yz = (g(f"I{i}{k}") for k in _INERTIA_KEYS)
        inertia.append(jnp.stack([jnp.stack([xx, xy, xz]), jnp.stack([xy, yy, yz]), jnp.stack([xz, yz, zz])]))
    gravity = jnp.stack([g("gx"), g("gy"), g("gz")])
    return mass, com, jnp.stack(inertia), gravity


@dataclasses.dataclass(frozen=True, eq=False)
class SerialArm:
    """A serial chain of hinge joints (numpy structure) and its :class:`System`.

    Attributes:
      name: model name.
      mjcf: the MJCF text MuJoCo compiled (for MuJoCo/MJX/Pinocchio).
      pos ``(n, 3)`` m, rot ``(n, 3, 3)``: body frame in the parent frame at q = 0.
      axis ``(n, 3)`` unit hinge axes, jpos ``(n, 3)`` m points on them (body axes).
      system: the :class:`System` (Lagrangian from :func:`frames` and
        ``rigid_body_energies``; params as in the module docstring).
    Hashable by identity (a valid ``jax.jit`` static argument).
    """

    name: str
    mjcf: str
    pos: np.ndarray
    rot: np.ndarray
    axis: np.ndarray
    jpos: np.ndarray
    params: dict
    system: Optional[System] = None

    @property
    def n_dof(self) -> int:
        return len(self.pos)

    # the structure protocol of the rigid-body forms (shared with RigidTree)
    #: parent body of each body: a chain
    parent = property(lambda self: tuple(range(-1, self.n_dof - 1)))
    joint_types = property(lambda self: ("revolute",) * self.n_dof)

    def motion_subspaces(self) -> np.ndarray:
        """``(n, 6)`` hinge motion subspaces (see :func:`motion_subspaces`)."""
        return motion_subspaces(self)

    def joint_transform(self, i: int, qi: Array):
        """Body ``i``'s frame in its parent's (see :func:`joint_transform`)."""
        return joint_transform(self, i, qi)

    def frames(self, q: Array):
        """World frames of the bodies (see :func:`frames`)."""
        return frames(self, q)

    def inertial_arrays(self, params, dtype):
        """``mass (n,)``, centre of mass ``(n, 3)``, central inertia ``(n, 3, 3)``, gravity ``(3,)``."""
        return inertial_arrays(self.n_dof, params, dtype)

    def spatial_inertias(self, params, dtype):
        """``(n, 6, 6)`` spatial inertias at the body origins, and gravity ``(3,)``."""
        from dynamo._core.fastdyn import spatial_inertias_com

        mass, com, inertia, gravity = self.inertial_arrays(params, dtype)
        return spatial_inertias_com(mass, com, inertia), gravity

    def has_passive(self) -> bool:
        """A serial arm models no armature, damping or friction."""
        return False

    def mujoco_model(self):
        """A compiled ``mujoco.MjModel`` of :attr:`mjcf`."""
        import mujoco

        return mujoco.MjModel.from_xml_string(self.mjcf)

    def pinocchio_model(self):
        """A Pinocchio model of :attr:`mjcf` with MuJoCo's gravity (Pinocchio 4.1's MJCF
        parser ignores ``<option gravity>``, so it is copied over)."""
        import tempfile

        import pinocchio as pin

        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, f"{self.name}.xml")
            with open(path, "w") as f:
                f.write(self.mjcf)
            model = pin.buildModelFromMJCF(path)
        model.gravity.linear = np.array([self.params[k] for k in ("gx", "gy", "gz")], float)
        return model


def _lagrangian_of(arm: SerialArm):
    n = arm.n_dof

    def lagrangian(q, qd, p):
        """L = Σ_bodies T − V (J); ``q, qd: (n,)`` rad, rad/s."""
        mass, com, inertia_c, gravity = inertial_arrays(n, p, q.dtype)
        inertia_o = jax.vmap(parallel_axis)(inertia_c, mass, com)

        def body(i, m, c, I):
            def pose(q_):
                R, x = frames(arm, q_)
                return R[i], x[i]

            return rigid_body_energies(pose, q, qd, m, c, I, gravity)

        # vmap over the body index: the chain does not depend on i, so it is traced once.
        T, V = jax.vmap(body)(jnp.arange(n), mass, com, inertia_o)
        return jnp.sum(T) - jnp.sum(V)

    return lagrangian


def _sampler(ranges):
    lo, hi = (np.array(x, float) for x in zip(*ranges))

    def sample_q(key, shape=()):
        """Configurations uniform in the joint ranges (±π where the MJCF gives none)."""
        return jax.random.uniform(key, tuple(shape) + (len(lo),), minval=lo, maxval=hi)

    return sample_q


def from_mjcf(path_or_xml: str, name: Optional[str] = None) -> SerialArm:
    """A :class:`SerialArm` from an MJCF file path or MJCF text (compiled by MuJoCo).

    Raises:
      InputError: not a serial chain of one hinge joint per body (free/ball/slide joints,
        branches, bodies without a joint, equality constraints, actuators with gear ≠ …).
    """
    import mujoco

    if not isinstance(path_or_xml, str) or not path_or_xml.strip():
        raise InputError("from_mjcf needs an MJCF file path or MJCF text")
    text = path_or_xml
    if not path_or_xml.lstrip().startswith("<"):
        if not os.path.isfile(path_or_xml):
            raise InputError(f"MJCF file {path_or_xml!r} does not exist")
        with open(path_or_xml) as f:
            text = f.read()
    try:
        m = mujoco.MjModel.from_xml_string(text)
    except ValueError as err:
        raise InputError(f"MuJoCo cannot compile the MJCF: {str(err).splitlines()[0]}") from err
    n = m.nbody - 1
    if n < 1 or m.njnt != n or m.nv != n:
        raise InputError(f"need one hinge joint per body, got {n} bodies, {m.njnt} joints, nv = {m.nv}")
    for b in range(1, m.nbody):
        if m.body_parentid[b] != b - 1 or m.body_jntnum[b] != 1:
            raise InputError(f"body {b} is not a link of a serial chain with one joint")
        j = m.body_jntadr[b]
        if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            raise InputError(f"joint {j} is not a hinge; only revolute serial arms are supported")
    if m.neq or np.any(m.dof_damping) or np.any(m.dof_armature) or np.any(m.dof_frictionloss):
        raise InputError(
            "the MJCF has equality constraints, damping, armature or friction loss; "
            "the serial-arm System models none of them"
        )
    params = {}
    for i in range(1, n + 1):
        Ri = _quat_to_mat(m.body_iquat[i])
        Ic = Ri @ np.diag(m.body_inertia[i]) @ Ri.T
        params[f"m{i}"] = float(m.body_mass[i])
        for a, v in zip("xyz", m.body_ipos[i]):
            params[f"c{i}{a}"] = float(v)
        for k, (r, s) in zip(_INERTIA_KEYS, ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))):
            params[f"I{i}{k}"] = float(Ic[r, s])
    for a, v in zip("xyz", m.opt.gravity):
        params[f"g{a}"] = float(v)
    if name is None:
        import xml.etree.ElementTree as ET

        name = ET.fromstring(text).get("model") or f"arm{n}"
    ranges = [tuple(m.jnt_range[j]) if m.jnt_limited[j] else (-np.pi, np.pi) for j in range(n)]
    joint_names = tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"q{j + 1}" for j in range(n))
    arm = SerialArm(
        name=name,
        mjcf=text,
        pos=np.array(m.body_pos[1:], float),
        rot=np.stack([_quat_to_mat(qt) for qt in m.body_quat[1:]]),
        axis=np.array(m.jnt_axis, float),
        jpos=np.array(m.jnt_pos, float),
        params=params,
    )
    units = {k: ("kg" if k[0] == "m" else "m" if k[0] == "c" else "kg m^2" if k[0] == "I" else "m/s^2") for k in params}
    system = System(
        name=name,
        q_names=joint_names,
        lagrangian=_lagrangian_of(arm),
        params=params,
        param_units=units,
        positive_params=tuple(f"m{i}" for i in range(1, n + 1)),
        description=f"{n}-link serial arm of hinge joints (MJCF {name})",
        sample_q=_sampler(ranges),
        chain=arm,
    )
    object.__setattr__(arm, "system", system)
    return arm


def generate(n: int, seed: int = 0) -> SerialArm:
    """A random physical ``n``-link revolute arm (``N_MIN <= n <= N_MAX``), as MJCF and System.

    Joint axes cycle z, y, y (a yaw joint, then pitch joints, like ``arm6.xml``); links are
    0.08–0.45 m long with masses falling from about 8 kg to 0.2 kg along the chain; each
    body's inertia is that of a box of random proportions about its centre of mass, turned by
    a random rotation (a full tensor). Written by :func:`dynamo._core.mjcf.mjcf_from_model`
    (explicit inertials, contact off, RK4, dt = 1 ms) and read back with :func:`from_mjcf`.
    """
    from dynamo._core.mjcf import mjcf_from_model

    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or not N_MIN <= n <= N_MAX:
        raise InputError(f"n must be an integer in {N_MIN}..{N_MAX}, got {n!r}")
    rng = np.random.default_rng(seed)
    axes = {"z": np.array([0.0, 0.0, 1.0]), "y": np.array([0.0, 1.0, 0.0])}
    bodies = []
    for i in range(n):
        kind = "zyy"[i % 3]
        length = rng.uniform(0.08, 0.45)
        mass = 8.0 * (0.2 / 8.0) ** (i / max(n - 1, 1)) * rng.uniform(0.8, 1.2)
        along = np.array([0.0, 0.0, 1.0]) if kind == "z" else np.array([1.0, 0.0, 0.0])
        com = along * length * rng.uniform(0.3, 0.6) + rng.uniform(-0.01, 0.01, 3)
        dims = np.array([length, 0.05, 0.05]) * rng.uniform(0.6, 1.4, 3)
        principal = (
            mass
            / 12.0
            * np.array([dims[1] ** 2 + dims[2] ** 2, dims[0] ** 2 + dims[2] ** 2, dims[0] ** 2 + dims[1] ** 2])
        )
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        Ic = Q @ np.diag(principal) @ Q.T
        prev_len = bodies[-1]["_len"] if bodies else 0.1
        prev_along = bodies[-1]["_along"] if bodies else np.array([0.0, 0.0, 1.0])
        bodies.append(
            {
                "name": f"l{i + 1}",
                "parent": None if i == 0 else f"l{i}",
                "pos": prev_along * prev_len + np.array([0.0, rng.uniform(-0.1, 0.1), 0.0]),
                "rot": np.eye(3),
                "joint": {"name": f"j{i + 1}", "type": "hinge", "axis": axes[kind], "range": None},
                "mass": float(mass),
                "com": com,
                "inertia": Ic + mass * (com @ com * np.eye(3) - np.outer(com, com)),  # about the origin
                "_len": length,
                "_along": along,
            }
        )
    model = {"name": f"arm{n}", "gravity": np.array([0.0, 0.0, -9.81]), "bodies": bodies}
    return from_mjcf(mjcf_from_model(model), name=f"arm{n}_s{seed}")
