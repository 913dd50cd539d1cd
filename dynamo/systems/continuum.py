r"""Planar extensible 3-section continuum robot, the paper's model (Tatlicioglu, Walker &
Dawson 2006, OCTARM; ``shared/seeds/000_c420a06b798e511f.txt``), ``q = (d1, d2, d3, κ1,
κ2, κ3)``: section lengths (m) and section curvatures (1/m), the paper's eq 24 order.

The Lagrangian is the paper's kinetic energy of slices (eqs 3–27), integrated along the
backbone by Gauss–Legendre quadrature; the printed closed form M (Appendix A) is NOT used
(it lives in ``dynamo.published.continuum`` and is the oracle of the tests).

The model, as the paper writes it
---------------------------------
*Slice kinematics (eqs 3, 6).* Eq 3 gives the frame at arc length σ the tangent angle
``σ κ(σ)``; eq 6 then integrates it with the curvature of the slice, so the slice at σ
sits at the end of a single arc of curvature κ(σ) and length σ that starts at the base:

    t(σ) = (cos σκ(σ), sin σκ(σ)),     P(σ) = (σ sinc(σκ), σ² κ cosc(σκ))     (x, z)

(``κ(σ) = κ_i`` on section i, Property 1; positive κ bends towards +z). This is the
position the printed integrand eq 17 is built on (published module, SUSPECT S3).

*Slice velocity (eqs 9–12, Mochiyama–Suzuki).* Every element dξ of the backbone below σ
is a prismatic joint along ``t(ξ)`` with rate ``l̇(ξ)`` and a revolute joint about −y
through ``P(ξ)`` with rate ``κ̇(ξ)`` (the extended axis matrix Ā of eq 10); the twist of
eq 11 moves the slice at σ with

    v(σ) = ∫_0^σ [ l̇(ξ) t(ξ) + κ̇(ξ) J (P(σ) − P(ξ)) ] dξ,    J(x, z) = (−z, x),

and eq 20 sets ``l̇(ξ) = ḋ_i`` and ``κ̇(ξ) = κ̇_i`` on section i.

*Mass (Properties 2–3, eqs 13–15).* Centre of mass on the backbone, line density
``m/d`` (m the total mass, d = d1 + d2 + d3). The slice inertia of eq 14 has only an
x-x entry while the slice turns about y, so the radius r drops out and eq 12 reduces to

    K = ∫_0^d  (m / 2d) |v(σ)|²  dσ,        L = K  (no potential, Property 4).

*Quadrature.* Outer integral: ``N_NODES`` Gauss–Legendre nodes per section (the integrand
is smooth on each section, not across boundaries). Inner integral: for a full section
below σ, the same nodes (``∫ t dξ`` and ``∫ P dξ`` per section); over the partial section
``[s_{i-1}, σ]``, the nodes mapped onto that interval. ``N_NODES = 10`` gives ≤ 1e-12
relative error of K: measured worst 9e-15 over 1000 states of :func:`sample_q`
(d_i ∈ [0.1, 0.4] m, |κ_i| ≤ 10 1/m) against 40 nodes (8 nodes: 4e-14, 6 nodes: 2.5e-9);
tests/test_continuum.py checks it.

*Zero curvature.* ``sin(sκ)/κ`` and ``(1 − cos sκ)/κ`` are written as ``s·sinc(sκ)`` and
``s²κ·cosc(sκ)`` (``dynamo._core.series``), so L is analytic in κ: values and derivatives
of every order are finite and accurate at κ = 0 and near it.

Units — the paper's convention (SUSPECT S1)
-------------------------------------------
In eq 12 the internal variable l is an extension PER UNIT LENGTH (l̇ a strain rate,
1/s), but eq 20 inserts the section's length rate ḋ_i (m/s). This system keeps the
paper's convention, because it must reproduce the printed M and V: the d-rows of M carry
one extra length (M_dd in kg·m², M_dκ in kg·m³, M_κκ in kg·m⁴), so ``½ q̇ᵀMq̇`` is in joule
only for the curvature block, and τ_d (the generalized force of a length) comes out in
N·m² rather than N. Physically, the paper's L is the kinetic energy (J) of its slice
model driven by strain rates ε̇_i = ḋ_i, i.e. with the consistent rate ε̇_i = ḋ_i/d_i,

    L_paper(q, q̇) = T(q, D q̇),    D = diag(d1, d2, d3, 1, 1, 1),    M_paper = D M_T D,

with T the energy-consistent form. Besides the units, the paper's slice positions are
not the derivative-consistent positions of one continuous backbone (S2, S3: the tangent
angle jumps at section boundaries and P(σ) ignores the curvature of the earlier
sections), so ``v(σ)`` is not ``dP(σ)/dt``. For a physically consistent model use
``"continuum_cc"`` (dynamo/systems/continuum_cc.py), which has the same API and params.

Parameters (SI, NOT from the paper: Section 5 publishes no mass)
----------------------------------------------------------------
``m`` = 1.0 kg, the total mass (key as in the published module). The cross-section
radius r of eq 14 provably drops out of the planar kinetic energy and is not a parameter.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core.series import cosc, sinc
from dynamo.systems._system import IdentificationSpec, System

Array = jax.Array

__all__ = [
    "PARAMS",
    "UNITS",
    "N_NODES",
    "D_RANGE",
    "KAPPA_MAX",
    "Q_NAMES",
    "gauss_legendre_unit",
    "arc",
    "kinetic_energy",
    "lagrangian",
    "mochiyama_suzuki_velocities",
    "slice_velocities",
    "backbone",
    "slice_positions",
    "sample_q",
    "IDENTIFICATION",
    "SYSTEM",
]

#: Default parameters, SI. NOT from the paper (it publishes no mass): a 1 kg robot.
PARAMS = {"m": 1.0}
UNITS = {"m": "kg"}

#: Gauss–Legendre nodes per section (outer and inner integrals); ≤ 1e-12 relative error
#: of K on the sampled domain (see the module docstring).
N_NODES = 10

#: Sampling domain of :func:`sample_q` (not from the paper; OCTARM-like sizes).
D_RANGE = (0.1, 0.4)  # m, each section length
KAPPA_MAX = 10.0  # 1/m, |κ_i| (a bend of up to 4 rad per section)

Q_NAMES = ("d1", "d2", "d3", "kappa1", "kappa2", "kappa3")


def gauss_legendre_unit(n: int, dtype=jnp.float64):
    """Gauss–Legendre nodes and weights on [0, 1], each ``(n,)``."""
    x, w = np.polynomial.legendre.leggauss(int(n))
    return jnp.asarray(0.5 * (x + 1.0), dtype), jnp.asarray(0.5 * w, dtype)


def arc(s: Array, kappa: Array) -> Array:
    """End point ``(x, z)`` of a planar arc of length s and curvature κ from the origin,
    tangent +x at the start: ``(sin(sκ)/κ, (1 − cos sκ)/κ)``, smooth through κ = 0.

    Shapes: broadcastable ``s`` (m), ``kappa`` (1/m) → ``(*shape, 2)`` (m).
    """
    x = s * kappa
    return jnp.stack([s * sinc(x), s * x * cosc(x)], axis=-1)


def _tangent(angle):
    return jnp.stack([jnp.cos(angle), jnp.sin(angle)], axis=-1)


def _perp(v):
    """J v: rotation of planar vectors ``(..., 2)`` by +90° (the cross product with −y)."""
    return jnp.stack([-v[..., 1], v[..., 0]], axis=-1)


def _sections(q):
    d, k = q[:3], q[3:]
    starts = jnp.concatenate([jnp.zeros(1, q.dtype), jnp.cumsum(d)[:2]])
    return d, k, starts


def section_values(x, s):
    """Section-wise values ``x (3,)`` shaped to broadcast against ``s (3, ...)``."""
    return x.reshape((3,) + (1,) * (s.ndim - 1))


def mochiyama_suzuki_velocities(d, tangent_fn, point_fn, strain_rate, turn_rate, n_nodes):
    """Slice velocities ``v(σ) = ∫_0^σ [ε̇(ξ) t(ξ) + ω(ξ) J (p(σ) − p(ξ))] dξ`` (eq 12's
    linear part: each element dξ below σ is a prismatic joint along t(ξ) at rate ε̇ and a
    revolute joint about −y through p(ξ) at rate ω), by nested Gauss–Legendre quadrature.

    Args:
      d: ``(3,)`` section lengths (m).
      tangent_fn, point_fn: ``s (3, ...) ↦ (3, ..., 2)``, the unit tangent and the position
        (m) at local arc length s ∈ [0, d_i] of section i (axis 0).
      strain_rate, turn_rate: ``(3,)`` ε̇ and ω, constant on each section.
      n_nodes: Gauss–Legendre nodes per section (outer) and per sub-interval (inner).

    Returns ``(v, weights)``: ``v (3, n, 2)`` at the outer nodes σ_a (local arc u_a d_i)
    and their weights ``(3, n)`` (m): ``∫_0^d f(σ) dσ ≈ Σ weights · f(σ_a)``.
    """
    u, w = gauss_legendre_unit(n_nodes, d.dtype)
    below = jnp.tril(jnp.ones((3, 3), d.dtype), -1)  # below[i, j] = 1 if section j < i
    s_nodes = u[None, :] * d[:, None]  # (3, n): local arc of the nodes of every section
    P_sigma = point_fn(s_nodes)  # (3, n, 2): positions of the slices σ_a
    # Full sections j below σ: ∫ t_j dξ, ∫ p_j dξ (p(σ) is constant in ξ).
    int_t = jnp.einsum("n,jnc->jc", w, tangent_fn(s_nodes)) * d[:, None]  # (3, 2)
    int_P = jnp.einsum("n,jnc->jc", w, P_sigma) * d[:, None]  # (3, 2)
    v = (below @ (strain_rate[:, None] * int_t))[:, None, :]
    v = v + (below @ (turn_rate * d))[:, None, None] * _perp(P_sigma)
    v = v - _perp(below @ (turn_rate[:, None] * int_P))[:, None, :]
    # Partial section [s_{i-1}, σ_a]: inner nodes at local arc u_b (u_a d_i).
    xi = s_nodes[:, :, None] * u[None, None, :]  # (3, n_a, n_b)
    wb = s_nodes[:, :, None] * w[None, None, :]
    v = v + strain_rate[:, None, None] * jnp.einsum("iab,iabc->iac", wb, tangent_fn(xi))
    rel = P_sigma[:, :, None, :] - point_fn(xi)  # p(σ_a) − p(ξ_ab)
    v = v + turn_rate[:, None, None] * _perp(jnp.einsum("iab,iabc->iac", wb, rel))
    return v, w[None, :] * d[:, None]


def slice_velocities(q: Array, qd: Array, n_nodes: int = N_NODES):
    """The paper's slice velocities at the outer quadrature nodes, ``((3, n, 2), (3, n))``.

    Eq 3/6/17 kinematics (the slice at global σ on section i: tangent angle σκ_i, position
    ``arc(σ, κ_i)`` from the base) and eq 20 rates ``ε̇ = ḋ_i``, ``ω = κ̇_i`` (S1: ḋ_i used
    as a strain rate). See :func:`mochiyama_suzuki_velocities`.
    """
    d, k, starts = _sections(q)

    def tangent_fn(s):
        return _tangent((section_values(starts, s) + s) * section_values(k, s))

    def point_fn(s):
        return arc(section_values(starts, s) + s, section_values(k, s))

    return mochiyama_suzuki_velocities(d, tangent_fn, point_fn, qd[:3], qd[3:], n_nodes)


def kinetic_energy(q: Array, qd: Array, params, n_nodes: int = N_NODES) -> Array:
    """The paper's K = ∫_0^d (m/2d)|v(σ)|² dσ (eqs 12–25), by Gauss–Legendre quadrature.

    Shapes: ``q, qd: (6,)`` → scalar. Units: paper's convention (see module docstring, S1).
    """
    v, wts = slice_velocities(q, qd, n_nodes)
    total_length = jnp.sum(q[:3])
    return 0.5 * params["m"] / total_length * jnp.sum(wts * jnp.sum(v * v, axis=-1))


def lagrangian(q: Array, qd: Array, params) -> Array:
    """L = K (eq 26; no potential energy, Property 4). ``q, qd: (6,)`` → scalar."""
    return kinetic_energy(q, qd, params)


def backbone(q: Array, n_per_section: int = 32) -> Array:
    """The paper's backbone curve eq 6 (with eq 3 and Property 1) for drawing, ``(3n, 2)`` m.

    ``p(σ) = ∫_0^σ (cos ηκ(η), sin ηκ(η)) dη`` integrated piecewise: continuous, but its
    tangent angle ``σκ(σ)`` jumps at the section boundaries (SUSPECT S2). Section i is
    sampled at ``n_per_section`` equally spaced σ, end points included.
    """
    d, k, starts = _sections(q)
    t = jnp.linspace(0.0, 1.0, n_per_section, dtype=q.dtype)

    def piece(lo, hi, kappa):  # ∫_lo^hi (cos ηκ, sin ηκ) dη = F(hi) − F(lo)
        return arc(hi, kappa) - arc(lo, kappa)

    pts = []
    base = jnp.zeros(2, q.dtype)
    for i in range(3):
        sig = starts[i] + t * d[i]
        pts.append(base + piece(starts[i], sig, k[i]))
        base = base + piece(starts[i], starts[i] + d[i], k[i])
    return jnp.concatenate(pts, axis=0)


def slice_positions(q: Array, n_per_section: int = 32) -> Array:
    """Positions P(σ) the paper's velocities are built on (eq 17, S3), ``(3n, 2)`` m.

    The slice at σ on section i at the end of one arc of curvature κ_i and length σ from the
    base; discontinuous at the section boundaries.
    """
    d, k, starts = _sections(q)
    t = jnp.linspace(0.0, 1.0, n_per_section, dtype=q.dtype)
    return jnp.concatenate([arc(starts[i] + t * d[i], k[i]) for i in range(3)], axis=0)


def sample_q(key, shape=()) -> Array:
    """Configurations of the sampled domain, ``(*shape, 6)``: ``d_i ~ U(D_RANGE)`` m,
    ``κ_i ~ U(−KAPPA_MAX, KAPPA_MAX)`` 1/m (κ = 0 is allowed: the model is smooth there)."""
    kd, kk = jax.random.split(key)
    shape = tuple(shape)
    d = jax.random.uniform(kd, shape + (3,), minval=D_RANGE[0], maxval=D_RANGE[1])
    k = jax.random.uniform(kk, shape + (3,), minval=-KAPPA_MAX, maxval=KAPPA_MAX)
    return jnp.concatenate([d, k], axis=-1)


# Identification. L = m K̂(q, q̇) with K̂ the energy per unit mass, so τ = m τ̂(q, q̇, q̈):
# π = (m,), one base parameter, identifiable from any motion (q̇ or q̈ ≠ 0). Nothing else
# can be identified: there is no potential energy (a robot at rest has τ = 0 for every
# m), the mass distribution is fixed by Property 3 (uniform line density m/d: there are
# no per-section masses to identify) and the cross-section radius r drops out of the
# planar energy. Physically consistent: m = exp(θ) > 0.
IDENTIFICATION = IdentificationSpec.from_names(
    ("m",),
    physical=lambda theta, params: jnp.exp(theta),
    physical_inverse=lambda params: jnp.log(jnp.asarray([params["m"]], float)),
    note="pi = (m,): tau = m * tau_hat(q, qd, qdd), rank 1; no potential energy (static data "
    "identify nothing); uniform line density m/d (no per-section masses); the section "
    "radius r drops out of the planar energy; m = exp(theta) > 0",
)


SYSTEM = System(
    name="continuum",
    q_names=Q_NAMES,
    lagrangian=lagrangian,
    params=PARAMS,
    param_units=UNITS,
    positive_params=("m",),
    description="planar extensible 3-section continuum robot (Tatlicioglu et al. 2006), paper's model",
    sample_q=sample_q,
    identification=IDENTIFICATION,
)
