"""Identification from a user's recorded data (``dynamo identify``, :func:`from_log`), and an
excitation trajectory for a real robot (``dynamo excite``, :func:`excite`).

A log is a dict of arrays, or a CSV (header row) / NPZ file, with columns ``t`` (s),
``q_<joint>`` and ``tau_<joint>`` for every joint of the robot (``System.q_names``), and
optionally ``qd_<joint>`` and ``qdd_<joint>``. Extra columns are ignored. A dict may also
hold ``q``/``tau``/``qd``/``qdd`` as ``(N, n)`` arrays in the order of ``q_names``.

Pipeline of :func:`from_log`:

1. Checks (one-line :class:`~dynamo.errors.InputError` naming the column or the row):
   missing joints, NaN/inf, time not increasing, |q| that cannot be radians or metres,
   too few samples for the parameters fitted.
2. Preprocessing: the sample intervals are checked (jitter and dropped samples are
   reported; a non-uniform log is resampled onto a uniform grid by cubic interpolation of
   q and linear interpolation of τ); a zero-phase low-pass filter (Butterworth applied
   forward and backward, ``filter="butterworth"``, or Savitzky–Golay, ``"savgol"``) on the
   positions and, identically, on the torques (and given velocities/accelerations); q̇ and
   q̈ by central differences of the filtered positions where not given; the filter's edge
   samples trimmed; optional downsampling. The last ``heldout`` fraction of the log is held
   out for validation (or a second log, ``heldout_log``).
3. Columns: the system's :class:`~dynamo.systems.IdentificationSpec` (10 inertial
   parameters per body, armature, viscous damping and Coulomb friction per joint: the
   tree's own smooth ``tanh(q̇/v_f)``), plus a constant torque offset per joint. ``fit``
   picks the groups (``"inertial"``, ``"armature"``, ``"viscous"``, ``"coulomb"``,
   ``"offset"``); the others keep the file's values and their torque is subtracted.
4. Base parameters: the structural ones (pivoted QR of the regressor stacked over random
   states in the joint limits: what no trajectory can separate), then the log's own
   regressor on them must have full rank (scaled singular values above ``rank_tolerance``),
   else the error names the combinations the log does not excite. OLS, then WLS with
   per-joint weights from the OLS residuals, with standard errors.
5. A physically consistent fit of the full parameters (positive definite pseudo-inertias,
   positive joint terms: :func:`dynamo.identify.physically_consistent_fit` on the
   QR-compressed weighted equations, started at the WLS estimate, a weak prior on the
   file's values).

The result (:class:`LogIdentification`) predicts the held-out torques, and writes a report
folder atomically (:meth:`LogIdentification.write`).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple

import numpy as np

from dynamo._core.memo import per_model, weak
from dynamo._core.optim import minimize
from dynamo.errors import InputError

__all__ = [
    "FIT_TERMS",
    "read_log",
    "from_log",
    "LogIdentification",
    "excite",
    "write_trajectory_csv",
    "load_robot",
    "structural_base",
    "regressor_rows",
    "write_log_csv",
]

#: the parameter groups ``fit=`` may name
FIT_TERMS = ("inertial", "armature", "viscous", "coulomb", "offset")
_JOINT_TERM = {"armature": "armature", "damping": "viscous", "friction": "coulomb"}
_CHUNK = 1024  # samples per compiled regressor call (one compilation for any log length)


# ---------------------------------------------------------------------------------------
# the robot
# ---------------------------------------------------------------------------------------


def load_robot(robot):
    """A System from a URDF/MJCF path, a registered name, or a System (passed through)."""
    from dynamo import systems
    from dynamo.systems import System

    if isinstance(robot, System):
        return robot
    if not isinstance(robot, (str, os.PathLike)):
        raise InputError(
            f"robot must be a URDF/MJCF path, a registered name or a dynamo.System, got {type(robot).__name__}"
        )
    s = str(robot)
    if os.path.isfile(s):  # one System per file version: its compiled programs are reused
        st = os.stat(s)
        return _load_file(os.path.abspath(s), st.st_mtime_ns, st.st_size)
    if s.lower().endswith((".urdf", ".xml", ".mjcf")):
        raise InputError(f"robot file {s!r} does not exist")
    return systems.load(s)


@functools.lru_cache(maxsize=8)
def _load_file(s: str, mtime_ns: int, size: int):
    from dynamo import systems

    low = s.lower()
    if low.endswith(".urdf"):
        return systems.from_urdf(s)
    if low.endswith((".xml", ".mjcf")):
        return systems.from_mjcf(s)
    with open(s, encoding="utf-8", errors="replace") as f:
        head = f.read(4000)
    return systems.from_urdf(s) if "<robot" in head else systems.from_mjcf(s)


def _tree(system):
    from dynamo.systems.rigid_tree import RigidTree

    tree = system.chain
    if not isinstance(tree, RigidTree) or tuple(tree.joint_names) != tuple(system.q_names):
        raise InputError(
            f"system {system.name!r} is not a rigid tree read from a URDF/MJCF file (identification "
            "from a log needs one: dynamo.systems.from_urdf / from_mjcf)"
        )
    return tree


def _check_fit(fit) -> Tuple[str, ...]:
    if isinstance(fit, str):
        fit = tuple(x.strip() for x in fit.split(",") if x.strip())
    fit = tuple(fit)
    bad = [x for x in fit if x not in FIT_TERMS]
    if bad or not fit:
        raise InputError(f"fit must name some of {', '.join(FIT_TERMS)}, got {', '.join(map(str, fit)) or 'none'}")
    return fit


def _columns(system, fit):
    """``(names (p,), fitted mask (p,), prior (p,))``: the spec's names plus one offset
    column per joint; the prior is the file's values (0 for offsets)."""
    spec = system.identification
    names = tuple(spec.names) + tuple(f"{j}/offset" for j in system.q_names)
    mask = []
    for nm in names:
        key = nm.rsplit("/", 1)[-1]
        if key == "offset":
            mask.append("offset" in fit)
        elif key in _JOINT_TERM:
            mask.append(_JOINT_TERM[key] in fit)
        else:
            mask.append("inertial" in fit)
    prior = np.array([float(system.params[nm]) if nm in system.params else 0.0 for nm in names])
    return names, np.array(mask), prior


@per_model(1)
def _regressor_program(system):
    import jax

    from dynamo._identify import stacked_regressor

    model = weak(system)
    return jax.jit(lambda q, qd, qdd: stacked_regressor(model(), q, qd, qdd))


def regressor_rows(system, q, qd, qdd) -> np.ndarray:
    """``(N·n, p + n)``: the spec's regressor stacked over samples ``(N, n)``, then the offset
    columns (an identity per sample). Compiled once per system (chunks of 1024 samples)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    fn = _regressor_program(system)
    q, qd, qdd = (np.asarray(x, float) for x in (q, qd, qdd))
    N, n = q.shape
    out = []
    for s in range(0, N, _CHUNK):
        e = min(s + _CHUNK, N)
        pad = _CHUNK - (e - s)
        block = [np.concatenate([x[s:e], np.repeat(x[e - 1 : e], pad, axis=0)]) for x in (q, qd, qdd)]
        out.append(np.asarray(fn(*block))[: (e - s) * n])
    Y = np.concatenate(out)
    return np.concatenate([Y, np.tile(np.eye(n), (N, 1))], axis=1)


def _velocity_scale(system):
    tree = _tree(system)
    return np.where(np.array([t == "revolute" for t in tree.joint_types]), 1.0, 0.3)


def structural_base(system, fit, tolerance: float = 1e-9, states: int = 1024, seed: int = 0):
    """:class:`~dynamo.identify.BaseParameters` of the fitted columns over random states (q
    uniform in the joint limits, q̇ and q̈ normal): the combinations no data can separate."""
    import jax

    from dynamo._identify import base_parameters

    jax.config.update("jax_enable_x64", True)
    names, mask, _ = _columns(system, _check_fit(fit))
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(seed), 3)
    n = system.n_dof
    scale = _velocity_scale(system)
    q = np.asarray(system.sample_q(k1, (states,)), float)
    qd = np.asarray(jax.random.normal(k2, (states, n)), float) * scale
    qdd = np.asarray(jax.random.normal(k3, (states, n)), float) * 3 * scale
    Y = regressor_rows(system, q, qd, qdd)[:, mask]
    return base_parameters(Y, [nm for nm, f in zip(names, mask) if f], tolerance)


# ---------------------------------------------------------------------------------------
# reading and checking a log
# ---------------------------------------------------------------------------------------


def _read_csv(path: str) -> Dict[str, np.ndarray]:
    with open(path, encoding="utf-8") as f:
        lines = f.read().splitlines()
    if not lines:
        raise InputError(f"log {path!r} is empty")
    header = [h.strip() for h in lines[0].split(",")]
    if any(not h for h in header):
        raise InputError(f"log {path!r}: the header row has an empty column name")
    try:
        float(header[0])
        raise InputError(f"log {path!r}: the first row must be a header (column names t, q_<joint>, tau_<joint>)")
    except ValueError:
        pass
    rows = []
    for i, line in enumerate(lines[1:]):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != len(header):
            raise InputError(f"log {path!r}: row {i} (line {i + 2}) has {len(cells)} values, the header {len(header)}")
        try:
            rows.append([float(c) if c.strip() else math.nan for c in cells])
        except ValueError:
            bad = next(k for k, c in enumerate(cells) if not _is_float(c))
            raise InputError(
                f"log {path!r}: column {header[bad]!r} row {i} (line {i + 2}) is not a number: {cells[bad].strip()!r}"
            ) from None
    data = np.array(rows, float).reshape(-1, len(header))
    return {h: data[:, k] for k, h in enumerate(header)}


def _is_float(c: str) -> bool:
    try:
        float(c)
        return True
    except ValueError:
        return not c.strip()


def _columns_of(log) -> Tuple[Dict[str, np.ndarray], str]:
    if isinstance(log, Mapping):
        return {str(k): np.asarray(v) for k, v in log.items()}, "the log"
    if isinstance(log, (str, os.PathLike)):
        path = str(log)
        if not os.path.isfile(path):
            raise InputError(f"log file {path!r} does not exist")
        if path.lower().endswith(".npz"):
            with np.load(path, allow_pickle=False) as z:
                return {k: np.asarray(z[k]) for k in z.files}, f"log {os.path.basename(path)!r}"
        return _read_csv(path), f"log {os.path.basename(path)!r}"
    raise InputError(f"log must be a dict of arrays or a CSV/NPZ path, got {type(log).__name__}")


def read_log(log, q_names: Sequence[str], joint_types: Optional[Sequence[str]] = None) -> Dict[str, Any]:
    """``{"t" (N,), "q", "tau" (N, n), "qd", "qdd" (N, n) or None, "where"}`` from a log,
    checked: every joint present, finite numbers, increasing time, plausible units."""
    cols, where = _columns_of(log)
    n = len(q_names)
    if "t" not in cols:
        raise InputError(f"{where} has no column 't' (time, s); columns: {', '.join(sorted(cols)[:8])}")
    t = np.asarray(cols["t"], float).reshape(-1)
    N = t.shape[0]

    def matrix(prefix, required):
        if prefix in cols and np.ndim(cols[prefix]) == 2:
            a = np.asarray(cols[prefix], float)
            if a.shape != (N, n):
                raise InputError(f"{where}: column {prefix!r} has shape {a.shape}, expected ({N}, {n})")
            return a, [f"{prefix}[:, {k}]" for k in range(n)]
        names = [f"{prefix}_{j}" for j in q_names]
        missing = [c for c in names if c not in cols]
        if missing and (required or len(missing) < n):
            if not required:
                raise InputError(
                    f"{where}: has {prefix}_ columns for some joints but lacks {', '.join(missing)} (give all or none)"
                )
            raise InputError(f"{where} lacks column(s) {', '.join(missing)} (the robot's joints: {', '.join(q_names)})")
        if missing:
            return None, names
        a = np.stack([np.asarray(cols[c], float).reshape(-1) for c in names], axis=1)
        if a.shape[0] != N:
            raise InputError(f"{where}: column {names[0]!r} has {a.shape[0]} rows, 't' has {N}")
        return a, names

    q, q_cols = matrix("q", True)
    tau, tau_cols = matrix("tau", True)
    qd, qd_cols = matrix("qd", False)
    qdd, qdd_cols = matrix("qdd", False)
    for a, names in ((t[:, None], ["t"]), (q, q_cols), (tau, tau_cols), (qd, qd_cols), (qdd, qdd_cols)):
        if a is None:
            continue
        bad = ~np.isfinite(a)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise InputError(
                f"{where}: column {names[c]!r} is {a[r, c]} at row {r} ({int(bad.sum())} non-finite value(s) in all)"
            )
    if N < 2:
        raise InputError(f"{where} has {N} row(s); a log needs many samples")
    d = np.diff(t)
    if np.any(d <= 0):
        r = int(np.argmax(d <= 0)) + 1
        raise InputError(f"{where}: column 't' is not increasing at row {r} (t = {t[r]:.6g} s after {t[r - 1]:.6g} s)")
    types = joint_types or ["revolute"] * n
    for k, (j, kind) in enumerate(zip(q_names, types)):
        peak = float(np.abs(q[:, k]).max())
        limit = 100.0 if kind == "revolute" else 20.0
        if peak > limit:
            r = int(np.argmax(np.abs(q[:, k])))
            unit = (
                "rad (degrees? dynamo expects radians)"
                if kind == "revolute"
                else "m (millimetres? dynamo expects metres)"
            )
            raise InputError(
                f"{where}: column {q_cols[k]!r} reaches {q[r, k]:.6g} at row {r}: more than {limit:g} {unit}"
            )
    return {"t": t, "q": q, "tau": tau, "qd": qd, "qdd": qdd, "where": where}


# ---------------------------------------------------------------------------------------
# preprocessing
# ---------------------------------------------------------------------------------------


def _preprocess(
    data, *, filter: str, cutoff_hz, filter_order: int, savgol_half_window: int, trim, downsample: int
) -> Dict[str, Any]:
    import scipy.interpolate
    import scipy.signal

    t, q, tau, qd, qdd = data["t"], data["q"], data["tau"], data["qd"], data["qdd"]
    where = data["where"]
    d = np.diff(t)
    dt = float(np.median(d))
    jitter = float(np.max(np.abs(d - dt)) / dt)
    gaps = d > 1.5 * dt
    dropped = int(np.sum(np.round(d[gaps] / dt) - 1)) if gaps.any() else 0
    report = {
        "samples": int(t.size),
        "dt": dt,
        "sample_rate_hz": 1.0 / dt,
        "max_interval_jitter": jitter,
        "dropped_samples": dropped,
        "gap_rows": np.flatnonzero(gaps)[:20].tolist(),
        "max_gap_s": float(d.max()),
        "resampled": False,
        "warnings": [],
    }
    if dropped:
        report["warnings"].append(
            f"{dropped} dropped sample(s) in {int(gaps.sum())} gap(s) (first at row "
            f"{int(np.flatnonzero(gaps)[0]) + 1}, longest {d.max():.4g} s)"
        )
    if dropped or jitter > 1e-3:
        grid = t[0] + dt * np.arange(int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1)
        spline = lambda a: scipy.interpolate.CubicSpline(t, a, axis=0)(grid)  # noqa: E731
        linear = lambda a: np.stack([np.interp(grid, t, a[:, k]) for k in range(a.shape[1])], axis=1)  # noqa: E731
        q, tau = spline(q), linear(tau)
        qd = None if qd is None else spline(qd)
        qdd = None if qdd is None else linear(qdd)
        t = grid
        report["resampled"] = True
        report["warnings"].append(
            f"non-uniform sampling (interval jitter {jitter:.2%} of the median {dt:.4g} s): "
            f"resampled onto {grid.size} uniform samples"
        )
    fs = 1.0 / dt
    N = t.size
    if filter == "butterworth":
        fc = min(10.0, 0.2 * fs) if cutoff_hz is None else float(cutoff_hz)
        if not 0 < fc < 0.5 * fs:
            raise InputError(
                f"cutoff_hz must be between 0 and the Nyquist frequency {0.5 * fs:.4g} Hz of {where}, got {fc:g}"
            )
        sos = scipy.signal.butter(filter_order, fc / (0.5 * fs), output="sos")
        pad = min(N - 1, 3 * int(np.ceil(fs / fc)))
        low = lambda a: scipy.signal.sosfiltfilt(sos, a, axis=0, padtype="odd", padlen=pad)  # noqa: E731
        qf, tauf = low(q), low(tau)
        qdf = np.gradient(qf, dt, axis=0) if qd is None else low(qd)
        qddf = np.gradient(qdf, dt, axis=0) if qdd is None else low(qdd)
        edge = int(np.ceil(2 * fs / fc)) + 2 if trim is None else int(trim)
        report.update(
            filter=f"Butterworth order {filter_order}, {fc:g} Hz, forward-backward (zero phase)", cutoff_hz=fc
        )
    elif filter == "savgol":
        import jax.numpy as jnp

        from dynamo._identify import savgol_derivatives

        h = savgol_half_window
        if N <= 2 * h + 1:
            raise InputError(f"{where} has {N} samples, fewer than the Savitzky–Golay window {2 * h + 1}")
        qf, qdf, qddf, _ = savgol_derivatives(jnp.asarray(q), dt, h, filter_order)
        qf, qdf, qddf = np.asarray(qf), np.asarray(qdf), np.asarray(qddf)
        sm = lambda a: np.asarray(savgol_derivatives(jnp.asarray(a), dt, h, filter_order)[0])  # noqa: E731
        tauf = sm(tau)
        if qd is not None:
            qdf = sm(qd)
            qddf = np.gradient(qdf, dt, axis=0) if qdd is None else sm(qdd)
        elif qdd is not None:
            qddf = sm(qdd)
        t, q, tau = t[h : N - h], q[h : N - h], tau[h : N - h]
        N = t.size
        edge = 0 if trim is None else int(trim)
        report.update(filter=f"Savitzky–Golay order {filter_order}, window {2 * h + 1} samples", cutoff_hz=None)
    else:
        raise InputError(f"filter must be 'butterworth' or 'savgol', got {filter!r}")
    if 2 * edge >= N:
        raise InputError(f"{where}: {N} samples, all within the {edge} filter edge samples trimmed at each end")
    keep = slice(edge, N - edge, max(1, int(downsample)))
    report.update(trimmed_each_end=edge, downsample=int(downsample))
    full = {"q": qf, "qd": qdf, "qdd": qddf, "keep": keep, "low": low if filter == "butterworth" else None}
    return {
        "full": full,
        "t": t[keep],
        "q": qf[keep],
        "qd": qdf[keep],
        "qdd": qddf[keep],
        "tau": tauf[keep],
        "tau_raw": tau[keep],
        "report": report,
    }


# ---------------------------------------------------------------------------------------
# the result
# ---------------------------------------------------------------------------------------


@dataclasses.dataclass
class LogIdentification:
    """What :func:`from_log` found.

    Attributes:
      system: the robot.
      fit: the parameter groups fitted.
      base_names, base_combinations: the base parameters (names of their leading full
        parameter; each as a readable combination of the full ones).
      base_values, standard_errors: the WLS estimate and its standard errors ``(r,)``.
      ols_values, ols_standard_errors: the OLS ones.
      params: the physically consistent full parameters (a System params dict: usable as
        ``system.forward_dynamics(q, qd, tau, params=result.params)``).
      offsets: the constant torque offset per joint (0 where not fitted); the model's torque
        is ``inverse_dynamics(params) + offset``.
      metrics: a dict (``n_params``, ``n_base_params``, ``condition_number``,
        ``heldout_torque_rel_rmse`` per joint and ``"overall"``, …).
      heldout: ``{"t", "tau_measured", "tau_predicted", "tau_predicted_base"}`` arrays of the
        held-out samples (for plots).
    """

    system: Any
    fit: Tuple[str, ...]
    base_names: Tuple[str, ...]
    base_combinations: Tuple[str, ...]
    base_values: np.ndarray
    standard_errors: np.ndarray
    ols_values: np.ndarray
    ols_standard_errors: np.ndarray
    params: Dict[str, float]
    offsets: Dict[str, float]
    metrics: Dict[str, Any]
    heldout: Dict[str, np.ndarray]
    true_base_values: Optional[np.ndarray] = None

    def predict(self, q, qd, qdd) -> np.ndarray:
        """The identified model's torque ``(N, n)`` (inverse dynamics + offsets) at states ``(N, n)``."""
        q, qd, qdd = (np.atleast_2d(np.asarray(x, float)) for x in (q, qd, qdd))
        names, _, _ = _columns(self.system, self.fit)
        pi = np.array([self.params[nm] if nm in self.params else self.offsets[nm.rsplit("/", 1)[0]] for nm in names])
        return (regressor_rows(self.system, q, qd, qdd) @ pi).reshape(q.shape)

    def summary(self) -> str:
        m = self.metrics
        rel = m["heldout_torque_rel_rmse"]
        lines = [
            f"{self.system.name}: {m['n_base_params']} base parameters of {m['n_params']} fitted "
            f"({', '.join(self.fit)}), condition number {m['condition_number']:.4g}",
            f"held-out torque relative RMS error: {rel['overall']:.4g} overall; "
            + ", ".join(f"{j} {rel[j]:.3g}" for j in self.system.q_names),
        ]
        if "base_param_max_rel_error" in m:
            lines.append(
                f"base parameters vs the true ones: max relative error {m['base_param_max_rel_error']:.3g}, "
                f"{m['excited_base_param_max_rel_error']:.3g} over the excited ones"
            )
        for w in m["preprocessing"]["warnings"]:
            lines.append(f"note: {w}")
        return "\n".join(lines)

    def parameters_json(self) -> dict:
        base = []
        for k, nm in enumerate(self.base_names):
            row = {
                "name": nm,
                "combination": self.base_combinations[k],
                "value": float(self.base_values[k]),
                "standard_error": float(self.standard_errors[k]),
                "ols_value": float(self.ols_values[k]),
                "ols_standard_error": float(self.ols_standard_errors[k]),
            }
            if self.true_base_values is not None:
                row["true_value"] = float(self.true_base_values[k])
            base.append(row)
        units = dict(self.system.param_units)
        return {
            "robot": self.system.name,
            "fit": list(self.fit),
            "params": {k: float(v) for k, v in self.params.items()},
            "offsets": {k: float(v) for k, v in self.offsets.items()},
            "units": units,
            "base_parameters": base,
            "note": "params: the physically consistent full parameters (inertia about each link's origin, "
            "link axes); base_parameters: the WLS estimates of the identifiable combinations with "
            "their standard errors; offsets: constant torque per joint (N m or N)",
        }

    def write(self, out_dir: str, force: bool = False) -> str:
        """Write the report folder ``out_dir`` atomically (a failed write leaves none):
        ``metrics.json``, ``parameters.json``, ``summary.txt``, the plots
        ``heldout_torque.png``, ``residuals.png``, ``base_parameters.png``, and the robot
        with the identified parameters, ``identified.urdf`` (a URDF-loaded robot) and
        ``identified.xml`` (MJCF; it also carries the armature, which URDF cannot).
        ``force``: replace an earlier report folder."""
        from dynamo.experiments._results import ResultsDir

        with ResultsDir(out_dir, replace=force, marker="parameters.json", force_option="--force") as results:
            self.write_into(results)
        return out_dir

    def write_into(self, results) -> None:
        """The files of :meth:`write` into an open :class:`~dynamo.experiments._results.ResultsDir`."""
        from dynamo import export_mjcf
        from dynamo._urdf_write import write_urdf

        results.write_json("metrics.json", self.metrics)
        results.write_json("parameters.json", self.parameters_json())
        results.write_text(
            "summary.txt",
            self.summary()
            + "\n\nbase parameters (WLS, standard error):\n"
            + "\n".join(
                f"  {v:+.6g} ± {s:.2g}   {c}"
                for v, s, c in zip(self.base_values, self.standard_errors, self.base_combinations)
            )
            + "\n",
        )
        source = getattr(self.system.chain, "source", None)
        if source is not None and source[0] == "urdf":
            write_urdf(self.system, results.file("identified.urdf"), params=self.params)
        try:
            export_mjcf(self.system, results.file("identified.xml"), params=self.params)
        except Exception as err:  # noqa: BLE001  (MuJoCo missing: the URDF and JSON stand)
            results.write_text("identified.xml.txt", f"not written: {type(err).__name__}: {err}\n")
        self._plots(results)

    def _plots(self, results) -> None:
        from dynamo.experiments._results import pyplot

        plt = pyplot()
        h = self.heldout
        step = max(1, h["t"].size // 1500)  # lines of at most ~1500 points
        h = {k: v[::step] for k, v in h.items()}
        n = self.system.n_dof
        cols = 2 if n > 1 else 1
        rows = int(np.ceil(n / cols))
        for name, resid in (("heldout_torque.png", False), ("residuals.png", True)):
            fig, axes = plt.subplots(rows, cols, figsize=(10, 2.2 * rows + 0.6), squeeze=False, sharex=True)
            for k, j in enumerate(self.system.q_names):
                ax = axes[k // cols][k % cols]
                if resid:
                    ax.plot(h["t"], h["tau_measured"][:, k] - h["tau_predicted"][:, k], lw=0.6, color="C3")
                    ax.axhline(0, color="k", lw=0.5)
                    ax.set_ylabel("residual")
                else:
                    ax.plot(h["t"], h["tau_measured"][:, k], lw=0.6, color="0.5", label="measured")
                    ax.plot(h["t"], h["tau_predicted"][:, k], lw=1.0, color="C0", label="identified model")
                    ax.set_ylabel("torque")
                ax.set_title(f"{j}: rel. RMS error {self.metrics['heldout_torque_rel_rmse'][j]:.3g}", fontsize=8)
            for k in range(n, rows * cols):
                axes[k // cols][k % cols].axis("off")
            axes[0][0].legend(fontsize=7) if not resid else None
            fig.suptitle(("residuals" if resid else "measured vs predicted torque") + " on the held-out part")
            fig.subplots_adjust(left=0.08, right=0.98, bottom=0.06, top=0.9, hspace=0.45, wspace=0.25)
            results.savefig(name, fig)
        r = len(self.base_names)
        fig, ax = plt.subplots(figsize=(8, 0.18 * r + 1.5))
        y = np.arange(r)
        ax.barh(y, self.base_values, xerr=2 * self.standard_errors, color="C0", alpha=0.7, label="WLS ± 2 SE")
        if self.true_base_values is not None:
            ax.plot(self.true_base_values, y, "k|", ms=8, label="true")
        ax.set_yticks(y)
        ax.set_yticklabels(self.base_names, fontsize=5)
        ax.set_xscale("symlog", linthresh=1e-3)
        ax.invert_yaxis()
        ax.legend(fontsize=7)
        ax.set_title("base parameters (SI units)")
        fig.subplots_adjust(left=0.3, right=0.97, bottom=0.05, top=0.95)
        results.savefig("base_parameters.png", fig)


# ---------------------------------------------------------------------------------------
# from_log
# ---------------------------------------------------------------------------------------


def _rel_rmse(measured, predicted, q_names) -> Dict[str, float]:
    err = measured - predicted
    scale = np.sqrt(np.mean(measured**2, axis=0))
    per = np.sqrt(np.mean(err**2, axis=0)) / np.where(scale > 0, scale, 1.0)
    out = {j: float(v) for j, v in zip(q_names, per)}
    out["overall"] = float(np.sqrt(np.sum(err**2) / max(np.sum(measured**2), 1e-300)))
    return out


def _correlation_inflation(resid, max_lag: int = 400) -> float:
    """``1 + 2 Σ_k ρ_k`` of the residual series ``(N, n)`` (mean over joints; lags up to where
    the autocorrelation first drops below zero), at least 1."""
    N = resid.shape[0]
    L = min(max_lag, N // 4)
    out = []
    for r in resid.T:
        r = r - r.mean()
        var = r @ r
        if var <= 0 or L < 2:
            continue
        f = np.fft.rfft(r, 2 * N)
        acf = np.fft.irfft(f * np.conj(f))[:L] / var
        stop = np.argmax(acf[1:] <= 0) + 1 if np.any(acf[1:] <= 0) else L
        out.append(1 + 2 * acf[1:stop].sum())
    return float(max(1.0, np.mean(out))) if out else 1.0


def _not_excited_message(Ys, base_names, tol, where):
    _, s, Vt = np.linalg.svd(Ys, full_matrices=False)
    weak = np.flatnonzero(s < tol * s[0])
    parts = []
    for k in weak[:3]:
        v = Vt[k]
        top = np.argsort(-np.abs(v))[:3]
        parts.append(" ".join(f"{v[i]:+.2f}*[{base_names[i]}]" for i in top if abs(v[i]) > 0.05))
    more = f" and {len(weak) - 3} more" if len(weak) > 3 else ""
    return (
        f"{where} does not excite {len(weak)} base parameter combination(s) (scaled singular values below "
        f"{tol:g} of the largest): {'; '.join(parts)}{more}; move those joints more, or fit fewer terms"
    )


def from_log(
    system,
    log,
    *,
    fit: Sequence[str] = FIT_TERMS,
    filter: str = "butterworth",
    cutoff_hz: Optional[float] = None,
    filter_order: int = 4,
    savgol_half_window: int = 25,
    trim: Optional[int] = None,
    heldout: float = 0.2,
    heldout_log=None,
    rank_tolerance: float = 1e-6,
    downsample: int = 1,
    true_params: Optional[Mapping[str, float]] = None,
    true_offsets: Optional[Mapping[str, float]] = None,
    physical: bool = True,
    physical_steps: int = 4000,
    prior_weight: float = 1e-6,
    share_threshold: float = 0.01,
    min_speed: float = 0.0,
    parallel_filter: bool = False,
    seed: int = 0,
) -> LogIdentification:
    """Identify a robot's inertial and joint parameters from a recorded log.

    Args:
      system: the robot (a System read from a URDF/MJCF file, or a path/registered name).
      log: a dict of arrays, or a CSV/NPZ path (module docstring for the columns).
      fit: the parameter groups to fit: ``"inertial"``, ``"armature"``, ``"viscous"``,
        ``"coulomb"`` (the tree's smooth friction loss), ``"offset"`` (constant torque); the
        others keep the file's values.
      filter: ``"butterworth"`` (zero-phase, order ``filter_order``, ``cutoff_hz``; default
        min(10 Hz, 0.2 × the sample rate)) or ``"savgol"`` (order ``filter_order``, half
        window ``savgol_half_window`` samples).
      trim: samples dropped at each end after filtering (default: 2 × sample rate / cutoff
        + 2 for the Butterworth filter, none beyond the Savitzky–Golay window).
      heldout: fraction of the log (its end) kept for validation, in [0, 0.9); ``heldout_log``:
        validate on a second log instead (then all of ``log`` is fitted).
      rank_tolerance: a base-parameter combination counts as excited by the log when the
        column-scaled base regressor's singular value along it exceeds this fraction of the
        largest.
      downsample: keep every k-th sample after filtering.
      parallel_filter: with the Butterworth filter, fit the regressor low-passed as the
        torque is (Gautier's parallel filtering), so that the filtered equations hold
        exactly for the linear-in-parameters model, also where the friction columns
        (``tanh(q̇/v)``) jump at a velocity reversal and the low-passed torque does not. On
        the UR5 test log it halves the friction and damping biases (opt-in for now;
        docs/identification.md).
      true_params, true_offsets: the true values (tests, simulated logs): adds
        ``base_param_max_rel_error`` and ``excited_base_param_max_rel_error`` to the metrics.
      physical: run the physically consistent fit (else ``params`` are the WLS base values
        spread onto the full parameters, which need not be realizable).
      physical_steps, prior_weight: of :func:`dynamo.identify.physically_consistent_fit`.
      share_threshold: a base parameter is "excited" when it carries at least this fraction
        of some joint's RMS torque (for the error metrics).
      min_speed: fit only the equations of joints moving at least this fast (rad/s or m/s; one
        number or one per joint) at that sample: near zero speed real friction (stiction, a soft constraint such as
        MuJoCo's) is not the smooth model's ``tanh(q̇/v_f)``. Validation uses every sample.

    Raises:
      InputError: one line naming the column or row (missing joints, NaN, time not
        increasing, implausible units, too few samples, a log that does not excite).
    """
    import jax

    from dynamo._identify import least_squares

    jax.config.update("jax_enable_x64", True)
    system = load_robot(system)
    tree = _tree(system)
    fit = _check_fit(fit)
    if not 0 <= heldout < 0.9:
        raise InputError(f"heldout must be a fraction in [0, 0.9), got {heldout!r}")
    if int(downsample) < 1:
        raise InputError(f"downsample must be a positive integer, got {downsample!r}")
    opts = dict(
        filter=filter,
        cutoff_hz=cutoff_hz,
        filter_order=int(filter_order),
        savgol_half_window=int(savgol_half_window),
        trim=trim,
        downsample=int(downsample),
    )
    data = read_log(log, system.q_names, tree.joint_types)
    pre = _preprocess(data, **opts)
    where = data["where"]
    names, mask, prior = _columns(system, fit)
    n = system.n_dof
    N = pre["t"].size
    if heldout_log is not None:
        held = _preprocess(read_log(heldout_log, system.q_names, tree.joint_types), **opts)
        train = slice(0, N)
        hq = {k: held[k] for k in ("t", "q", "qd", "qdd", "tau", "tau_raw")}
    else:
        n_held = int(round(heldout * N))
        train = slice(0, N - n_held)
        hq = {k: pre[k][N - n_held :] for k in ("t", "q", "qd", "qdd", "tau", "tau_raw")}
    n_train = train.stop - train.start
    p_fit = int(mask.sum())
    need = int(np.ceil(10 * p_fit / n))
    if n_train < need:
        raise InputError(
            f"{where}: {n_train} samples to fit after filtering, trimming and holding out (rows "
            f"{pre['report']['trimmed_each_end']}..), too few for {p_fit} parameters: need at least "
            f"{need} (10 equations per parameter)"
        )
    parallel_filter = bool(parallel_filter and pre["full"]["low"] is not None)  # Butterworth only
    if parallel_filter:
        # the regressor filtered as the torque was (Gautier's parallel filtering): τ_f = low(Y) π
        # holds exactly for the linear-in-π model, also across the friction columns' jumps at
        # velocity reversals, which the low-passed torque smooths and tanh(q̇_f) does not
        full = pre["full"]
        Nf = full["q"].shape[0]
        Yfull = regressor_rows(system, full["q"], full["qd"], full["qdd"])
        cols = Yfull.shape[1]
        Yfull = full["low"](Yfull.reshape(Nf, n * cols)).reshape(Nf, n, cols)
        Y_all = Yfull[full["keep"]][train].reshape(-1, cols)
    else:
        Y_all = regressor_rows(system, pre["q"][train], pre["qd"][train], pre["qdd"][train])
    try:
        speed = np.broadcast_to(np.asarray(min_speed, float), (n,))
    except ValueError:
        raise InputError(f"min_speed must be one number or {n} (one per joint), got {min_speed!r}") from None
    rows = (np.abs(pre["qd"][train]) >= speed[None, :]).reshape(-1)
    Y, tau = Y_all[rows], pre["tau"][train].reshape(-1)[rows]
    tau_fit = tau - Y[:, ~mask] @ prior[~mask]
    base = structural_base(system, fit, seed=seed)
    idx = np.flatnonzero(mask)
    Yf = Y[:, idx]
    YI = Yf[:, base.independent]
    norms = np.linalg.norm(YI, axis=0)
    if np.any(norms == 0):
        zero = [base.base_names[i] for i in np.flatnonzero(norms == 0)]
        why = " or slower than min_speed" if np.any(speed > 0) else ""
        raise InputError(
            f"{where} does not excite base parameter(s) {', '.join(zero[:6])} at all (zero regressor "
            f"columns: a joint that never moves{why}?); move those joints, or fit fewer terms"
        )
    Ys = YI / norms
    s = np.linalg.svd(Ys, compute_uv=False)
    if s[-1] < rank_tolerance * s[0]:
        raise InputError(_not_excited_message(Ys, base.base_names, rank_tolerance, where))
    condition = float(s[0] / s[-1])
    ols = least_squares(YI, tau_fit)
    resid = np.zeros(n_train * n)
    resid[rows] = YI @ np.asarray(ols.estimate) - tau_fit
    counts = np.maximum(rows.reshape(n_train, n).sum(axis=0), 1)
    sigma2 = np.maximum(np.sum(resid.reshape(n_train, n) ** 2, axis=0) / counts, 1e-30)
    w = np.tile(1.0 / sigma2, n_train)[rows]
    wls = least_squares(YI, tau_fit, w)
    beta = np.asarray(wls.estimate)
    # filtered residuals are correlated over ~fs/fc samples: the white-noise standard errors
    # of least_squares are inflated by sqrt(1 + 2 Σ_k ρ_k) (residual autocorrelation)
    resid_w = np.zeros(n_train * n)
    resid_w[rows] = YI @ beta - tau_fit
    inflation = _correlation_inflation(resid_w.reshape(n_train, n))
    # the full parameters: the base values on the independent columns, the file's on the dependent ones
    pi_fit0 = prior[idx].copy()
    pi_fit0[base.independent] = beta - base.K @ prior[idx][base.dependent]
    pi0 = prior.copy()
    pi0[idx] = pi_fit0
    info = {}
    if physical:
        pi_full, info = _physical_fit(system, Y, tau, w, mask, prior, pi0, physical_steps, prior_weight)
    else:
        pi_full = pi0
    p_spec = len(system.identification.names)
    params = dict(system.params)
    params.update({nm: float(v) for nm, v in zip(names[:p_spec], pi_full[:p_spec])})
    offsets = {j: float(v) for j, v in zip(system.q_names, pi_full[p_spec:])}
    # validation
    Yh = regressor_rows(system, hq["q"], hq["qd"], hq["qdd"])
    pred = (Yh @ pi_full).reshape(-1, n)
    pred_base = (Yh[:, idx][:, base.independent] @ beta + Yh[:, ~mask] @ prior[~mask]).reshape(-1, n)
    train_pred = (Y_all @ pi_full).reshape(n_train, n)
    q_names = system.q_names
    metrics = {
        "robot": system.name,
        "fit": list(fit),
        "n_params": p_fit,
        "n_base_params": int(base.rank),
        "condition_number": condition,
        "heldout_samples": int(hq["t"].size),
        "training_samples": int(n_train),
        "heldout_torque_rel_rmse": _rel_rmse(hq["tau_raw"], pred, q_names),
        "heldout_torque_rel_rmse_filtered": _rel_rmse(hq["tau"], pred, q_names),
        "heldout_torque_rel_rmse_base": _rel_rmse(hq["tau_raw"], pred_base, q_names),
        "training_torque_rel_rmse": _rel_rmse(pre["tau_raw"][train], train_pred, q_names),
        "residual_std_per_joint": {j: float(v) for j, v in zip(q_names, np.sqrt(sigma2))},
        "standard_error_inflation": float(inflation),
        "fitted_equations": int(rows.sum()),
        "min_speed": speed.tolist(),
        "parallel_filter": parallel_filter,
        "unidentifiable": list(base.unidentifiable),
        "preprocessing": pre["report"],
        "physical_fit": info,
    }
    true_beta = None
    if true_params is not None:
        tp = dict(system.params)
        tp.update({k: float(v) for k, v in true_params.items()})
        to = dict(true_offsets or {})
        pi_true = np.array([tp[nm] if nm in tp else float(to.get(nm.rsplit("/", 1)[0], 0.0)) for nm in names])
        true_beta = base.project(pi_true[idx])
        contrib = np.abs(Yh[:, idx][:, base.independent] * true_beta[None, :]).reshape(-1, n, len(beta))
        tau_rms = np.sqrt(np.mean(hq["tau"] ** 2, axis=0))
        share = (np.sqrt(np.mean(contrib**2, axis=0)) / tau_rms[:, None]).max(axis=0)
        big = np.abs(true_beta) > 1e-9 * max(np.abs(true_beta).max(), 1e-300)
        rel = np.abs(beta - true_beta) / np.where(big, np.abs(true_beta), 1.0)
        excited = big & (share >= share_threshold)
        metrics.update(
            base_param_max_rel_error=float(rel[big].max()) if big.any() else 0.0,
            excited_base_param_max_rel_error=float(rel[excited].max()) if excited.any() else 0.0,
            n_excited_base_params=int(excited.sum()),
            base_param_rel_errors={nm: float(r) for nm, r in zip(base.base_names, rel)},
            base_param_torque_share={nm: float(x) for nm, x in zip(base.base_names, share)},
        )
    return LogIdentification(
        system=system,
        fit=fit,
        base_names=base.base_names,
        base_combinations=base.combinations(),
        base_values=beta,
        standard_errors=np.asarray(wls.standard_error) * np.sqrt(inflation),
        ols_values=np.asarray(ols.estimate),
        ols_standard_errors=np.asarray(ols.standard_error) * np.sqrt(inflation),
        params=params,
        offsets=offsets,
        metrics=metrics,
        heldout={"t": hq["t"], "tau_measured": hq["tau_raw"], "tau_predicted": pred, "tau_predicted_base": pred_base},
        true_base_values=true_beta,
    )


def _physical_fit(system, Y, tau, w, mask, prior, pi0, steps, prior_weight):
    """The full parameters through the spec's physical map (fitted columns; the others fixed
    at the file's values; offsets unconstrained), on the QR-compressed weighted equations."""
    import jax.numpy as jnp

    spec = system.identification
    p_spec = len(spec.names)
    sw = np.sqrt(w)
    Q, R = np.linalg.qr(Y * sw[:, None])
    b = Q.T @ (tau * sw)
    params0 = dict(system.params)
    params0.update({nm: float(v) for nm, v in zip(spec.names, pi0[:p_spec])})
    run, to_pi = _physical_program(system, tuple(bool(x) for x in mask), int(steps), float(prior_weight))
    rel = lambda pi: float(np.linalg.norm(R @ pi - b) / max(np.linalg.norm(b), 1e-300))  # noqa: E731
    # three starts: the WLS estimate made realizable, the file's values, the file's inertials
    # with the WLS joint terms and offsets; the best one is run
    mixed = dict(system.params)
    mixed.update({nm: float(v) for nm, v in zip(spec.names, pi0[:p_spec]) if nm.rsplit("/", 1)[-1] in _JOINT_TERM})
    starts = []
    for k, values in enumerate((params0, dict(system.params), mixed)):
        th = np.concatenate(
            [np.asarray(spec.physical_inverse(values)), np.zeros(len(pi0) - p_spec) if k == 1 else pi0[p_spec:]]
        )
        pi_start = np.asarray(to_pi(jnp.asarray(th), jnp.asarray(prior)))
        starts.append((rel(pi_start) if np.all(np.isfinite(pi_start)) else np.inf, th, pi_start))
    start_rel, theta0, pi_start = min(starts, key=lambda x: x[0])
    _, pi, history = run(jnp.asarray(R), jnp.asarray(b), jnp.asarray(prior), jnp.asarray(theta0))
    pi = np.asarray(pi)
    fit_rel = rel(pi) if np.all(np.isfinite(pi)) else np.inf
    info = {
        "steps": int(steps),
        "final_objective": float(np.asarray(history)[-1]),
        "start": ("WLS estimate", "file values", "file inertials, WLS joint terms")[
            [x[1] is theta0 for x in starts].index(True)
        ],
        "start_residual_rel": start_rel,
    }
    if not fit_rel <= start_rel:  # Adam diverged (a badly excited log): keep the start
        pi, fit_rel = pi_start, start_rel
        info["warning"] = "the physically consistent fit did not improve on its start; params are its start"
    ls = np.linalg.lstsq(R, b, rcond=None)[0]
    info.update(weighted_residual_rel=fit_rel, unconstrained_weighted_residual_rel=rel(ls))
    return pi, info


@per_model(16)
def _physical_program(system, mask, steps, prior_weight):
    import jax
    import jax.numpy as jnp
    import optax

    from dynamo._identify import physically_consistent_fit

    spec = system.identification
    p_spec = len(spec.names)
    m = jnp.asarray(np.array(mask))
    frozen = {k: jnp.asarray(v, float) for k, v in system.params.items()}
    schedule = optax.cosine_decay_schedule(0.02, steps, alpha=1e-3)

    def run(R, b, fixed, theta0):
        def to_params(theta):
            pi = jnp.concatenate([spec.physical(theta[:p_spec], frozen), theta[p_spec:]])
            return jnp.where(m, pi, fixed)

        return physically_consistent_fit(
            R, b, to_params, theta0, prior=fixed, prior_weight=prior_weight, steps=steps, learning_rate=schedule
        )

    def to_pi(theta, fixed):
        return jnp.where(m, jnp.concatenate([spec.physical(theta[:p_spec], frozen), theta[p_spec:]]), fixed)

    return jax.jit(run), jax.jit(to_pi)


# ---------------------------------------------------------------------------------------
# excitation
# ---------------------------------------------------------------------------------------


def _file_velocity_limits(system) -> np.ndarray:
    """``(n,)`` the URDF's ``<limit velocity>`` per joint (nan where none)."""
    import xml.etree.ElementTree as ET

    out = np.full(system.n_dof, np.nan)
    source = getattr(system.chain, "source", None)
    if source is None or source[0] != "urdf":
        return out
    root = ET.fromstring(source[1])
    index = {j: k for k, j in enumerate(system.q_names)}
    for el in root.findall("joint"):
        lim = el.find("limit")
        if el.get("name") in index and lim is not None and lim.get("velocity") is not None:
            try:
                v = float(lim.get("velocity"))
            except ValueError:
                continue
            if v > 0:
                out[index[el.get("name")]] = v
    return out


def _per_joint(value, n, what) -> Optional[np.ndarray]:
    if value is None:
        return None
    a = np.broadcast_to(np.asarray(value, float), (n,)).copy() if np.ndim(value) == 0 or len(value) == n else None
    if a is None:
        raise InputError(f"{what} must be one number or {n} numbers (one per joint), got {value!r}")
    return a


def excite(
    system,
    *,
    harmonics: int = 5,
    base_frequency: float = 0.1,
    periods: int = 1,
    rate: float = 500.0,
    q_min=None,
    q_max=None,
    qd_max=None,
    qdd_max=None,
    margin: float = 0.1,
    fit: Sequence[str] = FIT_TERMS,
    steps: int = 200,
    grid: int = 200,
    seed: int = 0,
) -> Dict[str, Any]:
    """An optimized finite Fourier excitation trajectory (Swevers et al.) within limits.

    ``q_j(t) = q0_j + Σ_k a_jk/(ωk) sin(ωkt) − b_jk/(ωk) cos(ωkt)`` (:func:`dynamo.identify.fourier_trajectory`),
    at rest at t = 0 and at the end of each period (q̇ = q̈ = 0 there by construction), so it can be
    sent to a robot from standstill at ``q(0)``. The coefficients minimize the condition number of
    the column-scaled base regressor (:func:`structural_base` of ``fit``) on ``grid`` points of a
    period, with optax Adam (``steps``); each joint's series is scaled down to satisfy its limits
    exactly: positions ``[q_min, q_max]`` (default the file's limits shrunk by ``margin`` of the
    range; ±π where there are none), speed ``qd_max`` (default the URDF's velocity limit, 2 rad/s or
    0.5 m/s where none) and acceleration ``qdd_max`` (default 3 × qd_max per second).

    Returns ``{"t" (T,), "q", "qd", "qdd" (T, n), "condition_number", "condition_number_initial",
    "limits": {...}, "coeffs", "q_offset", "omega"}``.
    """
    import jax
    import jax.numpy as jnp
    import optax

    from dynamo._identify import fourier_trajectory, stacked_regressor

    jax.config.update("jax_enable_x64", True)
    system = load_robot(system)
    tree = _tree(system)
    n = system.n_dof
    rev = np.array([t == "revolute" for t in tree.joint_types])
    lo = np.where(np.isfinite(tree.ranges[:, 0]), tree.ranges[:, 0], np.where(rev, -np.pi, -0.5))
    hi = np.where(np.isfinite(tree.ranges[:, 1]), tree.ranges[:, 1], np.where(rev, np.pi, 0.5))
    span = hi - lo
    lo, hi = lo + margin * span, hi - margin * span
    lo = lo if q_min is None else _per_joint(q_min, n, "q_min")
    hi = hi if q_max is None else _per_joint(q_max, n, "q_max")
    if np.any(hi <= lo):
        raise InputError(
            f"the position limits are empty for joint(s) "
            f"{', '.join(j for j, a, b in zip(system.q_names, lo, hi) if b <= a)}"
        )
    vfile = _file_velocity_limits(system)
    vmax = (
        np.where(np.isfinite(vfile), vfile, np.where(rev, 2.0, 0.5))
        if qd_max is None
        else _per_joint(qd_max, n, "qd_max")
    )
    amax = 3.0 * vmax if qdd_max is None else _per_joint(qdd_max, n, "qdd_max")
    if np.any(vmax <= 0) or np.any(amax <= 0):
        raise InputError("qd_max and qdd_max must be positive")
    if harmonics < 2:
        raise InputError(f"harmonics must be at least 2 (rest at t = 0 takes two), got {harmonics}")
    fit = _check_fit(fit)
    base = structural_base(system, fit, seed=seed)
    _, mask, _ = _columns(system, fit)
    cols = jnp.asarray(np.flatnonzero(mask)[base.independent])
    omega = 2 * np.pi * base_frequency
    K = harmonics
    k = np.arange(1, K + 1, dtype=float)
    t_grid = jnp.linspace(0.0, 1.0 / base_frequency, grid, endpoint=False)
    t_check = jnp.linspace(0.0, 1.0 / base_frequency, 20 * grid, endpoint=False)
    mid, half = jnp.asarray(0.5 * (lo + hi)), jnp.asarray(0.5 * (hi - lo))
    vmax_j, amax_j = jnp.asarray(vmax), jnp.asarray(amax)
    scale_cols = _velocity_scale(system)

    def coefficients(free):
        """(2, n, K) with Σ a_k = 0 (q̇(0) = 0) and Σ k b_k = 0 (q̈(0) = 0), and q(0) = q0:
        the constant term is chosen so (the offset is the box's middle)."""
        a = jnp.concatenate([free[0], -jnp.sum(free[0], axis=1, keepdims=True)], axis=1)
        b = jnp.concatenate([free[1], -jnp.sum(free[1] * k[:-1], axis=1, keepdims=True) / K], axis=1)
        return jnp.stack([a, b])

    def feasible(free, t):
        c = coefficients(free)
        q, qd, qdd = fourier_trajectory(c, mid, omega, t)
        dev = jnp.max(jnp.abs(q - mid), axis=0)
        s = jnp.minimum(
            1.0,
            jnp.min(
                jnp.stack([half / dev, vmax_j / jnp.max(jnp.abs(qd), axis=0), amax_j / jnp.max(jnp.abs(qdd), axis=0)]),
                axis=0,
            ),
        )
        return c * s[None, :, None]

    pad_rows = grid * n

    def log_cond(free):
        c = feasible(free, t_check)
        q, qd, qdd = fourier_trajectory(c, mid, omega, t_grid)
        Y = stacked_regressor(system, q, qd, qdd)
        Y = jnp.concatenate([Y, jnp.tile(jnp.eye(n), (grid, 1))], axis=1)[:pad_rows][:, cols]
        Y = Y / jnp.linalg.norm(Y, axis=0)
        sv = jnp.linalg.svd(Y, compute_uv=False)
        return jnp.log(sv[0] / sv[-1])

    key = jax.random.PRNGKey(seed)
    free0 = jax.random.normal(key, (2, n, K - 1)) * jnp.asarray(scale_cols)[None, :, None]
    opt = optax.adam(0.05)

    run = jax.jit(lambda free: minimize(log_cond, free, opt, steps))

    cols_np = np.asarray(cols)

    def condition(c):  # with the compiled regressor of from_log (no gradient program)
        q, qd, qdd = (np.asarray(x) for x in fourier_trajectory(c, mid, omega, t_grid))
        Y = regressor_rows(system, q, qd, qdd)[:, cols_np]
        sv = np.linalg.svd(Y / np.linalg.norm(Y, axis=0), compute_uv=False)
        return float(sv[0] / sv[-1])

    cond0 = condition(feasible(free0, t_check))
    free, hist = run(free0) if steps > 0 else (free0, jnp.zeros(0))
    free = jnp.where(jnp.isfinite(free), free, free0)
    c = feasible(free, t_check)
    cond = condition(c)
    T = int(round(periods * rate / base_frequency))
    t = np.arange(T + 1) / rate
    # exact feasibility on the output grid too (a finer check than the optimizer's)
    q, qd, qdd = (np.asarray(x) for x in fourier_trajectory(c, mid, omega, jnp.asarray(t)))
    s = np.minimum(
        1.0,
        np.min(
            np.stack(
                [
                    np.asarray(half) / np.max(np.abs(q - np.asarray(mid)), axis=0),
                    vmax / np.max(np.abs(qd), axis=0),
                    amax / np.max(np.abs(qdd), axis=0),
                ]
            ),
            axis=0,
        ),
    )
    c = np.asarray(c) * s[None, :, None]
    q, qd, qdd = (np.asarray(x) for x in fourier_trajectory(jnp.asarray(c), mid, omega, jnp.asarray(t)))
    return {
        "t": t,
        "q": q,
        "qd": qd,
        "qdd": qdd,
        "condition_number": cond,
        "condition_number_initial": cond0,
        "history": np.asarray(hist),
        "coeffs": c,
        "q_offset": np.asarray(mid),
        "omega": omega,
        "q_names": system.q_names,
        "n_base_params": int(base.rank),
        "limits": {"q_min": lo.tolist(), "q_max": hi.tolist(), "qd_max": vmax.tolist(), "qdd_max": amax.tolist()},
    }


def write_trajectory_csv(path: str, traj: Mapping[str, Any], derivatives: bool = False) -> str:
    """Write ``t, q_<joint>...`` (and ``qd_``/``qdd_`` with ``derivatives``) as CSV, atomically."""
    names = list(traj["q_names"])
    header = ["t"] + [f"q_{j}" for j in names]
    cols = [np.asarray(traj["t"])[:, None], np.asarray(traj["q"])]
    if derivatives:
        header += [f"qd_{j}" for j in names] + [f"qdd_{j}" for j in names]
        cols += [np.asarray(traj["qd"]), np.asarray(traj["qdd"])]
    _write_csv(path, header, np.concatenate(cols, axis=1))
    return path


def _write_csv(path: str, header, data) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    tmp = os.path.join(folder, f".{os.path.basename(path)}.incomplete")
    with open(tmp, "w") as f:
        f.write(",".join(header) + "\n")
        np.savetxt(f, data, delimiter=",", fmt="%.17g")
    os.replace(tmp, path)


def write_log_csv(path: str, t, q, tau, q_names, qd=None, qdd=None) -> str:
    """Write a log in :func:`from_log`'s format (CSV, atomically)."""
    header = ["t"] + [f"q_{j}" for j in q_names] + [f"tau_{j}" for j in q_names]
    cols = [np.asarray(t)[:, None], np.asarray(q), np.asarray(tau)]
    for prefix, a in (("qd", qd), ("qdd", qdd)):
        if a is not None:
            header += [f"{prefix}_{j}" for j in q_names]
            cols.append(np.asarray(a))
    _write_csv(path, header, np.concatenate(cols, axis=1))
    return path


def metrics_json(result: LogIdentification) -> str:
    from dynamo.experiments._results import to_jsonable

    return json.dumps(to_jsonable(result.metrics), indent=2, sort_keys=True)
