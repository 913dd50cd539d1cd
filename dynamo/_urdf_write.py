"""A URDF-loaded robot written back with other (e.g. identified) parameters: :func:`write_urdf`.

The original text (``system.chain.source == ("urdf", text)``) is rewritten, everything else
kept as it was (meshes, visuals, limits, names):

* the ``<inertial>`` of each MOVING link becomes the whole body the dynamics sees (the link
  and every link fused into it by fixed joints): mass, centre of mass ``h / m`` as the
  origin's ``xyz`` (``rpy`` 0, link axes) and the inertia about the centre of mass; the
  fused links' ``<inertial>`` elements are removed (they are massless in the file written;
  their frames stay). Links fixed to the base keep theirs (they never move).
* each moving joint's ``<dynamics damping friction>`` carries the joint's damping and
  friction loss. URDF has no armature: it is written as a comment beside the joint (and is
  in the MJCF export, :func:`dynamo.export_mjcf`).

Read back by :func:`dynamo.systems.from_urdf`, Pinocchio or MuJoCo, the file gives the same
M and bias as the System with those parameters (armature aside).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from typing import Mapping, Optional

import numpy as np

from dynamo.errors import InputError

__all__ = ["write_urdf", "urdf_text"]


def _fmt(x: float) -> str:
    return repr(float(x))


def urdf_text(system, params: Optional[Mapping[str, float]] = None) -> str:
    """The URDF text of ``system`` (read from a URDF) with ``params`` (default: its own)."""
    from dynamo.systems.rigid_tree import RigidTree

    tree = system.chain
    source = getattr(tree, "source", None)
    if not isinstance(tree, RigidTree) or source is None or source[0] != "urdf":
        raise InputError(f"system {system.name!r} was not read from a URDF file; write it as MJCF (dynamo.export_mjcf)")
    p = dict(system.params)
    if params is not None:
        p.update({k: float(v) for k, v in params.items()})
    root = ET.fromstring(source[1])
    links = {el.get("name"): el for el in root.findall("link")}
    joints = {el.get("name"): el for el in root.findall("joint")}
    moving = set(tree.body_names)
    for ln, (b, _, _) in tree.frames_fixed.items():
        if b >= 0 and ln not in moving and ln in links:
            el = links[ln].find("inertial")
            if el is not None:
                links[ln].remove(el)
    for b in tree.body_names:
        m = p[f"{b}/m"]
        h = np.array([p[f"{b}/m{a}"] for a in "xyz"])
        xx, yy, zz, xy, xz, yz = (p[f"{b}/{k}"] for k in ("Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz"))
        I_o = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        c = h / m if m > 0 else np.zeros(3)
        I_c = I_o - m * (c @ c * np.eye(3) - np.outer(c, c))
        link = links[b]
        old = link.find("inertial")
        position = list(link).index(old) if old is not None else 0
        if old is not None:
            link.remove(old)
        inertial = ET.Element("inertial")
        ET.SubElement(inertial, "origin", xyz=" ".join(_fmt(v) for v in c), rpy="0 0 0")
        ET.SubElement(inertial, "mass", value=_fmt(m))
        ET.SubElement(
            inertial,
            "inertia",
            ixx=_fmt(I_c[0, 0]),
            ixy=_fmt(I_c[0, 1]),
            ixz=_fmt(I_c[0, 2]),
            iyy=_fmt(I_c[1, 1]),
            iyz=_fmt(I_c[1, 2]),
            izz=_fmt(I_c[2, 2]),
        )
        inertial.tail = "\n    "
        link.insert(position, inertial)
    for j in tree.joint_names:
        el = joints[j]
        dyn = el.find("dynamics")
        if dyn is None:
            dyn = ET.SubElement(el, "dynamics")
        dyn.set("damping", _fmt(p[f"{j}/damping"]))
        dyn.set("friction", _fmt(p[f"{j}/friction"]))
        arm = p[f"{j}/armature"]
        if arm:
            el.append(
                ET.Comment(
                    f" dynamo: armature {arm!r} (reflected rotor inertia; URDF has no element for "
                    "it: see the MJCF export) "
                )
            )
    head = (
        '<?xml version="1.0"?>\n<!-- written by dynamo with identified parameters: each moving link\'s '
        "inertial is its whole body (fused links' inertials moved into it) -->\n"
    )
    return head + ET.tostring(root, encoding="unicode") + "\n"


def write_urdf(system, path: str, params: Optional[Mapping[str, float]] = None) -> str:
    """Write :func:`urdf_text` to ``path`` (atomically: a temporary file renamed)."""
    text = urdf_text(system, params)
    folder = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(folder, f".{os.path.basename(path)}.incomplete")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, path)
    return path
