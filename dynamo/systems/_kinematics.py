"""Kinematics of named frames on every rigid system: poses, geometric and analytic
Jacobians and their time derivative (the ``System`` methods ``forward_kinematics``,
``frame_jacobian``, ``analytic_jacobian``, ``frame_jacobian_time_derivative`` and
``frame_names`` run these).

A system knows its frames through a :class:`FrameKinematics` object (``System.kinematics``):

* :class:`TreeKinematics`, made automatically for a System whose ``chain`` is a
  :class:`~dynamo.systems.rigid_tree.RigidTree` (robots read from URDF/MJCF) or a
  :class:`~dynamo.systems.serial_arm.SerialArm`. Frames: every link/body name of the file
  (``RigidTree.frames_fixed``: moving bodies, links fused by fixed joints, the root; a
  MuJoCo body with several joints also has the intermediate ``"<body>_<joint>"`` links),
  plus, for a tree read from MJCF text, its named sites; for a SerialArm the MJCF's body
  names, ``"world"`` and its named sites. Sites are read through MuJoCo on first use (none
  where MuJoCo cannot compile the stored text, e.g. one that includes files by relative
  path; none for :func:`~dynamo.systems.loaders.from_mujoco`, which has no text). The
  geometry is structure: ``params`` do not enter.
* :class:`FunctionKinematics`: a table ``name -> pose(q, params) -> (R, p)``, for robots
  whose kinematics is code. :func:`carm_kinematics` and :func:`phantom_kinematics` are the
  registered robots' (their frame names are listed there).

Conventions (Pinocchio's, so results compare entry for entry with
``pin.getFrameJacobian``):

* pose of frame f: ``(R (3, 3), p (3,))`` with ``x_world = R x_f + p`` (world = the base);
* a Jacobian is ``(6, n)``, LINEAR part first, ``ν = J q̇``, in a ``reference``:

  - ``"local_world_aligned"`` (default; Pinocchio LOCAL_WORLD_ALIGNED): ``(ṗ, ω)``, the
    velocity of the frame origin and the angular velocity, both in world axes;
  - ``"world"`` (Pinocchio WORLD): the spatial twist ``(ṗ − ω × p, ω)``, i.e. the velocity
    of the body point at the world origin, world axes;
  - ``"local"`` (Pinocchio LOCAL): ``(Rᵀ ṗ, Rᵀ ω)``, frame axes at the frame origin;
* the analytic Jacobian is ``d/dq`` of ``(p, rpy)`` with roll-pitch-yaw angles
  ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (URDF's and ``pin.rpy.matrixToRpy``'s convention,
  :func:`rpy`; pitch in [−π/2, π/2]): rows 0-2 ``ṗ``, rows 3-5 ``(roll, pitch, yaw)``
  rates, ``= blockdiag(I, E(rpy)⁻¹) J_lwa`` with ``ω = E(rpy) d(rpy)/dt``
  (:func:`rpy_rate_matrix`). SINGULAR at pitch = ±π/2 (cos pitch = 0; there roll and yaw
  are not defined and the rows 3 and 5 divide by cos pitch: inf/NaN or huge);
* ``J̇(q, q̇)`` is the time derivative of the Jacobian in the same reference, ``Σ_k ∂J/∂q_k
  q̇_k``, by one JVP of J (Pinocchio's ``getFrameJacobianTimeVariation``); the frame's
  acceleration is ``J q̈ + J̇ q̇`` in that reference (the spatial one for ``"world"``).

Trees compute J in one pass over the joint frames (column i, for joint i on the path from
the frame's body to the root: ``(a_i × (p − o_i), a_i)`` for a hinge with world axis
``a_i`` through ``o_i``, ``(a_i, 0)`` for a slide, zero elsewhere); function kinematics by
forward-mode differentiation of the pose (``ω_i = (∂R/∂q_i Rᵀ)^∨``). The tree code uses
broadcast products for its 3×3 algebra (no ``dot_general``: cheaper to compile and run
on CPU for such small matrices).

The batched entry points (:func:`forward_kinematics`, :func:`frame_jacobian`, …) take
``q (n,)`` or batch-first ``(..., n)`` and return ``(..., 3, 3)``, ``(..., 3)``,
``(..., 6, n)``; they are jittable, differentiable (``jax.grad``/``jacfwd``/``jvp`` pass
through them) and keep the input's floating dtype. The System methods check their input
first and run one compiled program per (kinematics, quantity, frame, reference) and
argument shape/dtype, kept weakly per kinematics object.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core.fastdyn import matmul_trailing, matvec_trailing
from dynamo._core.kinematics import vee
from dynamo.errors import InputError

Array = jax.Array

__all__ = [
    "REFERENCES",
    "FrameKinematics",
    "FunctionKinematics",
    "TreeKinematics",
    "analytic_jacobian",
    "carm_kinematics",
    "evaluate",
    "for_chain",
    "forward_kinematics",
    "frame_jacobian",
    "frame_jacobian_time_derivative",
    "phantom_kinematics",
    "require",
    "rpy",
    "rpy_rate_matrix",
]

#: the Jacobian references (Pinocchio's WORLD, LOCAL, LOCAL_WORLD_ALIGNED)
REFERENCES = ("world", "local", "local_world_aligned")
_QUANTITIES = ("pose", "jacobian", "analytic_jacobian", "jacobian_dot")


# ---------------------------------------------------------------------------------------
# orientation parametrization
# ---------------------------------------------------------------------------------------


def rpy(R: Array) -> Array:
    """Roll-pitch-yaw ``(r, p, y)`` of ``R = Rz(y) Ry(p) Rx(r)`` ``(..., 3, 3)`` → ``(..., 3)``
    rad: ``p = atan2(−R₂₀, √(R₀₀² + R₁₀²)) ∈ [−π/2, π/2]``, ``r = atan2(R₂₁, R₂₂)``,
    ``y = atan2(R₁₀, R₀₀)`` (URDF's angles, ``pin.rpy.matrixToRpy`` away from the
    singularity). At ``p = ±π/2`` roll and yaw are not defined (gradients infinite)."""
    r = jnp.arctan2(R[..., 2, 1], R[..., 2, 2])
    p = jnp.arctan2(-R[..., 2, 0], jnp.sqrt(R[..., 0, 0] ** 2 + R[..., 1, 0] ** 2))
    y = jnp.arctan2(R[..., 1, 0], R[..., 0, 0])
    return jnp.stack([r, p, y], axis=-1)


def rpy_rate_matrix(angles: Array) -> Array:
    """``E (3, 3)`` with ``ω = E (ṙ, ṗ, ẏ)`` (world-axes angular velocity of
    ``Rz(y) Ry(p) Rx(r)``): columns ``Rz(y) Ry(p) e_x``, ``Rz(y) e_y``, ``e_z``;
    ``det E = cos p`` (singular at ``p = ±π/2``). One unbatched ``angles (3,)``."""
    _, p, y = angles[0], angles[1], angles[2]
    cp, sp, cy, sy = jnp.cos(p), jnp.sin(p), jnp.cos(y), jnp.sin(y)
    z, o = jnp.zeros_like(p), jnp.ones_like(p)
    return jnp.stack([jnp.stack([cy * cp, -sy, z]), jnp.stack([sy * cp, cy, z]), jnp.stack([-sp, z, o])])


def _rpy_rates(angles: Array, omega: Array) -> Array:
    """``E(angles)⁻¹ ω`` in closed form, ``omega (3, ...)`` (columns of a Jacobian)."""
    p, y = angles[1], angles[2]
    cp, sp, cy, sy = jnp.cos(p), jnp.sin(p), jnp.cos(y), jnp.sin(y)
    roll = (cy * omega[0] + sy * omega[1]) / cp
    pitch = -sy * omega[0] + cy * omega[1]
    yaw = omega[2] + sp * roll
    return jnp.stack([roll, pitch, yaw])


# ---------------------------------------------------------------------------------------
# frame kinematics objects
# ---------------------------------------------------------------------------------------


class FrameKinematics:
    """The named frames of a system (base class).

    Subclasses give :attr:`frame_names`, :attr:`n_dof`, :meth:`pose` for ONE state and
    optionally a faster :meth:`jacobian_lwa`. ``uses_params``: whether the poses depend
    on the System's params (False for trees: their geometry is structure).
    Hashable by identity.
    """

    uses_params = True
    param_names = None
    name = "system"

    @property
    def frame_names(self) -> tuple[str, ...]:
        raise NotImplementedError

    @property
    def n_dof(self) -> int:
        raise NotImplementedError

    def pose(self, q: Array, frame: str, params) -> tuple[Array, Array]:
        """``(R (3, 3), p (3,))`` of ``frame`` in the world, ``q (n,)`` one state."""
        raise NotImplementedError

    def jacobian_lwa(self, q: Array, frame: str, params) -> Array:
        """``(6, n)`` LOCAL_WORLD_ALIGNED Jacobian ``(ṗ, ω)`` of one state (default: by
        forward-mode differentiation of :meth:`pose`)."""

        def f(x):
            return self.pose(x, frame, params)

        R, _ = f(q)
        dR, dp = jax.jacfwd(f)(q)

        def omega(dRi):
            W = dRi @ R.T
            return vee(0.5 * (W - W.T))

        ang = jax.vmap(omega, in_axes=2, out_axes=1)(dR)
        return jnp.concatenate([dp, ang], axis=0)

    def check_frame(self, frame, owner: str | None = None) -> str:
        """``frame`` if it names a frame, else a one-line :class:`InputError` listing some
        (naming ``owner``, default :attr:`name`)."""
        names = self.frame_names
        if not isinstance(frame, str) or frame not in names:
            shown = ", ".join(repr(n) for n in names[:8]) + (", ..." if len(names) > 8 else "")
            raise InputError(
                f"system {owner or self.name!r} has no frame {frame!r}; its {len(names)} frames include "
                f"{shown} (see System.frame_names)"
            )
        return frame


class TreeKinematics(FrameKinematics):
    """Frames of a :class:`~dynamo.systems.rigid_tree.RigidTree` or a
    :class:`~dynamo.systems.serial_arm.SerialArm` (see the module docstring for names).

    ``frames``: optional ``name -> (body index or −1, R (3, 3), p (3,))`` (the frame in the
    moving body's frame; −1: the base); default the tree's ``frames_fixed``, or for a
    SerialArm its MJCF bodies and sites (through MuJoCo, on first use)."""

    uses_params = False

    def __init__(self, chain, frames: Mapping[str, tuple] | None = None, name: str | None = None):
        self.chain = chain
        self.name = name or getattr(chain, "name", "system")
        self._frames = None if frames is None else dict(frames)
        self._lock = threading.Lock()

    @property
    def n_dof(self) -> int:
        return self.chain.n_dof

    @property
    def frames(self) -> dict[str, tuple]:
        """``name -> (body index or −1, R (3, 3), p (3,))``."""
        with self._lock:
            if self._frames is None:
                fixed = getattr(self.chain, "frames_fixed", None)
                if fixed:
                    frames = dict(fixed)
                    for k, v in _mjcf_sites(self.chain, frames).items():
                        frames.setdefault(k, v)
                    self._frames = frames
                else:
                    self._frames = _serial_arm_frames(self.chain)
            return self._frames

    @property
    def frame_names(self) -> tuple[str, ...]:
        return tuple(self.frames)

    def _path(self, b: int) -> tuple[int, ...]:
        """The moving bodies from the root to ``b`` (root first)."""
        path = []
        while b >= 0:
            path.append(b)
            b = self.chain.parent[b]
        return tuple(reversed(path))

    def _path_frames(self, q, b):
        """World frames ``{i: (R_i, x_i)}`` of the bodies on the path to ``b`` (only those)."""
        out = {}
        for i in self._path(b):
            R_rel, t = self.chain.joint_transform(i, q[i])
            p = self.chain.parent[i]
            if p < 0:
                out[i] = (R_rel, t)
            else:
                Rp, xp = out[p]
                out[i] = (matmul_trailing(Rp, R_rel), xp + matvec_trailing(Rp, t))
        return out

    def pose(self, q, frame, params=None):
        b, Rf, pf = self.frames[frame]
        c = lambda a: jnp.asarray(a, q.dtype)
        if b < 0:
            return c(Rf), c(pf)
        Rb, xb = self._path_frames(q, b)[b]
        return matmul_trailing(Rb, c(Rf)), xb + matvec_trailing(Rb, c(pf))

    def jacobian_lwa(self, q, frame, params=None):
        b, _, pf = self.frames[frame]
        n = self.n_dof
        if b < 0:
            return jnp.zeros((6, n), q.dtype)
        c = lambda a: jnp.asarray(a, q.dtype)
        frames = self._path_frames(q, b)
        Rb, xb = frames[b]
        p = xb + matvec_trailing(Rb, c(pf))
        zero = jnp.zeros(6, q.dtype)
        cols = [zero] * n
        for i, (Ri, xi) in frames.items():
            a = matvec_trailing(Ri, c(self.chain.axis[i]))  # world joint axis (fixed by its own rotation)
            if self.chain.joint_types[i] == "revolute":
                o = xi + matvec_trailing(Ri, c(self.chain.jpos[i]))  # a point on it
                cols[i] = jnp.concatenate([jnp.cross(a, p - o), a])
            else:
                cols[i] = jnp.concatenate([a, jnp.zeros(3, q.dtype)])
        return jnp.stack(cols, axis=1)


def _mjcf_sites(tree, frames) -> dict[str, tuple]:
    """The named sites of a tree read from MJCF text (``tree.source``), each in the frame of
    the moving body its MuJoCo body is welded to; none where MuJoCo cannot compile the text
    (e.g. it includes files by relative path) or the tree came from elsewhere."""
    source = getattr(tree, "source", None)
    if not source or source[0] != "mjcf":
        return {}
    try:
        import mujoco

        m = mujoco.MjModel.from_xml_string(source[1])
    except Exception:  # noqa: BLE001  (no MuJoCo, or a file it reads only from its path)
        return {}
    out = {}
    for s in range(m.nsite):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, s)
        b = int(m.site_bodyid[s])
        body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
        if not name or body not in frames:
            continue
        k, Rb, pb = frames[body]
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.site_quat[s])
        out[name] = (k, Rb @ R.reshape(3, 3), Rb @ np.array(m.site_pos[s], float) + pb)
    return out


def _serial_arm_frames(arm) -> dict[str, tuple]:
    """A SerialArm's frames: ``"world"``, its MJCF bodies (in body axes) and sites (MuJoCo)."""
    import mujoco

    m = arm.mujoco_model()
    name = lambda kind, i, default: mujoco.mj_id2name(m, kind, i) or default
    out = {name(mujoco.mjtObj.mjOBJ_BODY, 0, "world"): (-1, np.eye(3), np.zeros(3))}
    for b in range(1, m.nbody):
        out[name(mujoco.mjtObj.mjOBJ_BODY, b, f"body{b}")] = (b - 1, np.eye(3), np.zeros(3))
    for s in range(m.nsite):
        site = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, s)
        if site:
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, m.site_quat[s])
            out.setdefault(site, (int(m.site_bodyid[s]) - 1, R.reshape(3, 3), np.array(m.site_pos[s], float)))
    return out


class FunctionKinematics(FrameKinematics):
    """Frames given as functions: ``poses`` maps each name to ``pose(q (n,), params) ->
    (R (3, 3), p (3,))`` (one state; jnp code). ``uses_params``: whether they read params;
    ``param_names``: optionally the only params they read (the compiled programs then take
    just those)."""

    def __init__(
        self,
        poses: Mapping[str, Callable],
        n_dof: int,
        name: str = "system",
        uses_params: bool = True,
        param_names: Sequence[str] | None = None,
    ):
        self.poses = dict(poses)
        self._n = int(n_dof)
        self.name = name
        self.uses_params = bool(uses_params)
        self.param_names = None if param_names is None else tuple(param_names)

    @property
    def n_dof(self) -> int:
        return self._n

    @property
    def frame_names(self) -> tuple[str, ...]:
        return tuple(self.poses)

    def pose(self, q, frame, params=None):
        R, p = self.poses[frame](q, params)
        return jnp.asarray(R, q.dtype), jnp.asarray(p, q.dtype)


def for_chain(chain, name: str | None = None) -> TreeKinematics | None:
    """The :class:`TreeKinematics` of a RigidTree or SerialArm chain; None for anything else."""
    from dynamo.systems.rigid_tree import RigidTree
    from dynamo.systems.serial_arm import SerialArm

    if isinstance(chain, (RigidTree, SerialArm)):
        return TreeKinematics(chain, name=name)
    return None


# ---------------------------------------------------------------------------------------
# the registered rigid robots
# ---------------------------------------------------------------------------------------


def _rt(T):
    return T[:3, :3], T[:3, 3]


def carm_kinematics() -> FunctionKinematics:
    """Frames of the GOLD C-Arm (:mod:`dynamo.systems.carm_kinematics`), in the base frame {B}:

    * ``"base"``: {B} = {0} itself (identity);
    * ``"link1"`` … ``"link6"``: the modified (Craig) DH frames {1}..{6} of Table 2.1
      (``carm_kinematics.link_transforms``);
    * ``"wrist"``: the wrist frame {W} = {6} (``carm_kinematics.forward_kinematics``);
    * ``"port"``: the RAVEN base frame {P} at the port (``carm_kinematics.base_to_port``,
      reads L3, L4, L5).

    Poses read the params L1, L2 (and L3..L5 for the port). q = (d1 (m), θ2..θ6 (rad)).
    """
    from dynamo.systems import carm_kinematics as ck

    def base(q, p):
        return jnp.eye(3, dtype=q.dtype), jnp.zeros(3, q.dtype)

    def link(i):
        return lambda q, p: _rt(ck.link_transforms(q, p)[i])

    poses = {"base": base}
    poses.update({f"link{i + 1}": link(i) for i in range(ck.N_JOINTS)})
    poses["wrist"] = lambda q, p: _rt(ck.forward_kinematics(q, p))
    poses["port"] = lambda q, p: _rt(ck.base_to_port(q, p))
    return FunctionKinematics(poses, ck.N_JOINTS, name="carm", param_names=("L1", "L2", "L3", "L4", "L5"))


def phantom_kinematics() -> FunctionKinematics:
    """Frames of the PHANToM 1.5 (:mod:`dynamo.systems.phantom`), all in the fixed
    KINEMATICS frame {s} of the paper's eqs 2–6 (the frame of ``phantom.forward_kinematics``):

    * ``"world"``: {s} itself (identity);
    * ``"end_effector"``: the tool frame g_st(θ) (``phantom.forward_kinematics``, eqs 7–9);
    * ``"base"``, ``"BE"``, ``"DF"``, ``"A"``, ``"C"``: the segment frames of
      ``phantom.segment_poses`` (the Lagrangian's; ``"A"`` and ``"C"`` sit at the segments'
      centres of mass, the others at the joint axes' common point). Those are given in the
      DYNAMICS frame, whose origin is the point where the three joint axes meet; it is {s}
      moved by ``(0, l2, −l1)`` (same axes), so here ``p = p_dynamics + (0, l2, −l1)``.

    Poses read the params l1, l2 (and l3 for segment C). q = (θ1, θ2, θ3) rad.
    """

    def world(q, p):
        return jnp.eye(3, dtype=q.dtype), jnp.zeros(3, q.dtype)

    def end_effector(q, p):
        from dynamo.systems import phantom as ph  # (that module builds its System with these frames)

        return _rt(ph.forward_kinematics(q, p))

    def segment(name):
        def pose(q, p):
            from dynamo.systems import phantom as ph

            R, x = ph.segment_poses(q, p)[name](q)
            z = jnp.zeros((), q.dtype)
            return R, x + jnp.stack([z, p["l2"] + z, -p["l1"] + z])

        return pose

    poses = {"world": world, "end_effector": end_effector}
    poses.update({s: segment(s) for s in ("base", "BE", "DF", "A", "C")})
    return FunctionKinematics(poses, 3, name="phantom")


# ---------------------------------------------------------------------------------------
# one state
# ---------------------------------------------------------------------------------------


def _in_reference(J_lwa: Array, R: Array, p: Array, reference: str) -> Array:
    lin, ang = J_lwa[:3], J_lwa[3:]
    if reference == "local_world_aligned":
        return J_lwa
    if reference == "world":
        return jnp.concatenate([lin - jnp.cross(ang.T, p[None, :]).T, ang], axis=0)
    return jnp.concatenate([matmul_trailing(R.T, lin), matmul_trailing(R.T, ang)], axis=0)  # local


def _jacobian_one(kin, q, frame, params, reference):
    J = kin.jacobian_lwa(q, frame, params)
    if reference == "local_world_aligned":
        return J
    R, p = kin.pose(q, frame, params)
    return _in_reference(J, R, p, reference)


def _analytic_one(kin, q, frame, params):
    R, _ = kin.pose(q, frame, params)
    J = kin.jacobian_lwa(q, frame, params)
    return jnp.concatenate([J[:3], _rpy_rates(rpy(R), J[3:])], axis=0)


def _jacobian_dot_one(kin, q, qd, frame, params, reference):
    return jax.jvp(lambda x: _jacobian_one(kin, x, frame, params, reference), (q,), (qd,))[1]


def _check_reference(reference) -> str:
    if not isinstance(reference, str) or reference not in REFERENCES:
        raise InputError(f"reference must be one of {', '.join(map(repr, REFERENCES))}, got {reference!r}")
    return reference


def _batched(fn, states, n):
    """``fn(*one_states)`` over the leading axes of ``states (..., n)`` (flattened, vmapped)."""
    batch = states[0].shape[:-1]
    if not batch:
        return fn(*states)
    flat = [s.reshape((-1, n)) for s in states]
    out = jax.vmap(fn)(*flat)
    return jax.tree_util.tree_map(lambda a: a.reshape(batch + a.shape[1:]), out)


def _unchecked(kin, quantity, frame, reference, params, q, qd=None):
    n = kin.n_dof
    if quantity == "pose":
        return _batched(lambda x: kin.pose(x, frame, params), (q,), n)
    if quantity == "jacobian":
        return _batched(lambda x: _jacobian_one(kin, x, frame, params, reference), (q,), n)
    if quantity == "analytic_jacobian":
        return _batched(lambda x: _analytic_one(kin, x, frame, params), (q,), n)
    return _batched(lambda x, v: _jacobian_dot_one(kin, x, v, frame, params, reference), (q, qd), n)


def _states(kin, named):
    out = []
    for label, x in named:
        a = x if isinstance(x, (jax.Array, jax.core.Tracer)) else jnp.asarray(x)
        if a.ndim < 1 or a.shape[-1] != kin.n_dof:
            raise InputError(f"{label} must have shape ({kin.n_dof},) or (..., {kin.n_dof}), got {tuple(a.shape)}")
        if not jnp.issubdtype(a.dtype, jnp.floating):
            a = a.astype(jnp.result_type(float))
        out.append(a)
    if len({tuple(a.shape) for a in out}) > 1:
        raise InputError(
            f"{', '.join(lb for lb, _ in named)} must have the same shape, got "
            f"{', '.join(f'{lb} {tuple(a.shape)}' for (lb, _), a in zip(named, out))}"
        )
    dtype = jnp.result_type(*out)
    return [a.astype(dtype) for a in out]


def forward_kinematics(kin: FrameKinematics, q, frame: str, params=None) -> tuple[Array, Array]:
    """Pose ``(R (..., 3, 3), p (..., 3))`` of ``frame`` for ``q (n,)`` or ``(..., n)``
    (no input checks beyond shapes; jittable, differentiable)."""
    (q,) = _states(kin, (("q", q),))
    return _unchecked(kin, "pose", kin.check_frame(frame), None, params, q)


def frame_jacobian(
    kin: FrameKinematics, q, frame: str, params=None, *, reference: str = "local_world_aligned"
) -> Array:
    """Geometric Jacobian ``(..., 6, n)`` of ``frame`` in ``reference`` (module docstring)."""
    (q,) = _states(kin, (("q", q),))
    return _unchecked(kin, "jacobian", kin.check_frame(frame), _check_reference(reference), params, q)


def analytic_jacobian(kin: FrameKinematics, q, frame: str, params=None) -> Array:
    """``d(p, rpy)/dq`` ``(..., 6, n)`` (roll-pitch-yaw, :func:`rpy`; singular at pitch ±π/2)."""
    (q,) = _states(kin, (("q", q),))
    return _unchecked(kin, "analytic_jacobian", kin.check_frame(frame), None, params, q)


def frame_jacobian_time_derivative(
    kin: FrameKinematics, q, qd, frame: str, params=None, *, reference: str = "local_world_aligned"
) -> Array:
    """``J̇(q, q̇) = Σ_k ∂J/∂q_k q̇_k`` ``(..., 6, n)`` in ``reference`` (one JVP of J)."""
    q, qd = _states(kin, (("q", q), ("qd", qd)))
    return _unchecked(kin, "jacobian_dot", kin.check_frame(frame), _check_reference(reference), params, q, qd)


# ---------------------------------------------------------------------------------------
# the System methods: checked, then one compiled program
# ---------------------------------------------------------------------------------------

_PROGRAMS: weakref.WeakKeyDictionary[FrameKinematics, dict] = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


def _program(kin, quantity, frame, reference):
    with _LOCK:
        table = _PROGRAMS.get(kin)
        if table is None:
            table = _PROGRAMS[kin] = {}
        key = (quantity, frame, reference)
        prog = table.get(key)
        if prog is None:
            ref = weakref.ref(kin)  # the program must not keep its kinematics alive

            def run(params, *states):
                return _unchecked(ref(), quantity, frame, reference, params, *states)

            prog = table[key] = jax.jit(run)
        return prog


def require(system) -> FrameKinematics:
    """``system.kinematics``, or a one-line :class:`InputError` naming the system."""
    kin = getattr(system, "kinematics", None)
    if kin is None:
        raise InputError(
            f"system {system.name!r} has no kinematics (no named frames); robots read from URDF/MJCF, "
            "serial arms, carm and phantom have them, or pass System(kinematics=...)"
        )
    return kin


def evaluate(system, quantity: str, frame, params, named, reference: str | None = None) -> Any:
    """Check and run ``quantity`` (``"pose"``, ``"jacobian"``, ``"analytic_jacobian"``,
    ``"jacobian_dot"``) of ``system``'s ``frame`` on the states ``named`` (``(label,
    value)``, each ``(n,)`` or ``(..., n)``). One-line :class:`InputError`\\ s: no
    kinematics, unknown frame or reference, bad state shape/dtype/values."""
    from dynamo._compiled import state_arrays

    kin = require(system)
    if quantity not in _QUANTITIES:
        raise InputError(f"unknown kinematic quantity {quantity!r}")
    kin.check_frame(frame, system.name)
    if reference is not None:
        _check_reference(reference)
    states, dtype = state_arrays(system, "batch_first", *named)
    states = [jnp.asarray(s, dtype) for s in states]
    return _program(kin, quantity, frame, reference)(_params(system, kin, params, dtype), *states)


_PUBLISHED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # system -> {dtype: prepared params}


def _params(system, kin, params, dtype):
    """The params a compiled program takes: checked, of ``dtype``, only those the kinematics
    reads (none for a tree); the published ones prepared once per (system, dtype)."""

    def select(p):
        return p if kin.param_names is None else {k: p[k] for k in kin.param_names}

    if not kin.uses_params:
        if params is not None:
            system.check_params(params)  # checked, though the geometry does not read them
        return {}
    if params is not None:
        return select(system.host_params(params, dtype))
    with _LOCK:
        table = _PUBLISHED.get(system)
        if table is None:
            table = _PUBLISHED[system] = {}
        if dtype not in table:
            table[dtype] = select(system.host_params(None, dtype))
        return table[dtype]
