"""The thesis's inverse kinematics of the GOLD C-Arm (Friedman 2008, Chapter 3), in JAX.

Method (Figures 3.1, 3.5, 3.6), implemented from the text:

1. For a trial rail position d1 the other joints follow in closed form from
   ``(B_2 T)⁻¹ T_D = 2_W T`` (eqs 3.2, 3.4): θ2 from (3.4h) (two roots, 3.5a/b), C5 from
   (3.4g), then
   * S5 ≠ 0 (Section 3.1.1, Table 3.1): θ6 (3.7), θ3 + θ4 (3.9) for either sign of S5,
     θ3 (3.10), θ4 (3.11), θ5 (3.12/3.13): four candidates;
   * S5 = 0 (Section 3.1.2, Table 3.2): θ5 ∈ {0, π} (3.14), θ4 from the triangle of
     frames {3}, {4}, {6} (3.15, Appendix B form), θ3 (3.17), θ6 (3.19/3.20 or
     3.22/3.23): four candidates.
2. Candidates outside the joint limits are dropped; the others are scored with the
   error J of eqs 3.24-3.25 (position in mm, ZYZ angles in rad, J = √(Jp² + 10⁴ Jo²)).
3. d1 is searched on the rail: every 10 mm inside the reach bound (3.26), then around up
   to four local minima of J with 21 points at 1, 0.1, 0.01 and 0.001 mm spacing
   (Section 3.2: 201 + 4·4·20 points); solutions with J < 10⁻⁵ at the final d1 values are
   reported (Section 3.1.3).

Deviations (all documented in ``docs/errata.md (C-Arm kinematics)``):
* Both candidate sets (S5 ≠ 0 and S5 = 0) are evaluated at every d1 and J picks the
  best.  Figure 3.1 branches on C5 = ±1 exactly, which is ill-posed in floating point:
  at S5 ≈ 1e-12 the S5 ≠ 0 formulas divide noise by noise.  Where the thesis's test
  would pick one set, the other set has a large J (θ5 forced to 0/π, or θ6 and θ3 + θ4
  undetermined), so the choice agrees with the thesis wherever its test is well posed.
* Angles are wrapped into [−π, π) before the joint-limit test (the thesis's limits are
  ±180° for θ2, θ5, θ6; θ4 = θ34 − θ3 can leave that interval).
* (3.16b) and (3.24b) are used in corrected form (printed forms are wrong; see errata).
* θ5 in the S5 ≠ 0 set uses (3.13) when |C6| ≥ |S6| and (3.12) otherwise (the thesis
  uses 3.12 only when C6 = 0 exactly).

Units: the API is SI (T_D translation in m, d1 in m); J, Jp are in the thesis's mm
(``J_MM_PER_M`` conversion), Jo in rad.  All functions take one target; ``solve_batch``
maps over a batch.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from dynamo.errors import InputError
from dynamo.systems import carm_kinematics as ck

Array = jax.Array

__all__ = [
    "MM_PER_M",
    "J_THRESHOLD",
    "ThesisIKResult",
    "wrap_angle",
    "closed_form_candidates",
    "thesis_error",
    "solve_at_d1",
    "solve",
    "solve_batch",
    "VALIDATION_VALUES",
    "RECTANGLE_CORNERS_MM",
    "validation_joint_points",
    "rectangle_trajectory",
]

MM_PER_M = 1000.0
#: Acceptance threshold of Section 3.1.3 ("J < 10^-5", thesis units).
J_THRESHOLD = 1e-5
#: Orientation weight of eq 3.25c (rad² -> mm²: "a radius of 100 mm").
ORIENTATION_WEIGHT = 1e4
#: |sin β_D| below which the pose counts as β ∈ {0, π} for eq 3.24.
BETA_DEGENERATE_TOL = 1e-10
#: Candidate-set labels (column of ``closed_form_candidates``): Table 3.1 rows 1-4,
#: then Table 3.2 rows 1-4.
BRANCH_S5_NONZERO = 0
BRANCH_S5_ZERO = 1
CANDIDATE_BRANCH = (0, 0, 0, 0, 1, 1, 1, 1)


class ThesisIKResult(NamedTuple):
    """Result of :func:`solve` for one target (add a leading batch axis for ``solve_batch``).

    q: (K, 8, 6) candidates at the K ≤ 4 refined d1 values (Tables 3.1 and 3.2 order).
    J, Jp, Jo: (K, 8) total error (mm-equivalent), position error (mm), orientation
      error (rad) of eq 3.25; ``inf`` for candidates outside the joint limits and for
      unused minima.
    accepted: (K, 8) J < J_THRESHOLD (the solutions the thesis reports).
    best_q: (6,) the candidate with the smallest J.  best_J: its J.
    best_branch: 0 (S5 ≠ 0 set) or 1 (S5 = 0 set) of best_q.
    success: any accepted.  reachable: the reach bound (3.26) admits some d1 on the rail.
    n_solutions: number of distinct accepted solutions (joint vectors differing by
      more than 1e-6 in some coordinate).
    """

    q: Array
    J: Array
    Jp: Array
    Jo: Array
    accepted: Array
    best_q: Array
    best_J: Array
    best_branch: Array
    success: Array
    reachable: Array
    n_solutions: Array


def wrap_angle(x: Array) -> Array:
    """Wrap angles into [−π, π)."""
    return jnp.mod(x + jnp.pi, 2.0 * jnp.pi) - jnp.pi


def closed_form_candidates(d1: Array, T_D: Array, params) -> Array:
    """The eight closed-form joint vectors at rail position ``d1`` (m): ``(8, 6)``.

    Rows 0-3: Table 3.1 (S5 ≠ 0) solutions 1-4 = (θ2a, +), (θ2b, +), (θ2a, −), (θ2b, −)
    for the sign of S5.  Rows 4-7: Table 3.2 (S5 = 0) solutions 1-4 = (θ2a, θ4a),
    (θ2b, θ4a), (θ2a, θ4b), (θ2b, θ4b).  GOLD signs throughout.  Angles wrapped into
    [−π, π); no joint-limit test here.
    """
    L1, L2 = params["L1"], params["L2"]
    R = T_D[:3, :3]
    Px, Py, Pz = T_D[0, 3], T_D[1, 3], T_D[2, 3]
    R11, R12, R13 = R[0, 0], R[0, 1], R[0, 2]
    R21, R22, R23 = R[1, 0], R[1, 1], R[1, 2]
    R31, R32, R33 = R[2, 0], R[2, 1], R[2, 2]
    dz = Pz - d1

    th2 = jnp.stack([jnp.arctan2(-dz, -Px), jnp.arctan2(dz, Px)])  # (3.5a), (3.5b)
    S2, C2 = jnp.sin(th2), jnp.cos(th2)
    u = C2 * Px + S2 * dz  # right side of (3.4d)
    C5 = -S2 * R13 + C2 * R33  # (3.4g)

    # --- S5 != 0 (Section 3.1.1); sigma = sign(S5): +1 -> "p", -1 -> "n"
    sigma = jnp.array([1.0, 1.0, -1.0, -1.0], dtype=u.dtype)
    k2 = jnp.array([0, 1, 0, 1])  # which theta2 root (a, b, a, b) -- Table 3.1
    s2, c2, uu, c5 = S2[k2], C2[k2], u[k2], C5[k2]
    e6s = -s2 * R12 + c2 * R32  # S5 S6, from (3.4f)
    e6c = s2 * R11 - c2 * R31  # S5 C6, from (3.4e)
    th6 = jnp.arctan2(sigma * e6s, sigma * e6c)  # (3.7a/b)
    th34 = jnp.arctan2(sigma * (c2 * R13 + s2 * R33), sigma * (-R23))  # (3.9a/b)
    S34, C34 = jnp.sin(th34), jnp.cos(th34)
    th3 = jnp.arctan2(uu - C34 * L2, S34 * L2 - Py)  # (3.10)
    th4 = th34 - th3  # (3.11)
    C6, S6 = jnp.cos(th6), jnp.sin(th6)
    use_c6 = jnp.abs(C6) >= jnp.abs(S6)
    S5 = jnp.where(use_c6, e6c / jnp.where(use_c6, C6, 1.0), e6s / jnp.where(use_c6, 1.0, S6))
    th5 = jnp.arctan2(S5, c5)  # (3.13) / (3.12)
    q_a = jnp.stack([jnp.full_like(th3, d1), th2[k2], th3, th4, th5, th6], axis=1)

    # --- S5 = 0 (Section 3.1.2)
    r2 = Px**2 + Py**2 + dz**2
    s4 = jnp.clip((L1**2 + L2**2 - r2) / (2.0 * L1 * L2), -1.0, 1.0)
    th4a = jnp.arcsin(s4)  # (3.15a) / (B.1)
    th4_pair = jnp.stack([th4a, jnp.pi - th4a])  # (3.15b)
    k2z = jnp.array([0, 1, 0, 1])  # Table 3.2: theta2 a, b, a, b
    k4z = jnp.array([0, 0, 1, 1])  #           theta4 a, a, b, b
    t4 = th4_pair[k4z]
    S4, C4 = jnp.sin(t4), jnp.cos(t4)
    a = L1 - S4 * L2
    b = C4 * L2
    uz = u[k2z]
    th3z = jnp.arctan2(a * uz + b * Py, -a * Py + b * uz)  # (3.17)
    c5z = C5[k2z]
    th5z = jnp.where(c5z >= 0.0, 0.0, jnp.pi)  # (3.14) with C5 = ±1
    sum346 = jnp.arctan2(R22, -R21)  # (3.19), C5 = +1
    dif346 = jnp.arctan2(R22, R21)  # (3.22), C5 = -1
    th6z = jnp.where(c5z >= 0.0, sum346 - th3z - t4, th3z + t4 - dif346)  # (3.20) / (3.23)
    q_b = jnp.stack([jnp.full_like(th3z, d1), th2[k2z], th3z, t4, th5z, th6z], axis=1)

    q = jnp.concatenate([q_a, q_b], axis=0)
    return q.at[:, 1:].set(wrap_angle(q[:, 1:]))


def thesis_error(T: Array, T_D: Array):
    """Error of eqs 3.24-3.25 between an achieved pose ``T`` and the desired ``T_D``.

    Positions in m are converted to mm (the thesis's unit); (α, β, γ) are the ZYZ angles
    of eq 2.6.  Differences larger than π are offset by 2π.  If sin β_D = 0
    (|sin β_D| < BETA_DEGENERATE_TOL) only α + γ (β = 0) or γ − α (β = π) is defined;
    as eq 3.24 intends, α is set to α_D for both poses and γ of each pose is taken from
    eq 2.6g with that α: γ = atan2(T21, T22) − α_D T33 (this is also where eq 3.24b's
    printed sign goes wrong; see the errata).  Reading α, γ of a computed pose through
    eq 2.6d/f instead would turn rounding noise in T13, T23, T31, T32 (~1e-16) into O(1)
    angle "errors".
    Returns ``(J, Jp [mm], Jo [rad])`` scalars.
    """
    dp = (T[:3, 3] - T_D[:3, 3]) * MM_PER_M
    Jp = jnp.sqrt(jnp.sum(dp * dp))
    e, eD = ck.euler_zyz(T), ck.euler_zyz(T_D)
    degenerate = jnp.abs(jnp.sin(eD[1])) < BETA_DEGENERATE_TOL
    alpha = jnp.where(degenerate, eD[0], e[0])
    gamma = jnp.where(degenerate, jnp.arctan2(T[1, 0], T[1, 1]) - eD[0] * T[2, 2], e[2])
    gamma_D = jnp.where(degenerate, jnp.arctan2(T_D[1, 0], T_D[1, 1]) - eD[0] * T_D[2, 2], eD[2])
    d = wrap_angle(jnp.stack([alpha - eD[0], e[1] - eD[1], gamma - gamma_D]))
    Jo = jnp.sqrt(jnp.sum(d * d))
    J = jnp.sqrt(Jp**2 + ORIENTATION_WEIGHT * Jo**2)
    return J, Jp, Jo


def solve_at_d1(d1: Array, T_D: Array, params):
    """Candidates at ``d1`` with their errors: ``q (8, 6)``, ``J, Jp, Jo (8,)``.

    Candidates outside the joint limits (Section 2.2.1) get J = Jp = Jo = inf.
    """
    q = closed_form_candidates(d1, T_D, params)
    T = jax.vmap(lambda x: ck.forward_kinematics(x, params))(q)
    J, Jp, Jo = jax.vmap(thesis_error, in_axes=(0, None))(T, T_D)
    ok = ck.within_limits(q, atol=1e-12)
    inf = jnp.inf
    return q, jnp.where(ok, J, inf), jnp.where(ok, Jp, inf), jnp.where(ok, Jo, inf)


def _best_J_at(d1s, T_D, params, in_range):
    """min over candidates of J at each d1 in ``d1s`` (n,), masked by ``in_range``."""
    J = jax.vmap(lambda d: solve_at_d1(d, T_D, params)[1])(d1s)
    return jnp.where(in_range, jnp.min(J, axis=1), jnp.inf)


def _solve_impl(T_D, params, n_minima, coarse_step, refine_steps, half_width, d1_resolution):
    L1, L2 = params["L1"], params["L2"]
    d1_lo, d1_hi = float(ck.JOINT_LOWER[0]), float(ck.JOINT_UPPER[0])
    Px, Py, Pz = T_D[0, 3], T_D[1, 3], T_D[2, 3]
    reach2 = (L1 + L2) ** 2 - Px**2 - Py**2
    reachable_any = reach2 >= 0.0
    half = jnp.sqrt(jnp.maximum(reach2, 0.0))
    lo_r, hi_r = Pz - half, Pz + half  # (3.26)
    reachable = reachable_any & (hi_r >= d1_lo) & (lo_r <= d1_hi)

    # Coarse sweep: multiples of coarse_step along the whole rail, masked by (3.26).
    n_coarse = int(round((d1_hi - d1_lo) / coarse_step)) + 1
    grid = d1_lo + coarse_step * jnp.arange(n_coarse, dtype=T_D.dtype)
    in_range = reachable & (grid >= lo_r - 1e-12) & (grid <= hi_r + 1e-12)
    Jg = _best_J_at(grid, T_D, params, in_range)
    pad = jnp.concatenate([jnp.array([jnp.inf]), Jg, jnp.array([jnp.inf])])
    is_min = jnp.isfinite(Jg) & (Jg <= pad[:-2]) & (Jg <= pad[2:])
    score = jnp.where(is_min, Jg, jnp.inf)
    order = jnp.argsort(score)[:n_minima]
    centers = grid[order]
    live = jnp.isfinite(score[order])

    # Refinement around each minimum: 2*half_width+1 points per level.
    offsets = jnp.arange(-half_width, half_width + 1, dtype=T_D.dtype)

    def refine(center):
        for step in refine_steps:
            d = center + step * offsets
            on_rail = (d >= d1_lo) & (d <= d1_hi)
            Jd = _best_J_at(d, T_D, params, on_rail)
            center = d[jnp.argmin(Jd)]
        return center

    centers = jax.vmap(refine)(centers)
    if d1_resolution is not None:
        centers = jnp.clip(jnp.round(centers / d1_resolution) * d1_resolution, d1_lo, d1_hi)
    q, J, Jp, Jo = jax.vmap(lambda d: solve_at_d1(d, T_D, params))(centers)
    dead = ~live[:, None]
    J, Jp, Jo = (jnp.where(dead, jnp.inf, x) for x in (J, Jp, Jo))
    accepted = J < J_THRESHOLD

    flat = jnp.argmin(J.reshape(-1))
    best_q = q.reshape(-1, 6)[flat]
    best_J = J.reshape(-1)[flat]
    best_branch = jnp.asarray(CANDIDATE_BRANCH)[flat % 8]

    # Distinct accepted solutions (the same solution may come from two minima).
    qf, af = q.reshape(-1, 6), accepted.reshape(-1)
    diff = jnp.abs(qf[:, None, :] - qf[None, :, :])
    diff = diff.at[..., 1:].set(jnp.abs(wrap_angle(diff[..., 1:])))
    same = jnp.all(diff < 1e-6, axis=-1) & af[None, :] & af[:, None]
    idx = jnp.arange(qf.shape[0])
    first = ~jnp.any(same & (idx[None, :] < idx[:, None]), axis=1)
    n_solutions = jnp.sum(af & first)
    return ThesisIKResult(
        q, J, Jp, Jo, accepted, best_q, best_J, best_branch, jnp.any(accepted), reachable, n_solutions
    )


_STATIC = ("n_minima", "coarse_step", "refine_steps", "half_width", "d1_resolution")
_solve_jit = jax.jit(_solve_impl, static_argnames=_STATIC)


def _check(T_D):
    T_D = jnp.asarray(T_D)
    if T_D.shape[-2:] != (4, 4):
        raise InputError(f"target pose must have shape (..., 4, 4), got {T_D.shape}")
    return T_D


def _params(params):
    return {k: jnp.asarray(params[k], float) for k in ("L1", "L2")}


def solve(
    T_D: Array,
    params,
    *,
    n_minima: int = 4,
    coarse_step: float = 0.010,
    refine_steps=(1e-3, 1e-4, 1e-5, 1e-6),
    half_width: int = 10,
    d1_resolution: float | None = None,
) -> ThesisIKResult:
    """Thesis IK for one desired wrist pose ``T_D (4, 4)`` (translation in m).

    Args:
      n_minima: local minima of the coarse sweep that are refined (thesis: 4).
      coarse_step: spacing of the sweep along the rail, m (thesis: 10 mm).
      refine_steps: spacings of the refinement levels, m (thesis: 1, 0.1, 0.01 and
        0.001 mm).
      half_width: points on either side of the centre per level (thesis: 10).
      d1_resolution: if given, round the final d1 to this multiple (m) and re-solve
        (thesis: the rail's 0.01 mm); default: keep 0.001 mm precision.
    """
    return _solve_jit(
        _check(T_D),
        _params(params),
        n_minima=int(n_minima),
        coarse_step=float(coarse_step),
        refine_steps=tuple(float(s) for s in refine_steps),
        half_width=int(half_width),
        d1_resolution=d1_resolution,
    )


@functools.partial(jax.jit, static_argnames=("batch_size", "options"))
def _solve_batch_jit(T_D, params, batch_size, options):
    return jax.lax.map(lambda T: _solve_impl(T, params, **dict(options)), T_D, batch_size=batch_size)


def solve_batch(
    T_D: Array,
    params,
    *,
    chunk: int = 1024,
    batch_size: int = 64,
    n_minima: int = 4,
    coarse_step: float = 0.010,
    refine_steps=(1e-3, 1e-4, 1e-5, 1e-6),
    half_width: int = 10,
    d1_resolution: float | None = None,
) -> ThesisIKResult:
    """:func:`solve` for a batch ``T_D (B, 4, 4)``; fields gain a leading axis ``B``.

    Targets go through one compiled program in chunks of ``chunk`` (the last one padded),
    ``batch_size`` of them vmapped together inside it to bound memory.  The chunk size is
    ``min(chunk, B rounded up to batch_size)``, so equal-sized batches reuse one compilation.
    """
    T_D = _check(T_D)
    if T_D.ndim != 3:
        raise InputError(f"solve_batch expects (B, 4, 4) targets, got {T_D.shape}")
    options = (
        ("coarse_step", float(coarse_step)),
        ("d1_resolution", d1_resolution),
        ("half_width", int(half_width)),
        ("n_minima", int(n_minima)),
        ("refine_steps", tuple(float(s) for s in refine_steps)),
    )
    B = T_D.shape[0]
    size = min(int(chunk), -(-B // batch_size) * batch_size)
    n_chunks = -(-B // size)
    pad = n_chunks * size - B
    T_all = jnp.concatenate([T_D, jnp.broadcast_to(T_D[:1], (pad, 4, 4))]) if pad else T_D
    p = _params(params)
    parts = [
        _solve_batch_jit(T_all[c * size : (c + 1) * size], p, int(min(batch_size, size)), options)
        for c in range(n_chunks)
    ]
    return jax.tree_util.tree_map(lambda *x: jnp.concatenate(x)[:B], *parts)


# ---------------------------------------------------------------------------
# Validation data of Section 3.3
# ---------------------------------------------------------------------------

#: Table 3.3: the joint values combined into the validation points (mm, deg).
VALIDATION_VALUES = {
    "d1_mm": (500.0, 1000.0, 1500.0),
    "theta2_deg": tuple(range(-150, 151, 30)),
    "theta3_deg": (-60.0, -30.0, 0.0, 30.0, 60.0),
    "theta4_deg": (-60.0, -30.0, 0.0, 30.0),
    "theta5_deg": (-120.0, -60.0, 0.0, 60.0, 120.0),
    "theta6_deg": (-60.0, -30.0, 0.0, 30.0, 60.0),
}

#: Table 3.5: corners (mm, base frame) in the order visited (1..8; 8 = 1).  The corner
#: (350, -450, 1250) carries no order number in the print and is not visited.
RECTANGLE_CORNERS_MM = (
    (350.0, -250.0, 1250.0),
    (550.0, -450.0, 1250.0),
    (350.0, -450.0, 750.0),
    (550.0, -250.0, 750.0),
    (350.0, -250.0, 750.0),
    (550.0, -250.0, 1250.0),
    (550.0, -450.0, 750.0),
    (350.0, -250.0, 1250.0),
)


def validation_joint_points():
    """The 15,900 validation joint vectors of Section 3.3.1, ``(15900, 6)`` (m, rad).

    All 16,500 combinations of Table 3.3 except the 600 with C2 = 0 and S5 = 0
    (θ2 = ±90°, θ5 = 0°), "where an infinite number of solutions exist".
    """
    import itertools

    import numpy as np

    v = VALIDATION_VALUES
    rows = []
    for d1, t2, t3, t4, t5, t6 in itertools.product(
        v["d1_mm"], v["theta2_deg"], v["theta3_deg"], v["theta4_deg"], v["theta5_deg"], v["theta6_deg"]
    ):
        if abs(t2) == 90 and t5 == 0:
            continue
        rows.append([d1 / MM_PER_M] + [math.radians(t) for t in (t2, t3, t4, t5, t6)])
    return np.array(rows)


def rectangle_trajectory(params, points_per_segment: int = 10):
    """Targets of the trajectory validation (Section 3.3.2), ``(K, 4, 4)`` (m).

    Straight lines between consecutive corners of Table 3.5, ``points_per_segment``
    equal intervals each ("ten points were calculated between subsequent corner
    points"; read as 10 intervals -> 7 x 10 + 1 = 71 poses), orientation held at that
    of the zero pose.
    """
    import numpy as np

    corners = np.array(RECTANGLE_CORNERS_MM) / MM_PER_M
    s = np.linspace(0.0, 1.0, points_per_segment + 1)[:-1]
    pts = [a + (b - a) * si for a, b in zip(corners[:-1], corners[1:]) for si in s] + [corners[-1]]
    R0 = np.asarray(ck.forward_kinematics(jnp.zeros(6), params))[:3, :3]
    T = np.tile(np.eye(4), (len(pts), 1, 1))
    T[:, :3, :3] = R0
    T[:, :3, 3] = np.array(pts)
    return T
