"""``dynamo verify --urdf PATH`` / ``--mjcf PATH``: a user's robot file read by dynamo and
checked against MuJoCo and (where installed) Pinocchio, each reading the same file itself.

Quantities, at ``N`` random states (q uniform in the joint limits, |q̇| ≤ 1, |q̈| ≤ 2):
M(q), the bias C(q, q̇) q̇ + G(q), G(q), forward dynamics q̈ and inverse dynamics τ.
Coordinates are matched BY JOINT NAME between the engines. The error of one state is
``max_i |Δ_i| / S`` with ``S`` the largest ``|entry|`` of the engine's value over all the
states (each quantity measured against its own scale); the table prints the max over the
states. Everything runs in float64.

* MuJoCo reads a URDF after its ``<visual>`` and ``<collision>`` elements are stripped (no
  meshes are needed) and ``<mujoco><compiler discardvisual="true" fusestatic="true"
  balanceinertia="false" inertiafromgeom="false"/></mujoco>`` is added (:func:`mujoco_urdf`),
  an MJCF as it is. Its constraints and actuators are switched off: MuJoCo's friction loss
  is a constraint (and dynamo's a smooth ``tanh``), so q̈ and τ are compared with the friction
  loss zeroed on both sides; damping and armature are compared as they are.
* Pinocchio (``buildModelFromXML`` / ``buildModelFromMJCF``) applies no damping or friction,
  so its q̈ is ``aba(q, q̇, τ + f_passive)`` and its τ ``rnea(q, q̇, q̈) − f_passive``, with
  dynamo's passive force ``f_passive = −damping q̇ − friction tanh(q̇/v_f)``.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import xml.etree.ElementTree as ET

import numpy as np

from dynamo.errors import InputError
from dynamo.systems.loaders import strip_meshes

__all__ = [
    "ENGINES",
    "QUANTITIES",
    "TOLERANCE",
    "FileReport",
    "check_file",
    "check_rows",
    "format_report",
    "load",
    "mujoco_model",
    "mujoco_urdf",
    "pinocchio_model",
]

#: max relative error that passes
TOLERANCE = 1e-9
#: (key, label) of the compared quantities
QUANTITIES = (
    ("M", "M(q)"),
    ("bias", "C(q,qd) qd + G(q)"),
    ("G", "G(q)"),
    ("qdd", "qdd (forward dynamics)"),
    ("tau", "tau (inverse dynamics)"),
)
#: (key, label) of the engines
ENGINES = (("mujoco", "MuJoCo"), ("pinocchio", "Pinocchio"))

_LOADED: dict[tuple[str, str, str], object] = {}  # (kind, path, text) -> System: one compile per file and process
_KEEP = 4


def load(path: str, kind: str):
    """The dynamo :class:`System` of a ``"urdf"`` or ``"mjcf"`` file (the same object for the
    same file text in one process, so that ``verify`` and ``export-mjcf`` share compiles)."""
    from dynamo import systems

    if not os.path.isfile(path):
        raise InputError(f"{kind.upper()} file {path!r} does not exist")
    with open(path, encoding="utf-8") as f:
        text = f.read()
    key = (kind, os.path.abspath(path), text)
    if key not in _LOADED:
        system = systems.from_urdf(path) if kind == "urdf" else systems.from_mjcf(path)
        if len(_LOADED) >= _KEEP:
            _LOADED.pop(next(iter(_LOADED)))
        _LOADED[key] = system
    return _LOADED[key]


# ---------------------------------------------------------------------------------------
# the engines' models of the same file
# ---------------------------------------------------------------------------------------


def mujoco_urdf(urdf_text: str) -> str:
    """The URDF text as MuJoCo should read it for dynamics: ``<visual>`` and ``<collision>``
    removed (no mesh files needed) and a ``<mujoco><compiler .../></mujoco>`` element (fuse
    static links, keep the file's inertias as written) added to ``<robot>``."""
    try:
        root = ET.fromstring(urdf_text)
    except ET.ParseError as err:
        raise InputError(f"the URDF is not valid XML: {err}") from None
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
    for el in root.findall("mujoco"):
        root.remove(el)
    ET.SubElement(
        ET.SubElement(root, "mujoco"),
        "compiler",
        discardvisual="true",
        fusestatic="true",
        balanceinertia="false",
        inertiafromgeom="false",
    )
    return ET.tostring(root, encoding="unicode")


def mujoco_model(system, path: str | None = None):
    """MuJoCo's own reading of the file ``system`` was loaded from (``system.chain.source``;
    ``path`` for an MJCF's relative assets), gravity set to the system's, constraints and
    actuation disabled (see the module docstring)."""
    import mujoco

    kind, text = _source(system)
    try:
        if kind == "urdf":
            model = mujoco.MjModel.from_xml_string(mujoco_urdf(text))
        else:
            try:
                model = mujoco.MjModel.from_xml_path(path) if path else mujoco.MjModel.from_xml_string(text)
            except ValueError:
                model = mujoco.MjModel.from_xml_string(strip_meshes(text)[0])
    except ValueError as err:
        raise InputError(f"MuJoCo cannot read the {kind.upper()}: {(str(err).splitlines() or ['?'])[0]}") from None
    model.opt.gravity[:] = [float(system.params[f"g{a}"]) for a in "xyz"]
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT) | int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
    return model


def pinocchio_model(system, path: str | None = None):
    """Pinocchio's own reading of the file (``buildModelFromXML`` for a URDF,
    ``buildModelFromMJCF`` for an MJCF), gravity set to the system's."""
    import pinocchio as pin

    kind, text = _source(system)
    if kind == "urdf":
        model = pin.buildModelFromXML(text)
    else:
        if path is None:
            raise InputError("Pinocchio reads an MJCF from its file only")
        model = pin.buildModelFromMJCF(path)
    model.gravity.linear = np.array([float(system.params[f"g{a}"]) for a in "xyz"])
    return model


def _source(system) -> tuple[str, str]:
    source = getattr(system.chain, "source", None)
    if source is None:
        raise InputError(f"system {system.name!r} was not read from a URDF or MJCF file")
    return source


# ---------------------------------------------------------------------------------------
# the comparison
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass
class FileReport:
    """Per engine: ``status`` ("ok", "not installed" or "skipped: why") and per quantity the
    per-state relative errors."""

    name: str
    path: str
    kind: str
    q_names: tuple[str, ...]
    n_states: int
    status: dict[str, str]
    errors: dict[str, dict[str, np.ndarray]]
    notes: list[str]
    tolerance: float = TOLERANCE

    def worst(self, engine: str, quantity: str) -> float:
        e = self.errors.get(engine, {}).get(quantity)
        return float("nan") if e is None or not e.size else float(np.max(e))

    @property
    def passed(self) -> bool:
        values = [self.worst(e, q) for e in self.errors for q in self.errors[e]]
        return bool(values) and all(np.isfinite(v) and v <= self.tolerance for v in values)


def _relative(value, reference) -> np.ndarray:
    value, reference = np.asarray(value, float), np.asarray(reference, float)
    n = value.shape[0]
    delta = np.abs(value - reference).reshape(n, -1).max(axis=1)
    scale = float(np.abs(reference).max()) if reference.size else 0.0
    return delta / (scale if scale > 0 else 1.0)


def _states(system, n_states: int, seed: int):
    import jax

    kq, kv, ka = jax.random.split(jax.random.PRNGKey(seed), 3)
    q = np.asarray(system.sample_q(kq, (n_states,)), float)
    qd = np.asarray(jax.random.uniform(kv, q.shape, jax.numpy.float64, -1.0, 1.0))
    qdd = np.asarray(jax.random.uniform(ka, q.shape, jax.numpy.float64, -2.0, 2.0))
    return q, qd, qdd


def _dynamo(system, q, qd, qdd, params):
    import jax

    tau = np.asarray(system.inverse_dynamics(q, qd, qdd, params))
    out = {
        "M": np.asarray(system.mass_matrix(q, params=params)),
        "bias": np.asarray(system.bias(q, qd, params)),
        "G": np.asarray(system.gravity(q, params)),
        "tau": tau,
        "qdd": np.asarray(system.forward_dynamics(q, qd, tau, params)),
    }
    if system.force is not None:
        out["passive"] = np.asarray(jax.jit(jax.vmap(system.force, in_axes=(0, 0, None)))(q, qd, dict(params)))
    else:
        out["passive"] = np.zeros_like(q)
    return out


def _mujoco(model, q_names, q, qd, qdd, tau):
    import mujoco

    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in q_names]
    missing = [j for j, i in zip(q_names, ids) if i < 0]
    if missing:
        raise InputError(f"MuJoCo's model has no joint named {', '.join(missing)}")
    if model.nv != len(q_names):
        raise InputError(f"MuJoCo's model has {model.nv} degrees of freedom, dynamo's {len(q_names)}")
    qadr = np.array([model.jnt_qposadr[i] for i in ids])
    dadr = np.array([model.jnt_dofadr[i] for i in ids])
    data = mujoco.MjData(model)
    n, nv = q.shape
    out = {k: np.zeros((n, nv, nv) if k == "M" else (n, nv)) for k in ("M", "bias", "G", "qdd", "tau")}
    full = np.zeros((model.nv, model.nv))
    for k in range(n):
        data.qpos[:] = model.qpos0
        data.qpos[qadr] += q[k]
        data.qvel[:] = 0.0
        data.qfrc_applied[:] = 0.0
        mujoco.mj_forward(model, data)
        out["G"][k] = data.qfrc_bias[dadr]
        data.qvel[dadr] = qd[k]
        data.qfrc_applied[dadr] = tau[k]
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        out["M"][k] = full[np.ix_(dadr, dadr)]
        out["bias"][k] = data.qfrc_bias[dadr]
        out["qdd"][k] = data.qacc[dadr]
        data.qacc[:] = 0.0
        data.qacc[dadr] = qdd[k]
        mujoco.mj_inverse(model, data)
        out["tau"][k] = data.qfrc_inverse[dadr]
    return out


def _pinocchio(model, q_names, q, qd, qdd, tau, passive):
    import pinocchio as pin

    ids = [model.getJointId(j) for j in q_names]
    missing = [j for j, i in zip(q_names, ids) if i >= model.njoints]
    if missing:
        raise InputError(f"Pinocchio's model has no joint named {', '.join(missing)}")
    if model.nv != len(q_names):
        raise InputError(f"Pinocchio's model has {model.nv} degrees of freedom, dynamo's {len(q_names)}")
    vadr = np.array([model.joints[i].idx_v for i in ids])
    data = model.createData()
    neutral = pin.neutral(model)
    n, nv = q.shape
    out = {k: np.zeros((n, nv, nv) if k == "M" else (n, nv)) for k in ("M", "bias", "G", "qdd", "tau")}
    for k in range(n):

        def vec(x):
            v = np.zeros(model.nv)
            v[vadr] = x
            return v

        qp = pin.integrate(model, neutral, vec(q[k]))  # (cos, sin) for a continuous joint
        v, a = vec(qd[k]), vec(qdd[k])
        M = pin.crba(model, data, qp)
        M = np.triu(M) + np.triu(M, 1).T
        out["M"][k] = M[np.ix_(vadr, vadr)]
        out["bias"][k] = pin.rnea(model, data, qp, v, np.zeros(model.nv))[vadr]
        out["G"][k] = pin.computeGeneralizedGravity(model, data, qp)[vadr]
        out["qdd"][k] = pin.aba(model, data, qp, v, vec(tau[k] + passive[k]))[vadr]
        out["tau"][k] = pin.rnea(model, data, qp, v, a)[vadr] - passive[k]
    return out


def _installed(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def check_file(path: str, kind: str, n_states: int = 100, seed: int = 0) -> FileReport:
    """Load ``path`` (``kind`` "urdf" or "mjcf") with dynamo and compare it with MuJoCo and
    Pinocchio reading the same file (see the module docstring)."""
    import jax

    from dynamo._core.extras import require

    jax.config.update("jax_enable_x64", True)
    if kind not in ("urdf", "mjcf"):
        raise InputError(f"kind must be 'urdf' or 'mjcf', got {kind!r}")
    if not isinstance(n_states, int) or n_states < 1:
        raise InputError(f"the number of states must be a positive integer, got {n_states!r}")
    require("mujoco", "mujoco", "checks of a robot file (against MuJoCo)")
    system = load(path, kind)
    tree = system.chain
    q, qd, qdd = _states(system, n_states, seed)
    params = dict(system.params)
    no_friction = dict(params)
    if tree is not None and hasattr(tree, "joint_names"):
        no_friction.update({f"{j}/friction": 0.0 for j in tree.joint_names if f"{j}/friction" in params})
    with_friction = any(no_friction[k] != params[k] for k in params)
    ours = _dynamo(system, q, qd, qdd, params)
    ours_nf = _dynamo(system, q, qd, qdd, no_friction) if with_friction else ours
    status: dict[str, str] = {}
    errors: dict[str, dict[str, np.ndarray]] = {}
    notes = []

    model = mujoco_model(system, path)
    ref = _mujoco(model, system.q_names, q, qd, qdd, ours_nf["tau"])
    status["mujoco"] = "ok"
    errors["mujoco"] = {k: _relative(ours_nf[k] if k in ("qdd", "tau") else ours[k], ref[k]) for k, _ in QUANTITIES}
    notes.append(
        (
            "MuJoCo reads the URDF itself (visuals and collisions stripped, static links fused); "
            if kind == "urdf"
            else "MuJoCo reads the MJCF itself; "
        )
        + "damping and armature as written; its constraints and actuators are off: its friction loss "
        + "is a constraint, so qdd and tau "
        + (
            "are compared with the friction loss zeroed in both (the file has friction)"
            if with_friction
            else "would be compared with friction zeroed (the file has none)"
        )
    )

    if not _installed("pinocchio"):
        status["pinocchio"] = "not installed"
    else:
        try:
            pmodel = pinocchio_model(system, path)
        except Exception as err:  # noqa: BLE001  (Pinocchio's parsers raise anything)
            status["pinocchio"] = "skipped"
            notes.append(
                f"Pinocchio skipped: it cannot read this {kind.upper()} "
                f"({(str(err).splitlines() or [type(err).__name__])[0][:120]})"
            )
        else:
            ref = _pinocchio(pmodel, system.q_names, q, qd, qdd, ours["tau"], ours["passive"])
            status["pinocchio"] = "ok"
            errors["pinocchio"] = {k: _relative(ours[k], ref[k]) for k, _ in QUANTITIES}
            notes.append(
                f"Pinocchio reads the {kind.upper()} itself; it applies no damping or friction: its qdd is "
                "aba(q, qd, tau + f_passive) and its tau rnea(q, qd, qdd) - f_passive, f_passive dynamo's "
                "passive force"
            )
    return FileReport(system.name, path, kind, system.q_names, n_states, status, errors, notes)


def format_report(report: FileReport) -> str:
    """The table of max relative errors, quantity by engine, with the notes and a verdict."""
    import mujoco

    versions = {"mujoco": mujoco.__version__}
    if report.status.get("pinocchio") == "ok":
        import pinocchio

        versions["pinocchio"] = pinocchio.__version__
    head = [
        f"dynamo verify --{report.kind} {report.path}",
        (
            f"robot {report.name!r}: {len(report.q_names)} joints ({', '.join(report.q_names)}), "
            f"{report.n_states} random states in the joint limits, float64"
        ),
    ]
    cols = [f"{label} {versions.get(key, '')}".rstrip() for key, label in ENGINES]
    rows = []
    for qk, ql in QUANTITIES:
        cells = []
        for ek, _ in ENGINES:
            st = report.status.get(ek, "not installed")
            if st != "ok":
                cells.append(st)
                continue
            w = report.worst(ek, qk)
            cells.append(f"{w:.2e}" + ("" if np.isfinite(w) and w <= report.tolerance else " FAIL"))
        rows.append([ql] + cells)
    header = ["max relative error"] + cols
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    line = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths)).rstrip()
    out = head + ["", line(header), line(["-" * w for w in widths])] + [line(r) for r in rows]
    out.append(
        f"error of a state: max |dynamo - engine| / (largest |engine entry| over the states); "
        f"tolerance {report.tolerance:.0e}"
    )
    out += [f"note: {n}" for n in report.notes]
    n_fail = sum(
        1
        for e in report.errors
        for q in report.errors[e]
        if not (np.isfinite(report.worst(e, q)) and report.worst(e, q) <= report.tolerance)
    )
    n_all = sum(len(v) for v in report.errors.values())
    out.append(("PASS" if report.passed else "FAIL") + f": {n_all - n_fail} passed, {n_fail} failed")
    return "\n".join(out)


def check_rows(report: FileReport):
    """The report as :class:`dynamo.verification.CheckResult` rows (for ``report.json``)."""
    from dynamo.verification import agreement

    return [
        agreement(f"{report.name}_vs_{ek}", ql, report.errors[ek][qk], report.tolerance)
        for ek, _ in ENGINES
        if ek in report.errors
        for qk, ql in QUANTITIES
    ]
