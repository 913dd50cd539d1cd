"""Experiment ``carm_torques``: joint torques of the C-Arm along the thesis's validation trajectory.

The wrist moves through the corners of the rectangle of Table 3.5 in the printed order
(1 → 8) on straight lines, at the constant orientation of the zero pose (Section 3.3.2).
Each of the 7 segments takes ``duration_s / 7`` and is rest-to-rest with the quintic time
scaling ``s(τ) = 10τ³ − 15τ⁴ + 6τ⁵`` (zero velocity and acceleration at every corner).

Joint trajectory: the start is solved with dynamo's batched IK (``dynamo._ik.solve_ik``,
seeded at the zero pose); the rest follows by continuation (Newton steps on the pose error
with the Jacobian of ``carm_kinematics``, from sample to sample, so the branch never
jumps). Velocities and accelerations are exact, not finite differences:
``q̇ = J⁻¹ (ṗ; 0)``, ``q̈ = J⁻¹ ((p̈; 0) − J̇ q̇)``. The thesis's own IK
(``carm_ik.solve_batch``) is solved at the trajectory's calculated points (the corners and
``points_between`` points between them) as a cross-check.

Torques ``τ = M q̈ + C q̇ + G`` by dynamo's inverse dynamics (N for the rail joint d1,
N m for θ2..θ6), split into the gravity part ``G(q)`` and the rest.

Config (TOML)::

    experiment = "carm_torques"
    system = "carm"
    duration_s = 14.0              # whole trajectory (7 segments of equal duration)
    samples_per_segment = 200
    points_between = 10            # the thesis's calculated points between corners
    thesis_ik_check = true
    corners_mm = [[350, -250, 1250], ...]   # in visiting order (default: Table 3.5)
    [params]                       # overrides of the published parameters (SI)

Writes ``metrics.json``, ``max_torques.md`` (the table), ``trajectory.npz``,
``torques.png``, ``joints.png``. ``trajectory.npz`` (N samples): ``t (N,)`` s; ``q, qd, qdd
(N, 6)``; ``u (N, 6)`` the joint torques τ (N for d1, N m for θ2..θ6; ``tau`` is the same
array, its older name); ``gravity (N, 6)`` the part G(q); ``p (N, 3)`` the wrist position, m.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core import engine
from dynamo._core.kinematics import vee
from dynamo.errors import ConfigError
from dynamo.experiments._config import Field, resolve_system, validate
from dynamo.systems import carm_kinematics

#: Table 3.5: the rectangle's corners (mm, base frame) in the order visited (1, 2, ..., 8).
TABLE_3_5_ORDERED_MM = (
    (350.0, -250.0, 1250.0),
    (550.0, -450.0, 1250.0),
    (350.0, -450.0, 750.0),
    (550.0, -250.0, 750.0),
    (350.0, -250.0, 750.0),
    (550.0, -250.0, 1250.0),
    (550.0, -450.0, 750.0),
    (350.0, -250.0, 1250.0),
)

SCHEMA = {
    "experiment": Field(str, doc="experiment kind", choices=("carm_torques",)),
    "name": Field(str, "", "free-form run name"),
    "system": Field(str, "carm", "must be 'carm'", choices=("carm",)),
    "duration_s": Field(float, 14.0, "duration of the whole trajectory, s", positive=True),
    "samples_per_segment": Field(int, 200, "time samples per segment", positive=True),
    "points_between": Field(int, 10, "calculated points between corners (IK cross-check)", positive=True),
    "thesis_ik_check": Field(bool, True, "solve the thesis's IK at the calculated points"),
    "corners_mm": Field(list, [list(c) for c in TABLE_3_5_ORDERED_MM], "corners in visiting order, mm"),
    "params": Field(dict, {}, "parameter overrides, SI", free_table=True),
}


def quintic(tau):
    """Rest-to-rest time scaling ``(s, ds/dτ, d²s/dτ²)`` for τ ∈ [0, 1]."""
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2
    dds = 60 * tau * (1 - tau) * (1 - 2 * tau)
    return s, ds, dds


def task_trajectory(corners_m, duration_s, samples_per_segment):
    """Straight segments between ``corners_m (K, 3)`` (m), each rest-to-rest in ``duration_s/(K−1)``.

    Returns ``t (N,)`` s, ``p, pd, pdd (N, 3)`` (m, m/s, m/s²), N = (K−1)·samples + 1.
    """
    corners = np.asarray(corners_m, float)
    n_seg = len(corners) - 1
    T = duration_s / n_seg
    tau = np.linspace(0.0, 1.0, samples_per_segment + 1)
    s, ds, dds = quintic(tau)
    ts, ps, vs, accs = [], [], [], []
    for k in range(n_seg):
        a, b = corners[k], corners[k + 1]
        keep = slice(None) if k == 0 else slice(1, None)  # corners shared by two segments once
        ts.append((k + tau[keep]) * T)
        ps.append(a + s[keep, None] * (b - a))
        vs.append(ds[keep, None] * (b - a) / T)
        accs.append(dds[keep, None] * (b - a) / T**2)
    return tuple(np.concatenate(x) for x in (ts, ps, vs, accs))


def _pose_error(q, p_target, R_target, params):
    """``(p − p*, ½ vee(R R*ᵀ − R* Rᵀ))`` in {B}: zero exactly at the target pose. ``(6,)``."""
    T = carm_kinematics.forward_kinematics(q, params)
    E = T[:3, :3] @ R_target.T
    return jnp.concatenate([T[:3, 3] - p_target, 0.5 * vee(E - E.T)])


@functools.partial(jax.jit, static_argnames=("newton_steps",))
def joint_trajectory(q_start, p, pd, pdd, R_target, params, newton_steps=4):
    """Joint positions, velocities and accelerations along a task trajectory (continuation).

    ``q_start (6,)`` solves the first sample; ``p, pd, pdd (N, 3)`` the wrist position and
    its derivatives; the orientation is fixed at ``R_target (3, 3)``. Returns
    ``q, qd, qdd (N, 6)`` and the pose residual ``(N, 6)`` after the Newton steps.
    """

    def newton(q, p_k):
        for _ in range(newton_steps):
            q = q - jnp.linalg.solve(carm_kinematics.jacobian(q, params), _pose_error(q, p_k, R_target, params))
        return q

    def step(q_prev, xs):
        p_k, pd_k, pdd_k = xs
        q = newton(q_prev, p_k)
        J = carm_kinematics.jacobian(q, params)
        twist = jnp.concatenate([pd_k, jnp.zeros(3, q.dtype)])
        qd = jnp.linalg.solve(J, twist)
        Jdot_qd = jax.jvp(lambda x: carm_kinematics.jacobian(x, params), (q,), (qd,))[1] @ qd
        qdd = jnp.linalg.solve(J, jnp.concatenate([pdd_k, jnp.zeros(3, q.dtype)]) - Jdot_qd)
        return q, (q, qd, qdd, _pose_error(q, p_k, R_target, params))

    _, out = jax.lax.scan(step, q_start, (p, pd, pdd))
    return out


@jax.jit
def torques_along(q, qd, qdd, params):
    """``τ = M q̈ + C q̇ + G``, ``G(q)`` and det J along a joint trajectory ``(N, 6)`` each."""
    from dynamo.systems import carm

    L = carm.lagrangian
    tau = jax.vmap(lambda a, b, c: engine.inverse_dynamics(L, a, b, c, params))(q, qd, qdd)
    grav = jax.vmap(lambda a: engine.gravity(L, a, params))(q)
    det = jax.vmap(lambda a: carm_kinematics.jacobian_determinant(a, params))(q)
    return tau, grav, det


def prepare(raw: dict, path: str) -> dict:
    """Validate everything before any work starts."""
    cfg = validate(raw, SCHEMA, path)
    system = resolve_system(cfg["system"], path)
    corners = cfg["corners_mm"]
    if len(corners) < 2 or any(
        not isinstance(c, list)
        or len(c) != 3
        or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in c)
        for c in corners
    ):
        raise ConfigError(f"{path}: 'corners_mm' must list at least 2 points of 3 numbers (mm)")
    unknown = sorted(set(cfg["params"]) - set(system.params))
    if unknown:
        raise ConfigError(f"{path}: unknown key 'params.{unknown[0]}' for system 'carm'")
    for k, v in cfg["params"].items():
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise ConfigError(f"{path}: 'params.{k}' must be a number, got {v!r}")
    params = system.check_params({**system.params, **cfg["params"]})
    return {"config": cfg, "system": system, "params": params}


def solve_start(p0, R, params):
    """IK of the first sample with dynamo's solver, seeded at the zero-pose branch (d1 = Z)."""
    from dynamo._ik import solve_ik

    fk = functools.partial(carm_kinematics.forward_kinematics, params=params)
    target = jnp.eye(4).at[:3, :3].set(R).at[:3, 3].set(p0)[None]
    init = jnp.zeros((1, 1, 6)).at[0, 0, 0].set(p0[2])
    res = solve_ik(
        fk, target, carm_kinematics.JOINT_LOWER, carm_kinematics.JOINT_UPPER, key=jax.random.PRNGKey(0), init=init
    )
    return res


def run(prepared: dict, results, progress: bool = True) -> dict:
    """Compute the joint trajectory and torques; write metrics, table and plots."""
    cfg, system, params = prepared["config"], prepared["system"], prepared["params"]
    params = {k: jnp.asarray(v, jnp.float64) for k, v in params.items()}
    corners = np.asarray(cfg["corners_mm"], float) * 1e-3
    t, p, pd, pdd = task_trajectory(corners, cfg["duration_s"], cfg["samples_per_segment"])
    R = carm_kinematics.forward_kinematics(jnp.zeros(6), params)[:3, :3]  # zero-pose orientation

    start = solve_start(jnp.asarray(p[0]), R, params)
    if not bool(start.success[0]):
        raise ConfigError(f"the first corner {cfg['corners_mm'][0]} mm is not reachable at the zero-pose orientation")
    q, qd, qdd, resid = (np.asarray(x) for x in joint_trajectory(start.q[0], p, pd, pdd, R, params))
    tau, grav, det = (np.asarray(x) for x in torques_along(q, qd, qdd, params))

    # Checks of the trajectory itself: pose residual, limits, derivatives vs finite differences.
    dt = t[1] - t[0]
    # central differences, away from the corners (where the jerk jumps)
    interior = np.ones(len(t), bool)
    interior[:: cfg["samples_per_segment"]] = False
    interior[[0, -1]] = False
    fd_qd = np.gradient(q, t, axis=0)
    fd_qdd = np.gradient(qd, t, axis=0)
    in_limits = bool(np.all(np.asarray(carm_kinematics.within_limits(jnp.asarray(q)))))
    metrics = {
        "system": system.name,
        "duration_s": cfg["duration_s"],
        "n_samples": int(len(t)),
        "time_step_s": float(dt),
        "time_scaling": "quintic rest-to-rest per segment, 7 segments of equal duration",
        "start_ik": {
            "q": np.asarray(start.q[0]),
            "position_error_m": float(start.position_error[0]),
            "orientation_error_rad": float(start.orientation_error[0]),
        },
        "max_position_residual_m": float(np.abs(resid[:, :3]).max()),
        "max_orientation_residual_rad": float(np.abs(resid[:, 3:]).max()),
        "within_joint_limits": in_limits,
        "min_abs_jacobian_determinant_m2": float(np.abs(det).min()),
        "qd_vs_central_difference_max": float(np.abs(fd_qd - qd)[interior].max()),
        "qdd_vs_central_difference_max": float(np.abs(fd_qdd - qdd)[interior].max()),
        "joint_names": list(system.q_names),
        "torque_units": ["N"] + ["N m"] * 5,
        "max_abs_torque": np.abs(tau).max(axis=0),
        "max_abs_gravity_torque": np.abs(grav).max(axis=0),
        "max_abs_dynamic_torque": np.abs(tau - grav).max(axis=0),
        "max_abs_qd": np.abs(qd).max(axis=0),
        "max_abs_qdd": np.abs(qdd).max(axis=0),
        "q_range": [q.min(axis=0), q.max(axis=0)],
    }
    if cfg["thesis_ik_check"]:
        metrics["thesis_ik_check"] = _thesis_ik_check(corners, cfg["points_between"], R, params, t, p, q)

    results.write_json("metrics.json", metrics)
    results.write_text("max_torques.md", max_torque_table(metrics))
    results.write_npz("trajectory.npz", t=t, p=p, q=q, qd=qd, qdd=qdd, u=tau, tau=tau, gravity=grav)
    _plots(results, system, t, q, tau, grav, cfg)
    return metrics


def _thesis_ik_check(corners, points_between, R, params, t, p, q):
    """Thesis IK (carm_ik) at the trajectory's calculated points vs the continuation's branch.

    At each calculated point the continuation's q (Newton-refined from the nearest sample)
    is compared with the closest of the thesis solver's candidates (a pose has several IK
    solutions; the question is whether the continuation's is among them).
    """
    from dynamo.systems import carm_ik

    n_seg = len(corners) - 1
    frac = np.linspace(0.0, 1.0, points_between + 2)[:-1]
    pts = np.asarray(
        [corners[k] + f * (corners[k + 1] - corners[k]) for k in range(n_seg) for f in frac] + [corners[-1]]
    )
    T_D = np.tile(np.eye(4), (len(pts), 1, 1))
    T_D[:, :3, :3] = np.asarray(R)
    T_D[:, :3, 3] = pts
    res = carm_ik.solve_batch(jnp.asarray(T_D), params)
    nearest = np.argmin(np.linalg.norm(p[None, :, :] - pts[:, None, :], axis=-1), axis=1)
    q_here = np.asarray(refine_ik(jnp.asarray(q[nearest]), jnp.asarray(pts), R, params))
    cand = np.asarray(res.q).reshape(len(pts), -1, 6)
    ok = np.isfinite(np.asarray(res.J).reshape(len(pts), -1))
    dist = np.abs(_wrap(cand - q_here[:, None, :])).max(-1)
    closest = np.where(ok, dist, np.inf).min(-1)
    success = np.asarray(res.success)
    return {
        "n_points": int(len(pts)),
        "n_thesis_success": int(success.sum()),
        "max_best_J_mm": float(np.asarray(res.best_J).max()),
        "max_joint_difference_to_closest_thesis_candidate": float(closest[success].max()) if success.any() else None,
    }


@jax.jit
def refine_ik(q0, pts, R, params):
    """Newton on the pose error from ``q0 (B, 6)`` to wrist positions ``pts (B, 3)`` at orientation R."""

    def one(q, p_k):
        for _ in range(6):
            q = q - jnp.linalg.solve(carm_kinematics.jacobian(q, params), _pose_error(q, p_k, R, params))
        return q

    return jax.vmap(one)(q0, pts)


def _wrap(x):
    x = np.array(x, float)
    x[..., 1:] = (x[..., 1:] + np.pi) % (2 * np.pi) - np.pi
    return x


def max_torque_table(metrics) -> str:
    """Markdown table of the maximum |τ| per joint (total, gravity part, dynamic part)."""
    lines = [
        f"Maximum joint torques along the Table 3.5 trajectory ({metrics['duration_s']:g} s, "
        f"quintic rest-to-rest segments)",
        "",
        "| joint | unit | max abs total | max abs gravity G(q) | max abs M qdd + C qd |",
        "|---|---|---|---|---|",
    ]
    for j, name in enumerate(metrics["joint_names"]):
        lines.append(
            f"| {name} | {metrics['torque_units'][j]} | {float(metrics['max_abs_torque'][j]):.4g} | "
            f"{float(metrics['max_abs_gravity_torque'][j]):.4g} | {float(metrics['max_abs_dynamic_torque'][j]):.4g} |"
        )
    return "\n".join(lines) + "\n"


def _plots(results, system, t, q, tau, grav, cfg):
    from dynamo.experiments._results import pyplot

    plt = pyplot()

    n_seg = len(cfg["corners_mm"]) - 1
    corners_t = np.arange(n_seg + 1) * cfg["duration_s"] / n_seg
    units = ["N"] + ["N m"] * 5
    fig, axes = plt.subplots(6, 1, figsize=(8, 11), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(t, tau[:, j], color="C0", lw=1.2, label="total τ")
        ax.plot(t, grav[:, j], color="C1", lw=1, ls="--", label="gravity G(q)")
        for tc in corners_t:
            ax.axvline(tc, color="0.8", lw=0.6, zorder=0)
        ax.set_ylabel(f"{system.q_names[j]} [{units[j]}]")
    axes[0].legend(fontsize=7, loc="upper right")
    axes[0].set_title(f"C-Arm joint torques along the Table 3.5 trajectory ({cfg['duration_s']:g} s)")
    axes[-1].set_xlabel("t [s] (grey: corners)")
    fig.tight_layout()
    results.savefig("torques.png", fig)

    fig, axes = plt.subplots(6, 1, figsize=(8, 9), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(t, q[:, j] if j == 0 else np.degrees(q[:, j]), lw=1.2)
        ax.set_ylabel(f"{system.q_names[j]} [{'m' if j == 0 else 'deg'}]")
    axes[0].set_title("C-Arm joint trajectory (IK continuation)")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    results.savefig("joints.png", fig)
