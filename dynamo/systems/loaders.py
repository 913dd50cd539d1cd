"""Any rigid robot from its URDF or MJCF file: :func:`from_urdf`, :func:`from_mjcf`,
:func:`from_mujoco` return an ordinary :class:`~dynamo.systems.System` (its ``chain`` is the
:class:`~dynamo.systems.rigid_tree.RigidTree`).

* URDF is parsed here (``xml.etree``): the numbers are the file's, exactly, in float64.
  Meshes are never read (dynamics needs joints and inertials only), so missing mesh files
  are no error. MJCF is compiled by MuJoCo (defaults, ``<include>``, the compiler's
  ``angle``, inertias from geoms…) and read from the compiled ``MjModel``'s float64 arrays;
  where only mesh files are missing, the meshes are dropped (a body that took its inertia
  from a mesh is then an error naming it).
* Structure: any kinematic tree; revolute, continuous (a revolute joint without limits)
  and prismatic joints with axes in any direction; fixed joints and bodies without a joint
  are fused into their parent (their frames stay available to kinematics). A floating,
  planar, free or ball joint is refused with a one-line error naming it: the System's
  coordinates are the 1-DOF joints' values.
* URDF ``<mimic>``: independent coordinates by default (as Pinocchio reads them);
  ``mimic="couple"`` makes the follower's value ``multiplier · q_leader + offset`` (the
  System then has the leaders' coordinates only and runs the Lagrangian forms).
* Passive joint terms: URDF ``<dynamics damping friction>``, MJCF ``armature``, ``damping``
  and ``frictionloss``, as described in :mod:`dynamo.systems.rigid_tree` (armature in the
  Lagrangian; damping and a smooth friction loss as the passive force).
* Gravity: (0, 0, −9.81) m/s² in the base frame for URDF, MJCF's ``<option gravity>``;
  ``gravity=`` overrides either.
"""

from __future__ import annotations

import dataclasses
import os
import xml.etree.ElementTree as ET
from typing import Dict, List, Optional, Sequence, Tuple

import jax.numpy as jnp
import numpy as np

from dynamo.errors import InputError
from dynamo.systems._system import System
from dynamo.systems.rigid_tree import FRICTION_VELOCITY, INERTIAL_KEYS, RigidTree, TENSOR_INDEX, build_system

__all__ = ["from_urdf", "from_mjcf", "from_mujoco", "strip_meshes", "GRAVITY"]

#: default gravity in the base frame, m/s² (Pinocchio's and MuJoCo's)
GRAVITY = (0.0, 0.0, -9.81)
_INERTIA_TOL = 1e-9  # relative, for the positive-definiteness and triangle checks


@dataclasses.dataclass
class _Joint:
    name: str
    type: str  # "revolute", "prismatic", "fixed"
    R: np.ndarray  # child frame in the parent link frame at q = 0
    p: np.ndarray
    axis: np.ndarray  # child axes
    jpos: np.ndarray
    lower: float = -np.inf
    upper: float = np.inf
    armature: float = 0.0
    damping: float = 0.0
    friction: float = 0.0
    mimic: Optional[Tuple[str, float, float]] = None  # (leader joint, multiplier, offset)


@dataclasses.dataclass
class _Link:
    name: str
    mass: float = 0.0
    com: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    inertia: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((3, 3)))  # about the com
    parent: Optional[str] = None
    joint: Optional[_Joint] = None


# ---------------------------------------------------------------------------------------
# rotations
# ---------------------------------------------------------------------------------------


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: ``Rz(y) Ry(p) Rx(r)``."""
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _axis_angle(axis, angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the unit ``axis`` (Rodrigues)."""
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _quat(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


# ---------------------------------------------------------------------------------------
# URDF
# ---------------------------------------------------------------------------------------


def _floats(el, attr: str, default: str, n: int, where: str) -> np.ndarray:
    text = el.get(attr, default) if el is not None else default
    try:
        v = np.array([float(x) for x in text.split()], float)
    except ValueError:
        raise InputError(f"{where}: {attr}={text!r} is not {n} numbers") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise InputError(f"{where}: {attr}={text!r} must be {n} finite numbers")
    return v


def _number(el, attr: str, default: float, where: str) -> float:
    if el is None or el.get(attr) is None:
        return default
    try:
        v = float(el.get(attr))
    except ValueError:
        raise InputError(f"{where}: {attr}={el.get(attr)!r} is not a number") from None
    if not np.isfinite(v):
        raise InputError(f"{where}: {attr}={el.get(attr)!r} must be finite")
    return v


def _origin(el, where: str):
    o = el.find("origin") if el is not None else None
    return _rpy(*_floats(o, "rpy", "0 0 0", 3, where)), _floats(o, "xyz", "0 0 0", 3, where)


def _parse_urdf(text: str, where: str):
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        raise InputError(f"{where} is not valid XML: {err}") from None
    if root.tag != "robot":
        raise InputError(f"{where}: the root element is <{root.tag}>, expected <robot> (a URDF)")
    links: Dict[str, _Link] = {}
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            raise InputError(f"{where}: a <link> has no name")
        if name in links:
            raise InputError(f"{where}: link {name!r} is defined twice")
        link = _Link(name)
        inertial = el.find("inertial")
        if inertial is not None:
            lw = f"{where}: link {name!r}"
            R, p = _origin(inertial, lw)
            link.mass = _number(inertial.find("mass"), "value", 0.0, lw + " <mass>")
            ie = inertial.find("inertia")
            get = lambda k: _number(ie, k, 0.0, lw + " <inertia>")  # noqa: E731
            I = np.array(
                [
                    [get("ixx"), get("ixy"), get("ixz")],
                    [get("ixy"), get("iyy"), get("iyz")],  # noqa: E741
                    [get("ixz"), get("iyz"), get("izz")],
                ]
            )
            link.com, link.inertia = p, R @ I @ R.T
        links[name] = link
    if not links:
        raise InputError(f"{where}: the URDF has no <link>")
    for el in root.findall("joint"):
        name, jtype = el.get("name"), el.get("type")
        jw = f"{where}: joint {name!r}"
        if not name:
            raise InputError(f"{where}: a <joint> has no name")
        parent = el.find("parent").get("link") if el.find("parent") is not None else None
        child = el.find("child").get("link") if el.find("child") is not None else None
        for role, ln in (("parent", parent), ("child", child)):
            if ln not in links:
                raise InputError(f"{jw}: its {role} link {ln!r} is not a <link> of the file")
        if jtype in ("floating", "planar"):
            raise InputError(
                f"{jw} is {jtype}; only revolute, continuous, prismatic and fixed joints are supported "
                "(a fixed base: replace the floating joint by a fixed one, or remove it)"
            )
        if jtype not in ("revolute", "continuous", "prismatic", "fixed"):
            raise InputError(f"{jw} has type {jtype!r}; expected revolute, continuous, prismatic or fixed")
        if links[child].parent is not None:
            raise InputError(
                f"{where}: link {child!r} has two parent joints ({links[child].joint.name!r} and "
                f"{name!r}); the file is not a tree"
            )
        R, p = _origin(el, jw)
        axis = _floats(el.find("axis"), "xyz", "1 0 0", 3, jw + " <axis>")
        if jtype != "fixed":
            norm = np.linalg.norm(axis)
            if norm < 1e-12:
                raise InputError(f"{jw}: its axis is zero")
            axis = axis / norm
        limit, dyn, mimic = el.find("limit"), el.find("dynamics"), el.find("mimic")
        j = _Joint(name, "revolute" if jtype == "continuous" else jtype, R, p, axis, np.zeros(3))
        if jtype in ("revolute", "prismatic") and limit is not None:
            j.lower, j.upper = _number(limit, "lower", -np.inf, jw), _number(limit, "upper", np.inf, jw)
        j.damping = _number(dyn, "damping", 0.0, jw + " <dynamics>")
        j.friction = _number(dyn, "friction", 0.0, jw + " <dynamics>")
        if mimic is not None:
            j.mimic = (
                mimic.get("joint"),
                _number(mimic, "multiplier", 1.0, jw + " <mimic>"),
                _number(mimic, "offset", 0.0, jw + " <mimic>"),
            )
        links[child].parent, links[child].joint = parent, j
    return root.get("name") or "robot", links


# ---------------------------------------------------------------------------------------
# the tree: fuse fixed joints, number the moving bodies, check the physics
# ---------------------------------------------------------------------------------------


def _check_body(link_name: str, fused, mass: float, com: np.ndarray, inertia_c: np.ndarray, where: str) -> None:
    """A moving body (its link and the links fused into it), as the dynamics sees it: the
    central inertia positive semi-definite, its principal moments satisfying the triangle
    inequalities, no inertia without mass (tolerance: 1e-9 of the largest moment, at least
    1e-12 kg m², for rounding in the file)."""
    I = 0.5 * (inertia_c + inertia_c.T)  # noqa: E741
    w = np.linalg.eigvalsh(I)
    tol = max(_INERTIA_TOL * w.max(initial=0.0), 1e-12)
    what = f"link {link_name!r}" + (f" (with {', '.join(repr(x) for x in fused[:4])} fused into it)" if fused else "")
    if w.min() < -tol or 2 * w.max() > w.sum() + tol:
        raise InputError(
            f"{where}: {what} has a non-physical inertia (principal moments "
            f"{', '.join(f'{x:.4g}' for x in w)} kg m² about its centre of mass: they must be >= 0 and "
            "satisfy the triangle inequalities I1 <= I2 + I3; check_inertia=False loads it as written)"
        )
    if mass == 0 and w.max() > tol:
        raise InputError(f"{where}: {what} has no mass but a non-zero inertia; check_inertia=False loads it as written")


def _build_tree(
    name: str,
    links: Dict[str, _Link],
    where: str,
    gravity,
    mimic: str,
    source: Optional[Tuple[str, str]],
    friction_velocity: float,
    check_inertia: bool = True,
) -> System:
    roots = [ln for ln, link in links.items() if link.parent is None]
    if len(roots) != 1:
        raise InputError(
            f"{where}: expected one root link, found {len(roots)} ({', '.join(roots[:6])}); the file is not one tree"
        )
    for link in links.values():
        if link.mass < 0:
            raise InputError(f"{where}: link {link.name!r} has negative mass {link.mass:g} kg")
        if not np.allclose(link.inertia, link.inertia.T, atol=1e-12 * max(1.0, np.abs(link.inertia).max())):
            raise InputError(f"{where}: link {link.name!r} has a non-symmetric inertia tensor")
    children: Dict[str, List[str]] = {ln: [] for ln in links}
    for ln, link in links.items():  # the file's order
        if link.parent is not None:
            children[link.parent].append(ln)
    body_of: Dict[str, Tuple[int, np.ndarray, np.ndarray]] = {roots[0]: (-1, np.eye(3), np.zeros(3))}
    bodies: List[dict] = []
    order = [roots[0]]
    seen = {roots[0]}
    k = 0
    while k < len(order):  # breadth first: parents before children (parent index < index)
        ln = order[k]
        k += 1
        b, Rb, pb = body_of[ln]
        for c in children[ln]:
            if c in seen:
                raise InputError(f"{where}: link {c!r} is reached twice; the file is not a tree")
            seen.add(c)
            j = links[c].joint
            R, p = Rb @ j.R, Rb @ j.p + pb  # the child frame in body b's frame
            if j.type == "fixed":
                body_of[c] = (b, R, p)
            else:
                bodies.append({"link": c, "joint": j, "parent": b, "rot": R, "pos": p})
                body_of[c] = (len(bodies) - 1, np.eye(3), np.zeros(3))
            order.append(c)
    unreached = [ln for ln in links if ln not in seen]
    if unreached:
        raise InputError(
            f"{where}: link(s) {', '.join(unreached[:6])} are not connected to the root "
            f"{roots[0]!r} (a cycle?); the file is not a tree"
        )
    if not bodies:
        raise InputError(f"{where}: the robot has no revolute, continuous or prismatic joint")
    n = len(bodies)
    # fuse: every link's inertia in the frame of the moving body it is welded to
    m_b, h_b, I_b = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3, 3))
    frames_fixed = {}
    for ln, (b, R, p) in body_of.items():
        frames_fixed[ln] = (b, R, p)
        link = links[ln]
        if b < 0 or link.mass == 0:
            continue
        c = R @ link.com + p
        m_b[b] += link.mass
        h_b[b] += link.mass * c
        I_b[b] += R @ link.inertia @ R.T + link.mass * (c @ c * np.eye(3) - np.outer(c, c))
    if check_inertia:  # the bodies the dynamics sees (links fixed to the base never move)
        for i, b in enumerate(bodies):
            c = h_b[i] / m_b[i] if m_b[i] > 0 else np.zeros(3)
            Ic = I_b[i] - m_b[i] * (c @ c * np.eye(3) - np.outer(c, c))
            fused = [ln for ln, (k, _, _) in body_of.items() if k == i and ln != b["link"]]
            _check_body(b["link"], fused, m_b[i], c, Ic, where)
    # a moving subtree with no mass and no inertia makes M singular
    sub_m, sub_I = m_b.copy(), np.array([np.trace(x) for x in I_b])
    for i in reversed(range(n)):
        if sub_m[i] == 0 and sub_I[i] == 0:
            raise InputError(
                f"{where}: joint {bodies[i]['joint'].name!r} moves link {bodies[i]['link']!r}, which "
                "(with everything attached to it) has no mass or inertia, so M is singular"
            )
        p = bodies[i]["parent"]
        if p >= 0:
            sub_m[p] += sub_m[i]
            sub_I[p] += sub_I[i]
    names = [b["joint"].name for b in bodies]
    dup = sorted({x for x in names if names.count(x) > 1})
    if dup:
        raise InputError(f"{where}: joint name(s) {', '.join(dup)} appear more than once")
    params: Dict[str, float] = {}
    for i, b in enumerate(bodies):
        ln = b["link"]
        params[f"{ln}/m"] = float(m_b[i])
        params.update({f"{ln}/m{a}": float(h_b[i][k]) for k, a in enumerate("xyz")})
        params.update({f"{ln}/{key}": float(I_b[i][r, s]) for key, (r, s) in zip(INERTIAL_KEYS[4:], TENSOR_INDEX)})
    for b in bodies:
        j = b["joint"]
        params.update(
            {
                f"{j.name}/armature": float(j.armature),
                f"{j.name}/damping": float(j.damping),
                f"{j.name}/friction": float(j.friction),
            }
        )
    g = np.asarray(GRAVITY if gravity is None else gravity, float)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise InputError(f"gravity must be 3 finite numbers (m/s², base frame), got {gravity!r}")
    params.update({f"g{a}": float(v) for a, v in zip("xyz", g)})
    if not (isinstance(friction_velocity, (int, float)) and friction_velocity > 0):
        raise InputError(f"friction_velocity must be a positive number (rad/s or m/s), got {friction_velocity!r}")
    tree = RigidTree(
        name=name,
        body_names=tuple(b["link"] for b in bodies),
        joint_names=tuple(names),
        joint_types=tuple(b["joint"].type for b in bodies),
        parent=tuple(b["parent"] for b in bodies),
        pos=np.array([b["pos"] for b in bodies], float),
        rot=np.array([b["rot"] for b in bodies], float),
        axis=np.array([b["joint"].axis for b in bodies], float),
        jpos=np.array([b["joint"].jpos for b in bodies], float),
        ranges=np.array([[b["joint"].lower, b["joint"].upper] for b in bodies], float),
        params=params,
        frames_fixed=frames_fixed,
        friction_velocity=float(friction_velocity),
        source=source,
    )
    mimics = {b["joint"].name: b["joint"].mimic for b in bodies if b["joint"].mimic is not None}
    if mimic not in ("independent", "couple"):
        raise InputError(f"mimic must be 'independent' or 'couple', got {mimic!r}")
    system = build_system(tree)
    if mimic == "couple" and mimics:
        system = _coupled(tree, system, mimics, where)
    return system


def _coupled(tree: RigidTree, system: System, mimics, where: str) -> System:
    """The System of the leaders' coordinates: ``q_full = E q + offset``."""
    n = tree.n_dof
    index = {j: i for i, j in enumerate(tree.joint_names)}
    free = [i for i, j in enumerate(tree.joint_names) if j not in mimics]
    E = np.zeros((n, len(free)))
    offset = np.zeros(n)
    for c, i in enumerate(free):
        E[i, c] = 1.0
    for j, (leader, mult, off) in mimics.items():
        if leader not in index or leader in mimics:
            raise InputError(f"{where}: joint {j!r} mimics {leader!r}, which is not an independent joint of the tree")
        E[index[j], free.index(index[leader])] = mult
        offset[index[j]] = off

    def expand(q, qd):
        return jnp.asarray(E, q.dtype) @ q + jnp.asarray(offset, q.dtype), jnp.asarray(E, q.dtype) @ qd

    def lagrangian(q, qd, p):
        return tree.lagrangian(*expand(q, qd), p)

    def force(q, qd, p):
        return jnp.asarray(E.T, q.dtype) @ tree.passive_force(*expand(q, qd), p)

    sample_full = system.sample_q
    from dynamo.systems._kinematics import FunctionKinematics

    full_kinematics = system.kinematics
    kinematics = FunctionKinematics(
        {f: (lambda q, p, f=f: full_kinematics.pose(expand(q, q)[0], f, p)) for f in full_kinematics.frame_names},
        n_dof=len(free),
        name=tree.name,
        uses_params=False,
    )

    def sample_q(key, shape=()):
        """Leader configurations uniform in their joint limits."""
        return sample_full(key, shape)[..., free]

    return System(
        lagrangian,
        q_names=tuple(tree.joint_names[i] for i in free),
        params=tree.params,
        name=tree.name,
        param_units=system.param_units,
        force=force if system.force else None,
        positive_params=system.positive_params,
        description=f"{system.description}, mimic joints coupled ({', '.join(mimics)})",
        sample_q=sample_q,
        identification=system.identification,
        kinematics=kinematics,
    )


def _read(path_or_text: str, kind: str) -> Tuple[str, str, Optional[str]]:
    """``(text, where, path)``."""
    if not isinstance(path_or_text, (str, os.PathLike)) or not str(path_or_text).strip():
        raise InputError(f"from_{kind} needs a {kind.upper()} file path or {kind.upper()} text")
    s = str(path_or_text)
    if s.lstrip().startswith("<"):
        return s, f"the {kind.upper()} text", None
    if not os.path.isfile(s):
        raise InputError(f"{kind.upper()} file {s!r} does not exist")
    with open(s, encoding="utf-8") as f:
        return f.read(), f"{kind.upper()} file {os.path.basename(s)!r}", s


def from_urdf(
    path_or_xml,
    *,
    gravity: Optional[Sequence[float]] = None,
    mimic: str = "independent",
    friction_velocity: float = FRICTION_VELOCITY,
    check_inertia: bool = True,
    name: Optional[str] = None,
) -> System:
    """A :class:`System` from a URDF file path or URDF text.

    Args:
      path_or_xml: a ``.urdf`` path or the URDF text itself. Meshes are not read.
      gravity: ``(3,)`` m/s² in the base frame (default (0, 0, −9.81)).
      mimic: ``"independent"`` (default; a mimic joint keeps its own coordinate, as in
        Pinocchio) or ``"couple"`` (its value follows its leader's).
      friction_velocity: smoothing velocity of the friction loss ``tanh(q̇ / v_f)``.
      check_inertia: refuse moving bodies (each link with the links fused into it) whose
        inertia is not physical: not positive semi-definite about the centre of mass,
        principal moments that violate the triangle inequalities (as MuJoCo does), inertia
        without mass. Some published files (e.g. the Allegro hand's) violate them slightly:
        ``False`` loads them as written (Pinocchio's behaviour). Links fixed to the base are
        not checked (they never move); a negative mass is always refused.
      name: the System's name (default: the robot's).

    Returns:
      a System whose ``q_names`` are the file's moving joints (breadth-first from the root),
      whose params are keyed by link and joint name (:mod:`dynamo.systems.rigid_tree`) and
      whose ``chain`` is the :class:`RigidTree`.

    Raises:
      InputError: the file is missing, not URDF, not one tree, has a negative mass, a
        non-physical inertia or an unsupported joint type (the message names the element).
    """
    text, where, _ = _read(path_or_xml, "urdf")
    robot, links = _parse_urdf(text, where)
    return _build_tree(name or robot, links, where, gravity, mimic, ("urdf", text), friction_velocity, check_inertia)


# ---------------------------------------------------------------------------------------
# MJCF, through MuJoCo's compiler
# ---------------------------------------------------------------------------------------


def strip_meshes(text: str) -> Tuple[str, List[str]]:
    """The MJCF without mesh assets and mesh geoms; the bodies that lost a mesh geom."""
    root = ET.fromstring(text)
    for asset in root.iter("asset"):
        for el in list(asset):
            if el.tag in ("mesh", "hfield", "texture", "skin"):
                asset.remove(el)
    for material in root.iter("material"):
        material.attrib.pop("texture", None)
    touched = []
    for body in list(root.iter("body")) + list(root.iter("worldbody")):
        for geom in list(body.findall("geom")):
            if geom.get("type") == "mesh" or geom.get("mesh") is not None:
                body.remove(geom)
                if body.find("inertial") is None and body.tag == "body":
                    touched.append(body.get("name") or "(unnamed body)")
    for default in root.iter("default"):
        for geom in default.findall("geom"):
            geom.attrib.pop("mesh", None)
            if geom.get("type") == "mesh":
                geom.attrib.pop("type")
    return ET.tostring(root, encoding="unicode"), touched


def from_mjcf(
    path_or_xml,
    *,
    gravity: Optional[Sequence[float]] = None,
    friction_velocity: float = FRICTION_VELOCITY,
    name: Optional[str] = None,
) -> System:
    """A :class:`System` from an MJCF file path or MJCF text, compiled by MuJoCo (needs the
    ``mujoco`` package). Mesh files that are missing are skipped (their geoms dropped) unless
    a body's inertia came from one. Arguments and result as :func:`from_urdf` and
    :func:`from_mujoco`; ``gravity`` defaults to the file's ``<option gravity>``."""
    from dynamo._core.extras import require

    mujoco = require("mujoco", "from_mjcf")
    text, where, path = _read(path_or_xml, "mjcf")
    try:
        model = mujoco.MjModel.from_xml_path(path) if path else mujoco.MjModel.from_xml_string(text)
    except ValueError as err:
        message = str(err).splitlines()[0] if str(err) else type(err).__name__
        if "<mesh" not in text and "<hfield" not in text and "<texture" not in text:
            raise InputError(f"MuJoCo cannot compile {where}: {message}") from None
        try:
            stripped, touched = strip_meshes(text)
        except ET.ParseError as perr:
            raise InputError(f"{where} is not valid XML: {perr}") from None
        if touched:
            raise InputError(
                f"{where}: body {touched[0]!r} takes its inertia from a mesh that cannot be read "
                f"({message}); give it an <inertial> or the mesh file"
            )
        try:
            model = mujoco.MjModel.from_xml_string(stripped)
        except ValueError as err2:
            raise InputError(f"MuJoCo cannot compile {where}: {str(err2).splitlines()[0]}") from None
    if name is None:
        try:
            name = ET.fromstring(text).get("model")
        except ET.ParseError:
            name = None
    return _from_model(model, name or "robot", where, gravity, friction_velocity, ("mjcf", text))


def from_mujoco(
    model,
    *,
    gravity: Optional[Sequence[float]] = None,
    friction_velocity: float = FRICTION_VELOCITY,
    name: Optional[str] = None,
) -> System:
    """A :class:`System` from a compiled ``mujoco.MjModel``: bodies, hinge and slide joints,
    inertials, ``armature``, ``damping`` and ``frictionloss``, gravity ``opt.gravity``, all
    read from the model's float64 arrays. A body with several joints becomes a chain of
    massless bodies, one per joint, in MuJoCo's order. Free and ball joints, equality
    constraints and tendons are refused (one-line error naming them)."""
    from dynamo._core.extras import require

    require("mujoco", "from_mujoco")
    if type(model).__name__ != "MjModel":
        raise InputError(f"from_mujoco needs a compiled mujoco.MjModel, got {type(model).__name__}")
    return _from_model(model, name or "robot", "the MuJoCo model", gravity, friction_velocity, None)


def _from_model(m, name, where, gravity, friction_velocity, source) -> System:
    import mujoco

    obj = mujoco.mjtObj
    body_name = lambda b: mujoco.mj_id2name(m, obj.mjOBJ_BODY, b) or f"body{b}"  # noqa: E731
    joint_name = lambda j: mujoco.mj_id2name(m, obj.mjOBJ_JOINT, j) or f"joint{j}"  # noqa: E731
    if m.neq:
        raise InputError(f"{where} has {m.neq} equality constraint(s); a closed chain is not a tree")
    if m.ntendon:
        raise InputError(f"{where} has {m.ntendon} tendon(s), which the rigid tree does not model")
    links: Dict[str, _Link] = {}
    world = body_name(0)
    links[world] = _Link(world)
    last_link = {0: world}  # MuJoCo body -> the link its children attach to
    for b in range(1, m.nbody):
        parent = last_link[int(m.body_parentid[b])]
        R0, p0 = _quat(m.body_quat[b]), np.array(m.body_pos[b], float)
        bn = body_name(b)
        adr, num = int(m.body_jntadr[b]), int(m.body_jntnum[b])
        chain = []
        for j in range(adr, adr + num):
            t = m.jnt_type[j]
            if t == mujoco.mjtJoint.mjJNT_FREE or t == mujoco.mjtJoint.mjJNT_BALL:
                kind = "free" if t == mujoco.mjtJoint.mjJNT_FREE else "ball"
                raise InputError(
                    f"{where}: joint {joint_name(j)!r} of body {bn!r} is a {kind} joint; only hinge and "
                    "slide joints are supported (a fixed base: remove the free joint)"
                )
            dof = int(m.jnt_dofadr[j])
            jt = _Joint(
                joint_name(j),
                "revolute" if t == mujoco.mjtJoint.mjJNT_HINGE else "prismatic",
                np.eye(3),
                np.zeros(3),
                np.array(m.jnt_axis[j], float),
                np.array(m.jnt_pos[j], float),
                armature=float(m.dof_armature[dof]),
                damping=float(m.dof_damping[dof]),
                friction=float(m.dof_frictionloss[dof]),
            )
            if m.jnt_limited[j]:
                jt.lower, jt.upper = (float(x) for x in m.jnt_range[j])
            chain.append(jt)
        if not chain:
            chain = [_Joint(f"{bn}_weld", "fixed", np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3))]
        chain[0].R, chain[0].p = R0, p0
        for j, jt in zip(range(adr, adr + num), chain):
            # MuJoCo turns a joint by qpos − qpos0 (its ``ref``): fold −ref into the body's
            # offset, so that q is MuJoCo's qpos (and its joint range) itself
            ref = float(m.qpos0[m.jnt_qposadr[j]])
            if ref != 0.0:
                if jt.type == "revolute":
                    turn = _axis_angle(jt.axis, -ref)
                    jt.p = jt.p + jt.R @ (jt.jpos - turn @ jt.jpos)
                    jt.R = jt.R @ turn
                else:
                    jt.p = jt.p - jt.R @ jt.axis * ref
        for k, jt in enumerate(chain):
            ln = bn if k == len(chain) - 1 else f"{bn}_{jt.name}"
            link = _Link(ln, parent=parent, joint=jt)
            if k == len(chain) - 1:
                Ri = _quat(m.body_iquat[b])
                link.mass, link.com = float(m.body_mass[b]), np.array(m.body_ipos[b], float)
                link.inertia = Ri @ np.diag(np.array(m.body_inertia[b], float)) @ Ri.T
            links[ln] = link
            parent = ln
        last_link[b] = parent
    g = np.array(m.opt.gravity, float) if gravity is None else gravity
    return _build_tree(name, links, where, g, "independent", source, friction_velocity)
