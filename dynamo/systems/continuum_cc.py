r"""Planar extensible 3-section continuum robot with piecewise-constant-curvature (PCC)
kinematics: the physically consistent variant of ``"continuum"`` (issue §5).

Same coordinates ``q = (d1, d2, d3, κ1, κ2, κ3)`` (m, 1/m), same parameter ``m`` (total
mass, kg; default 1.0 kg, NOT from the paper) and the same mass model as the paper
(centre of mass on the backbone, line density ``m/d``, Properties 2–3), but:

* Kinematics: the standard PCC backbone (e.g. Jones & Walker 2006). The tangent angle is
  continuous and accumulates, ``φ(σ) = Σ_{j<i} κ_j d_j + κ_i (σ − s_{i-1})`` on section
  i, and the position is the exact integral of the tangent:
  ``p(σ) = p(s_{i-1}) + R(φ_{i-1}) arc(σ − s_{i-1}, κ_i)``.
* Velocities: each section stretches uniformly, so a material point keeps its fraction
  ``u ∈ [0, 1]`` of its section (σ = s_{i-1} + u d_i); its velocity is the time derivative
  of its position. It is computed with the paper's Mochiyama–Suzuki slice integral
  (shared with ``"continuum"``) with consistent rates: strain rate ``ε̇_i = ḋ_i/d_i`` (not
  ḋ_i, S1) and element turn rate ``ω_i = κ̇_i + κ_i ε̇_i``; the tests check that this equals
  ``∂p(q, i, u)/∂q · q̇`` (a ``jax.jvp`` of :func:`point`) to 1e-13.
* Energy: ``T = ∫_0^d (m/2d)|v(σ)|² dσ = Σ_i (m d_i/d) ∫_0^1 ½|v_i(u)|² du`` in joule;
  M is in kg (d-d), kg·m (d-κ), kg·m² (κ-κ), τ_d in N and τ_κ in N·m² (= J per unit
  curvature). L = T (no potential energy, Property 4).

Mass model caveat (the paper's Property 3 kept on purpose, for the same parameters): the
line density is uniform at every instant, so when the sections extend unequally, mass is
redistributed between sections (section i holds m d_i/d). L is still a valid,
configuration-dependent-inertia Lagrangian; energy is conserved when unforced.

Quadrature: the same nested Gauss–Legendre rule as ``"continuum"``, ``N_NODES_CC = 10``
nodes; ≤ 1e-12 relative error of T (measured: worst 6e-15 against 40 nodes over 1000
sampled states; 8 nodes: 1.6e-13, 6 nodes: 6e-9; see the tests).
Zero curvature: the arcs use ``dynamo._core.series`` (analytic in κ, safe at κ = 0).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from dynamo.systems._system import System
from dynamo.systems.continuum import (
    IDENTIFICATION,
    PARAMS,
    Q_NAMES,
    UNITS,
    section_values,
    arc,
    mochiyama_suzuki_velocities,
    sample_q,
)

Array = jax.Array

__all__ = ["N_NODES_CC", "point", "slice_velocities", "kinetic_energy", "lagrangian", "backbone", "SYSTEM"]

#: Gauss–Legendre nodes in u per section (≤ 1e-12 relative error of T, see docstring).
N_NODES_CC = 10


def _rotate(angle, v):
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def point(q: Array, u: Array) -> Array:
    """PCC positions of the material points at fractions ``u`` ``(n,)`` of every section.

    Returns ``(3, n, 2)`` (x, z) in m; base at the origin, base tangent +x, positive κ
    bends towards +z. All sections at once (exclusive cumulative sums of the section end
    angles and end points).
    """
    d, k = q[:3], q[3:]
    bend = k * d  # total angle of each section
    angle_before = jnp.cumsum(bend) - bend  # φ_{i-1} = Σ_{j<i} κ_j d_j
    ends = _rotate(angle_before[:, None], arc(d, k)[:, None, :])[:, 0, :]  # (3, 2)
    base = jnp.cumsum(ends, axis=0) - ends  # p(s_{i-1})
    local = arc(u[None, :] * d[:, None], k[:, None])  # (3, n, 2)
    return base[:, None, :] + _rotate(angle_before[:, None], local)


def _section_frames(q):
    """Start angle φ_{i-1} ``(3,)`` and start point p(s_{i-1}) ``(3, 2)`` of each section."""
    d, k = q[:3], q[3:]
    bend = k * d
    angle_before = jnp.cumsum(bend) - bend  # φ_{i-1} = Σ_{j<i} κ_j d_j
    ends = _rotate(angle_before[:, None], arc(d, k)[:, None, :])[:, 0, :]
    return angle_before, jnp.cumsum(ends, axis=0) - ends


def slice_velocities(q: Array, qd: Array, n_nodes: int = N_NODES_CC):
    """PCC slice velocities at the outer quadrature nodes, ``((3, n, 2), (3, n))``.

    The Mochiyama–Suzuki integral with consistent definitions: PCC tangent and position,
    strain rate ``ε̇_i = ḋ_i/d_i`` (uniform stretch) and element turn rate
    ``ω_i = κ̇_i + κ_i ε̇_i`` (an element of length dξ turns by κ dξ, and dξ itself grows).
    This equals the time derivative of :func:`point` at fixed section fractions u (tested).
    """
    d, k = q[:3], q[3:]
    angle_before, base = _section_frames(q)

    def tangent_fn(s):
        angle = section_values(angle_before, s) + section_values(k, s) * s
        return jnp.stack([jnp.cos(angle), jnp.sin(angle)], axis=-1)

    def point_fn(s):
        local = arc(s, section_values(k, s))
        b = base.reshape((3,) + (1,) * (s.ndim - 1) + (2,))
        return b + _rotate(section_values(angle_before, s), local)

    strain_rate = qd[:3] / d
    turn_rate = qd[3:] + k * strain_rate
    return mochiyama_suzuki_velocities(d, tangent_fn, point_fn, strain_rate, turn_rate, n_nodes)


def kinetic_energy(q: Array, qd: Array, params, n_nodes: int = N_NODES_CC) -> Array:
    """``T = ∫_0^d (m/2d)|v(σ)|² dσ`` (J) by Gauss–Legendre quadrature. ``q, qd: (6,)``."""
    v, wts = slice_velocities(q, qd, n_nodes)
    return 0.5 * params["m"] / jnp.sum(q[:3]) * jnp.sum(wts * jnp.sum(v * v, axis=-1))


def lagrangian(q: Array, qd: Array, params) -> Array:
    """L = T (no potential). ``q, qd: (6,)`` → scalar (J)."""
    return kinetic_energy(q, qd, params)


def backbone(q: Array, n_per_section: int = 32) -> Array:
    """The PCC backbone for drawing, ``(3n, 2)`` m (continuous tangent)."""
    u = jnp.linspace(0.0, 1.0, n_per_section, dtype=q.dtype)
    return point(q, u).reshape(-1, 2)


SYSTEM = System(
    name="continuum_cc",
    q_names=Q_NAMES,
    lagrangian=lagrangian,
    params=PARAMS,
    param_units=UNITS,
    positive_params=("m",),
    description="planar extensible 3-section continuum robot, PCC kinematics, energy in J",
    sample_q=sample_q,
    identification=IDENTIFICATION,  # the same π = (m,): T is m times the energy per unit mass
)
