"""MJCF text of a rigid serial model, for MuJoCo (and anything that reads MJCF): the writer
behind :mod:`dynamo._mjcf` and :func:`dynamo.systems.serial_arm.generate`.

A rigid system's module provides ``rigid_body_model(params=None) -> dict`` (plain numpy
data, SI units)::

    {"name": str,
     "gravity": (3,) m/s², the gravitational acceleration in the world frame,
     "bodies": [ {                     # in joint order; a parent precedes its children
         "name": str,
         "parent": str | None,         # None: the world
         "pos": (3,) m, "rot": (3, 3)  # body frame in the parent frame at q = 0
         "joint": {"name": str, "type": "hinge" | "slide",
                   "axis": (3,) unit vector in the body frame (through its origin),
                   "range": (lo, hi) | None},   # rad or m
         # or "joints": [joint, ...]: several joints of one body, applied in order (MuJoCo's)
         "mass": kg,
         "com": (3,) m, centre of mass in the body frame,
         "inertia": (3, 3) kg m², inertia TENSOR about the body-frame ORIGIN, body axes},
     ...]}

so that the body's frame at joint value q_i is ``parent · (pos, rot) · motion(axis, q_i)``
and q = 0 is MuJoCo's reference configuration (qpos0 = 0).

Optional keys (absent: as before this list): a joint's ``"pos"`` (3,) m, a point of a hinge
axis in the body frame (default the origin), ``"armature"``, ``"damping"``,
``"frictionloss"`` (SI, default 0), ``"effort"`` (the actuator's limit: ``e`` for ±e,
``(lo, hi)``, or None: unlimited) and ``"actuated"`` (default True: a ``<motor>`` with gear 1
drives the joint, its ``ctrl`` the joint force/torque); the model's ``"actuators"`` (default
True: write the motors), ``"equalities"`` (a list of ``{"name": str, "joints": {joint: coef}}``,
each the linear constraint ``Σ coef_j q_j = 0`` of a closed chain, written as a fixed
``<tendon>`` held at length 0 by an ``<equality><tendon>``, time constant 4 ms) and ``"notes"`` (strings, written
as comments).

MuJoCo's ``fullinertia`` is the inertia about the centre of mass (``<inertial pos=...>``),
in body axes, so the writer moves the tensor to the COM with the parallel-axis theorem,
``I_c = I_o − m(‖c‖² 1 − c cᵀ)``, and checks that the body is physical (I_c positive
definite and obeying the triangle inequality) before writing. MuJoCo then stores the
principal inertias with a rotation, which is why the full tensor (not its diagonal) is
written. The model has contact disabled, armature, damping and friction loss as given (default
none), joint ranges as given, and visual-only geoms (no mass, no collisions). Numbers are written with 17
significant digits (float64 round trip).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Any, Mapping

import numpy as np

from dynamo.errors import InputError

__all__ = ["mjcf_from_model"]

_VISUAL_RADIUS = 0.02  # m, capsule radius of the visual geoms


def _num(x) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(x))


def _central_inertia(body: Mapping[str, Any]) -> np.ndarray:
    m = float(body["mass"])
    c = np.asarray(body["com"], float)
    return np.asarray(body["inertia"], float) - m * (c @ c * np.eye(3) - np.outer(c, c))


def _joints(body: Mapping[str, Any]) -> list:
    return list(body["joints"]) if "joints" in body else [body["joint"]]


def _check_model(model: Mapping[str, Any]) -> None:
    for key in ("name", "gravity", "bodies"):
        if key not in model:
            raise InputError(f"rigid-body model misses key {key!r}")
    seen = set()
    joints = set()
    for b in model["bodies"]:
        for key in ("name", "parent", "pos", "rot", "mass", "com", "inertia"):
            if key not in b:
                raise InputError(f"body {b.get('name', '?')!r} misses key {key!r}")
        if "joint" not in b and "joints" not in b:
            raise InputError(f"body {b.get('name', '?')!r} misses key 'joint'")
        name = b["name"]
        if b["parent"] is not None and b["parent"] not in seen:
            raise InputError(f"body {name!r}: parent {b['parent']!r} must come before it")
        seen.add(name)
        for j in _joints(b):
            if j["type"] not in ("hinge", "slide"):
                raise InputError(f"body {name!r}: joint type must be 'hinge' or 'slide', got {j['type']!r}")
            joints.add(j["name"])
        rot = np.asarray(b["rot"], float)
        if rot.shape != (3, 3) or not np.allclose(rot.T @ rot, np.eye(3), atol=1e-12) or np.linalg.det(rot) < 0:
            raise InputError(f"body {name!r}: 'rot' must be a (3, 3) rotation matrix")
        if not float(b["mass"]) > 0:
            raise InputError(f"body {name!r}: mass must be positive, got {b['mass']!r}")
        eig = np.linalg.eigvalsh(_central_inertia(b))
        if eig[0] <= 0 or eig[0] + eig[1] < eig[2] * (1 - 1e-12):
            raise InputError(
                f"body {name!r} is not physical: its inertia about the COM has eigenvalues "
                f"{', '.join(f'{e:.6g}' for e in eig)} kg m^2 (need > 0 and a + b >= c)"
            )
    for eq in model.get("equalities", ()):
        unknown = sorted(set(eq["joints"]) - joints)
        if unknown:
            raise InputError(f"equality {eq['name']!r} names unknown joint(s) {', '.join(unknown)}")


def _effort(effort):
    if effort is None:
        return None
    lo, hi = (-abs(float(effort)), abs(float(effort))) if np.ndim(effort) == 0 else (float(effort[0]), float(effort[1]))
    return (lo, hi) if np.isfinite(lo) and np.isfinite(hi) and hi > lo else None


def mjcf_from_model(model: Mapping[str, Any]) -> str:
    """MJCF text (a MuJoCo ``<mujoco>`` document) of a rigid-body model (format above)."""
    import mujoco  # only for the rotation -> quaternion conversion

    _check_model(model)
    root = ET.Element("mujoco", model=str(model["name"]))
    for note in model.get("notes", ()):
        root.append(ET.Comment(" " + str(note).replace("--", "- -") + " "))
    ET.SubElement(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="true")
    option = ET.SubElement(root, "option", gravity=_num(model["gravity"]), timestep="0.001", integrator="RK4")
    ET.SubElement(option, "flag", contact="disable")
    ET.SubElement(ET.SubElement(root, "default"), "geom", contype="0", conaffinity="0", group="1", rgba="0.8 0.6 0.2 1")
    world = ET.SubElement(root, "worldbody")
    elements = {None: world}
    children = {b["name"]: [c for c in model["bodies"] if c["parent"] == b["name"]] for b in model["bodies"]}
    for b in model["bodies"]:
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.asarray(b["rot"], float).ravel())
        el = ET.SubElement(elements[b["parent"]], "body", name=b["name"], pos=_num(b["pos"]), quat=_num(quat))
        elements[b["name"]] = el
        I = _central_inertia(b)
        ET.SubElement(
            el,
            "inertial",
            pos=_num(b["com"]),
            mass=repr(float(b["mass"])),
            fullinertia=_num([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]),
        )
        for j in _joints(b):
            attrs = {
                "name": j["name"],
                "type": j["type"],
                "axis": _num(j["axis"]),
                "pos": _num(j.get("pos", np.zeros(3))),
            }
            for key in ("armature", "damping", "frictionloss"):
                attrs[key] = repr(float(j.get(key, 0.0)))
            if j.get("range") is not None:
                attrs["range"] = _num(j["range"])
            ET.SubElement(el, "joint", **attrs)
        # Visual only: a capsule from the frame origin to each child's origin, a sphere at the COM.
        for c in children[b["name"]]:
            if np.linalg.norm(c["pos"]) > 1e-9:
                ET.SubElement(
                    el,
                    "geom",
                    type="capsule",
                    size=repr(_VISUAL_RADIUS),
                    fromto=_num(np.concatenate([np.zeros(3), np.asarray(c["pos"], float)])),
                )
        ET.SubElement(
            el, "geom", type="sphere", size=repr(1.5 * _VISUAL_RADIUS), pos=_num(b["com"]), rgba="0.2 0.4 0.8 1"
        )
    if model.get("equalities"):
        tendon, equality = ET.SubElement(root, "tendon"), ET.SubElement(root, "equality")
        for eq in model["equalities"]:
            fixed = ET.SubElement(tendon, "fixed", name=eq["name"])
            for joint, coef in eq["joints"].items():
                ET.SubElement(fixed, "joint", joint=joint, coef=repr(float(coef)))
            # stiff (time constant 4 ms, critically damped): the loop stays closed to ~1e-4
            ET.SubElement(equality, "tendon", name=eq["name"], tendon1=eq["name"], solref="0.004 1")
    if model.get("actuators", True):
        motors = [j for b in model["bodies"] for j in _joints(b) if j.get("actuated", True)]
        if motors:
            actuator = ET.SubElement(root, "actuator")
            for j in motors:
                attrs = {"name": j["name"], "joint": j["name"], "gear": "1"}
                limits = _effort(j.get("effort"))
                if limits is not None:
                    attrs["ctrlrange"] = _num(limits)
                ET.SubElement(actuator, "motor", **attrs)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"
