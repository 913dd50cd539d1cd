"""MJCF export of rigid systems (``dynamo export-mjcf``, :func:`dynamo.export_mjcf`), through
the writer of :mod:`dynamo._core.mjcf` (whose docstring gives the rigid-body model format).

Exportable: the registered systems whose module has ``rigid_body_model(params=None)``
(carm; phantom, a closed linkage written with two equality constraints), every system read
from a URDF or MJCF file (its ``chain`` a :class:`~dynamo.systems.rigid_tree.RigidTree`) and
the serial arms of :mod:`dynamo.systems.serial_arm`. With ``params`` (e.g. the result of an
identification) the file carries those values instead of the published ones.

A tree is written body for body: mass, centre of mass ``h / m`` and the inertia about the
centre of mass (from the params' inertia about the body origin), the joint axis through
``jpos``, the joint's armature, damping and friction loss, one ``<motor>`` per joint (gear 1,
``ctrlrange`` from the file's effort limit where it gives one: a URDF's ``<limit effort>``,
an MJCF's ``actuatorfrcrange`` or a motor's ``ctrlrange`` × gear), contact off. A massless
body carrying just one joint, whose child sits at its origin (how a MuJoCo body with several
joints is read), becomes one body with several joints again. MuJoCo needs a positive mass
and principal inertias in every moving body: where a body has none, ``1e-12`` (kg, kg m²)
is written, and the file says so in a comment. dynamo's friction loss is smooth
(``tanh(q̇/v_f)``), MuJoCo's a constraint: equal in the limit ``v_f → 0``.
"""

from __future__ import annotations

import importlib
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from typing import Any

import numpy as np

from dynamo._core.mjcf import mjcf_from_model
from dynamo.errors import DynamoError, InputError

__all__ = [
    "EXPORT_TOLERANCE",
    "check_export",
    "coordinate_map",
    "export_mjcf",
    "mjcf_from_model",
    "mujoco_model",
    "phantom_model",
    "rigid_body_model_of",
    "tree_model",
]

#: max relative error of M and the bias of an exported file read back by MuJoCo
EXPORT_TOLERANCE = 1e-10
_PAD = 1e-12  # kg, kg m²: MuJoCo's minimum of a moving body's mass and principal inertias is 1e-15
_NOT_RIGID = {
    "continuum": "a continuum robot (bending sections), not rigid bodies",
    "continuum_cc": "a continuum robot (bending sections), not rigid bodies",
    "flexpar": "a flexible-joint parallel robot (joint springs between motors and links)",
}


def _registered(system) -> str | None:
    from dynamo import systems

    if isinstance(system, str):
        systems.load(system)  # UnknownSystemError for an unknown name
        return system
    name = getattr(system, "name", None)
    if name in systems.names() and systems.load(name) is system:
        return name
    return None


def _exportable() -> list:
    from dynamo import systems

    return [
        n
        for n in systems.names()
        if n in _BUILDERS or hasattr(importlib.import_module(systems.module_name(n)), "rigid_body_model")
    ]


def rigid_body_model_of(system, params: Mapping[str, Any] | None = None) -> dict:
    """The rigid-body model of ``system`` (a :class:`System` or a registered name): a
    registered system's ``rigid_body_model``, a tree's :func:`tree_model`, a serial arm's
    (float64 whatever the session's default).

    Raises:
      DynamoError: the system is not made of rigid bodies (the message says which are).
    """
    import jax

    with jax.enable_x64(True):
        return _rigid_body_model_of(system, params)


def _rigid_body_model_of(system, params):
    from dynamo import systems
    from dynamo.systems.rigid_tree import RigidTree
    from dynamo.systems.serial_arm import SerialArm

    name = _registered(system)
    if name is not None:
        system = systems.load(name)
        builder = getattr(importlib.import_module(systems.module_name(name)), "rigid_body_model", None)
        builder = builder or _BUILDERS.get(name)
        if builder is None:
            why = _NOT_RIGID.get(name, "it has no rigid-body description")
            raise DynamoError(
                f"system {name!r} cannot be exported to MJCF: {why}; exportable systems: "
                f"{', '.join(_exportable()) or 'none'}, and any robot read from a URDF or MJCF"
            )
        if params is not None:
            params = {k: float(v) for k, v in system.check_params(params).items()}
        return builder(params)
    chain = getattr(system, "chain", None)
    if isinstance(chain, RigidTree):
        return tree_model(system, params)
    if isinstance(chain, SerialArm):
        return _serial_model(system, params)
    raise DynamoError(
        f"system {getattr(system, 'name', system)!r} has no rigid-body structure (a System from a "
        "Lagrangian alone), so it cannot be exported to MJCF; exportable: "
        f"{', '.join(_exportable()) or 'none'}, and any robot read from a URDF or MJCF"
    )


def export_mjcf(system, path: str | None = None, params: Mapping[str, Any] | None = None) -> str:
    """MJCF text of ``system`` (a :class:`System` or a registered name) with ``params``
    (default: its own); also written to ``path`` (atomically) when given. Open it in MuJoCo's
    viewer (``python -m mujoco.viewer --mjcf=PATH``): one motor per joint drives it."""
    text = mjcf_from_model(rigid_body_model_of(system, params))
    if path is not None:
        path = os.fspath(path)
        directory = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(directory):
            raise InputError(f"cannot write {path}: folder {directory} does not exist")
        tmp = f"{path}.tmp-{os.getpid()}"
        with open(tmp, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    return text


def mujoco_model(system, params: Mapping[str, Any] | None = None):
    """A compiled ``mujoco.MjModel`` of ``system`` (float64, from :func:`export_mjcf`)."""
    import mujoco

    return mujoco.MjModel.from_xml_string(export_mjcf(system, params=params))


# ---------------------------------------------------------------------------------------
# trees and serial arms
# ---------------------------------------------------------------------------------------


def _effort_limits(tree) -> dict[str, Any]:
    """Joint name -> effort limit (``e`` or ``(lo, hi)``) written in the file the tree was read from."""
    if tree.source is None:
        return {}
    kind, text = tree.source
    try:
        root = ET.fromstring(text)
    except ET.ParseError:
        return {}
    out: dict[str, Any] = {}

    def numbers(s):
        try:
            return [float(x) for x in (s or "").split()]
        except ValueError:
            return []

    if kind == "urdf":
        for j in root.iter("joint"):
            limit = j.find("limit")
            e = numbers(limit.get("effort")) if limit is not None else []
            if len(e) == 1 and np.isfinite(e[0]) and e[0] > 0:
                out[j.get("name")] = e[0]
        return out
    for j in root.iter("joint"):
        r = numbers(j.get("actuatorfrcrange"))
        if len(r) == 2 and j.get("actuatorfrclimited", "auto") != "false" and r[1] > r[0]:
            out[j.get("name")] = tuple(r)
    for group in root.iter("actuator"):
        for a in group:
            joint = a.get("joint")
            if joint is None or joint in out:
                continue
            gear = (numbers(a.get("gear")) or [1.0])[0]
            force = numbers(a.get("forcerange"))
            ctrl = numbers(a.get("ctrlrange"))
            if len(force) == 2 and a.get("forcelimited", "auto") != "false" and force[1] > force[0]:
                out[joint] = tuple(force)
            elif a.tag == "motor" and len(ctrl) == 2 and a.get("ctrllimited", "auto") != "false" and gear:
                lo, hi = sorted((gear * ctrl[0], gear * ctrl[1]))
                if hi > lo:
                    out[joint] = (lo, hi)
    return out


def _pad(bodies) -> list:
    """Names of the bodies given the minimum mass / inertia MuJoCo needs."""
    padded = []
    for b in bodies:
        m, c, I = b["mass"], np.asarray(b["com"], float), np.asarray(b["inertia"], float)
        central = I - m * (c @ c * np.eye(3) - np.outer(c, c))
        if m > 0 and np.linalg.eigvalsh(central)[0] > _PAD:
            continue
        if m <= 0:
            b["mass"], b["com"] = _PAD, np.zeros(3)
        b["inertia"] = I + _PAD * np.eye(3)  # about the origin and about the COM alike
        padded.append(b["name"])
    return padded


def _merge_massless(bodies) -> list:
    """A massless body with one child at its origin (same axes): one body with both joints."""
    changed = True
    while changed:
        changed = False
        for b in bodies:
            if b["mass"] != 0 or np.any(np.asarray(b["inertia"]) != 0):
                continue
            kids = [c for c in bodies if c["parent"] == b["name"]]
            if len(kids) != 1:
                continue
            c = kids[0]
            if np.any(np.asarray(c["pos"]) != 0) or not np.array_equal(np.asarray(c["rot"]), np.eye(3)):
                continue
            c["joints"] = b["joints"] + c["joints"]
            c["parent"], c["pos"], c["rot"] = b["parent"], b["pos"], b["rot"]
            bodies.remove(b)
            changed = True
            break
    return bodies


def tree_model(system, params: Mapping[str, Any] | None = None) -> dict:
    """The rigid-body model (:mod:`dynamo._core.mjcf` format) of a System whose ``chain`` is
    a :class:`~dynamo.systems.rigid_tree.RigidTree`, with ``params`` (default: its own)."""
    from dynamo.systems.rigid_tree import RigidTree

    tree = system.chain
    if not isinstance(tree, RigidTree):
        raise InputError(f"system {system.name!r} is not a rigid tree")
    p = {k: float(np.asarray(v)) for k, v in system.check_params(params).items()}
    efforts = _effort_limits(tree)
    bodies = []
    for i, b in enumerate(tree.body_names):
        m = p[f"{b}/m"]
        h = np.array([p[f"{b}/m{a}"] for a in "xyz"])
        xx, yy, zz, xy, xz, yz = (p[f"{b}/{k}"] for k in ("Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz"))
        j = tree.joint_names[i]
        lo, hi = (float(x) for x in tree.ranges[i])
        joint = {
            "name": j,
            "type": "hinge" if tree.joint_types[i] == "revolute" else "slide",
            "axis": np.asarray(tree.axis[i], float),
            "pos": np.asarray(tree.jpos[i], float),
            "range": (lo, hi) if np.isfinite(lo) and np.isfinite(hi) else None,
            "armature": p[f"{j}/armature"],
            "damping": p[f"{j}/damping"],
            "frictionloss": p[f"{j}/friction"],
            "effort": efforts.get(j),
        }
        bodies.append(
            {
                "name": b,
                "parent": tree.body_names[tree.parent[i]] if tree.parent[i] >= 0 else None,
                "pos": np.asarray(tree.pos[i], float),
                "rot": np.asarray(tree.rot[i], float),
                "joints": [joint],
                "mass": m,
                "com": h / m if m > 0 else np.zeros(3),
                "inertia": np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]),
            }
        )
    bodies = _merge_massless(bodies)
    padded = _pad(bodies)
    origin = tree.source[0] if tree.source else "a rigid tree"
    notes = [f"{tree.name}: exported by dynamo from {origin} (contact off; one motor per joint, gear 1)"]
    if any(p[f"{j}/friction"] for j in tree.joint_names):
        notes.append(f"friction loss: a constraint in MuJoCo, smooth in dynamo (tanh(qd / {tree.friction_velocity!r}))")
    if padded:
        notes.append(f"mass / principal inertias of {', '.join(padded)} raised to {_PAD!r} (MuJoCo needs them > 0)")
    return {"name": tree.name, "gravity": np.array([p["gx"], p["gy"], p["gz"]]), "bodies": bodies, "notes": notes}


def _serial_model(system, params=None) -> dict:
    from dynamo.systems import serial_arm

    arm = system.chain
    p = system.check_params(params)
    mass, com, inertia_c, gravity = (np.asarray(x, float) for x in serial_arm.inertial_arrays(arm.n_dof, p, np.float64))
    bodies = []
    for i in range(arm.n_dof):
        c = com[i]
        bodies.append(
            {
                "name": f"link{i + 1}",
                "parent": None if i == 0 else f"link{i}",
                "pos": arm.pos[i],
                "rot": arm.rot[i],
                "mass": float(mass[i]),
                "com": c,
                "inertia": inertia_c[i] + mass[i] * (c @ c * np.eye(3) - np.outer(c, c)),
                "joint": {
                    "name": system.q_names[i],
                    "type": "hinge",
                    "axis": arm.axis[i],
                    "pos": arm.jpos[i],
                    "range": None,
                },
            }
        )
    return {"name": arm.name, "gravity": gravity, "bodies": bodies}


def phantom_model(params: Mapping[str, Any] | None = None) -> dict:
    """The PHANToM 1.5 (:mod:`dynamo.systems.phantom`) as rigid bodies: a closed linkage.

    The base turns about y (θ1); BE (θ2) and DF (θ3) turn about −x through the origin; A hangs
    at BE's end (0, 0, l1) on a hinge about −x, C at DF's end (0, −l3, 0). A keeps DF's
    orientation and C BE's (the parallelogram), which two equality constraints say:
    ``φ_A = θ3 − θ2`` and ``φ_C = θ2 − θ3`` (the joints ``phi_a``, ``phi_c``, unactuated).
    The published x-inertias of BE and DF hold the reflected rotor inertia (footnotes of
    eqs 60, 70; without it they break the triangle inequality): the part beyond 98 % of the
    largest rigid value is written as the armature of θ2 and θ3, which is the same term of the
    Lagrangian (BE's x-rate is −θ̇2, DF's −θ̇3). The base's mass and x/z inertias never enter
    the dynamics (it turns about its y axis through its centre of mass): they are set to
    make it a valid MuJoCo body (mass 1e-3 kg, I_xx = I_zz = I_yy).
    """
    from dynamo.systems import phantom

    p = {k: float(v) for k, v in (phantom.PARAMS if params is None else params).items()}
    minus_x = np.array([-1.0, 0.0, 0.0])

    def about_origin(m, com, central):
        c = np.asarray(com, float)
        return np.diag(central) + m * (c @ c * np.eye(3) - np.outer(c, c))

    def rigid_and_rotor(m, com, xx, yy, zz):
        """Inertia about the origin with its x part split into a realizable rigid part and armature."""
        c = np.asarray(com, float)
        shift = m * (c @ c * np.eye(3) - np.outer(c, c))
        central = np.diag([xx, yy, zz]) - shift
        cx = min(central[0, 0], 0.98 * (central[1, 1] + central[2, 2]))
        return np.diag([cx, central[1, 1], central[2, 2]]) + shift, xx - (cx + shift[0, 0])

    com_be, com_df = np.array([0.0, 0.0, p["l5"]]), np.array([0.0, p["l6"], 0.0])
    I_be, rotor_2 = rigid_and_rotor(p["mbe"], com_be, p["Ibexx"], p["Ibeyy"], p["Ibezz"])
    I_df, rotor_3 = rigid_and_rotor(p["mdf"], com_df, p["Idfxx"], p["Idfyy"], p["Idfzz"])
    com_a, com_c = np.array([0.0, -p["l2"] / 2, 0.0]), np.array([0.0, 0.0, p["l1"] / 2])
    eye, zero = np.eye(3), np.zeros(3)

    def joint(name, axis, armature=0.0, actuated=True):
        return {"name": name, "type": "hinge", "axis": axis, "range": None, "armature": armature, "actuated": actuated}

    bodies = [
        {
            "name": "base",
            "parent": None,
            "pos": zero,
            "rot": eye,
            "joint": joint("theta1", np.array([0.0, 1.0, 0.0])),
            "mass": 1e-3,
            "com": zero,
            "inertia": p["Ibaseyy"] * eye,
        },
        {
            "name": "BE",
            "parent": "base",
            "pos": zero,
            "rot": eye,
            "joint": joint("theta2", minus_x, rotor_2),
            "mass": p["mbe"],
            "com": com_be,
            "inertia": I_be,
        },
        {
            "name": "A",
            "parent": "BE",
            "pos": np.array([0.0, 0.0, p["l1"]]),
            "rot": eye,
            "joint": joint("phi_a", minus_x, actuated=False),
            "mass": p["ma"],
            "com": com_a,
            "inertia": about_origin(p["ma"], com_a, [p["Iaxx"], p["Iayy"], p["Iazz"]]),
        },
        {
            "name": "DF",
            "parent": "base",
            "pos": zero,
            "rot": eye,
            "joint": joint("theta3", minus_x, rotor_3),
            "mass": p["mdf"],
            "com": com_df,
            "inertia": I_df,
        },
        {
            "name": "C",
            "parent": "DF",
            "pos": np.array([0.0, -p["l3"], 0.0]),
            "rot": eye,
            "joint": joint("phi_c", minus_x, actuated=False),
            "mass": p["mc"],
            "com": com_c,
            "inertia": about_origin(p["mc"], com_c, [p["Icxx"], p["Icyy"], p["Iczz"]]),
        },
    ]
    return {
        "name": "phantom",
        "gravity": np.array([0.0, -p["g"], 0.0]),
        "bodies": bodies,
        "equalities": [
            {"name": "loop_a", "joints": {"phi_a": 1.0, "theta2": 1.0, "theta3": -1.0}},
            {"name": "loop_c", "joints": {"phi_c": 1.0, "theta2": -1.0, "theta3": 1.0}},
        ],
        "notes": [
            (
                "PHANToM 1.5 (Cavusoglu & Feygin 2001), exported by dynamo: a closed linkage, phi_a = theta3 "
                "- theta2 and phi_c = theta2 - theta3 held by tendon equalities; the reflected rotor inertia in "
                "the published BE/DF x-inertias is the armature of theta2/theta3"
            )
        ],
    }


#: registered systems whose rigid-body description lives here (name -> builder(params))
_BUILDERS = {"phantom": phantom_model}


# ---------------------------------------------------------------------------------------
# reading an export back
# ---------------------------------------------------------------------------------------


def coordinate_map(model, q_names) -> np.ndarray:
    """``E (nv, n)`` with ``qvel = E q̇`` for the MuJoCo ``model`` of an export: the joints
    named ``q_names`` are the coordinates, the others follow from the model's tendon
    equalities ``Σ coef_j q_j = 0`` (a closed chain)."""
    import mujoco

    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in q_names]
    missing = [j for j, i in zip(q_names, ids) if i < 0]
    if missing:
        raise InputError(f"the MJCF has no joint named {', '.join(missing)}")
    free = [int(model.jnt_dofadr[i]) for i in ids]
    rows = []
    for e in range(model.neq):
        if model.eq_type[e] != mujoco.mjtEq.mjEQ_TENDON or model.eq_obj2id[e] >= 0:
            raise InputError("the MJCF has an equality constraint other than a single fixed tendon held at 0")
        t = int(model.eq_obj1id[e])
        row = np.zeros(model.nv)
        for w in range(int(model.tendon_adr[t]), int(model.tendon_adr[t] + model.tendon_num[t])):
            if model.wrap_type[w] != mujoco.mjtWrap.mjWRAP_JOINT:
                raise InputError("the MJCF's equality tendons must be fixed (joint) tendons")
            row[int(model.jnt_dofadr[model.wrap_objid[w]])] += model.wrap_prm[w]
        rows.append(row)
    dependent = [d for d in range(model.nv) if d not in free]
    E = np.zeros((model.nv, len(free)))
    E[free, range(len(free))] = 1.0
    if dependent:
        A = np.array(rows).reshape(-1, model.nv)
        if A.shape[0] != len(dependent):
            raise InputError(
                f"the MJCF has {len(dependent)} joints beyond the system's, and {A.shape[0]} "
                "equality constraints to fix them"
            )
        E[dependent] = -np.linalg.solve(A[:, dependent], A[:, free])
    return E


def check_export(
    system, path: str, params: Mapping[str, Any] | None = None, n_states: int = 100, seed: int = 0
) -> dict[str, float]:
    """Read the MJCF at ``path`` with MuJoCo and compare its M and bias (projected on the
    system's coordinates by :func:`coordinate_map`) with ``system``'s at random states in
    the joint limits (|q̇| ≤ 1); ``{"M": err, "bias": err}``, max relative errors as in
    :mod:`dynamo._verify_file`."""
    import jax
    import mujoco

    from dynamo import systems

    jax.config.update("jax_enable_x64", True)
    name = _registered(system)
    system = systems.load(name) if name is not None else system
    model = mujoco.MjModel.from_xml_path(os.fspath(path))
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    E = coordinate_map(model, system.q_names)
    kq, kv = jax.random.split(jax.random.PRNGKey(seed))
    if system.sample_q is None:
        q = np.asarray(jax.random.uniform(kq, (n_states, system.n_dof), jax.numpy.float64, -1.0, 1.0))
    else:
        q = np.asarray(system.sample_q(kq, (n_states,)), float)
    qd = np.asarray(jax.random.uniform(kv, q.shape, jax.numpy.float64, -1.0, 1.0))
    from dynamo.systems.rigid_tree import RigidTree

    # a tree: the rigid-body algorithms (what verify compiled); else the Lagrangian's autodiff
    form = "auto" if isinstance(system.chain, RigidTree) else "engine"
    M = np.asarray(system.mass_matrix(q, params=params, form=form))
    bias = np.asarray(system.bias(q, qd, params, form=form))
    data = mujoco.MjData(model)
    full = np.zeros((model.nv, model.nv))
    M_mj, b_mj = np.zeros_like(M), np.zeros_like(bias)
    qadr = np.array([model.jnt_qposadr[model.dof_jntid[d]] for d in range(model.nv)])
    for k in range(n_states):
        data.qpos[:] = model.qpos0
        data.qpos[qadr] += E @ q[k]
        data.qvel[:] = E @ qd[k]
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        M_mj[k], b_mj[k] = E.T @ full @ E, E.T @ data.qfrc_bias
    rel = lambda a, b: float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))
    return {"M": rel(M, M_mj), "bias": rel(bias, b_mj)}
