"""GOLD C-Arm surgical positioning arm (Friedman 2008): the Lagrangian and its rigid bodies.

q = (d1, θ2, θ3, θ4, θ5, θ6), shape ``(6,)``: d1 in m (prismatic rail joint along Z_B),
θ2..θ6 in rad. Parameters: :data:`PARAMS` = ``carm_params.PUBLISHED_PARAMS`` (SI, keyed by
the thesis's symbols ``L1..L5, m1..m6, COM{i}{x,y,z}, I{i}xx..I{i}zz, g``).

The Lagrangian is assembled from the mass properties of Table 2.3 — link i has mass m_i,
centre of mass COM_i and inertia I_i about the origin of its DH frame {i}, in frame-{i}
axes — and the frame poses ``B_i T(q)`` of ``carm_kinematics.link_transforms`` (Table 2.1),
with :func:`dynamo._core.rigid_body.rigid_body_energies` per link:

    L = Σ_i T_i − V_i,   V_i = −m_i g̃·(p_i + R_i COM_i),   g̃ = (0, g, 0) in {B}.

Gravity as in the thesis (eqs 2.27, 2.28): g̃ = [0 9810 0 0]ᵀ mm/s² is the gravitational
ACCELERATION, i.e. gravity pulls along +Y_B (and G = ∂V/∂q = −Σ m_j g̃ᵀ ∂(B_j T)/∂q COM_j).

Product-of-inertia sign convention
----------------------------------
The thesis's ``I_ixy, I_ixz, I_iyz`` (Table 2.3, eq 2.22) are the product INTEGRALS
``+∫xy dm, +∫xz dm, +∫yz dm`` about the frame origin; the inertia TENSOR about the origin
is therefore

    I_tensor = [[ Ixx, −Ixy, −Ixz],
                [−Ixy,  Iyy, −Iyz],
                [−Ixz, −Iyz,  Izz]]      (:func:`inertia_tensor`).

Evidence: (1) eq 2.24 puts ``I_ixy`` unsigned into the pseudo-inertia matrix
H = ∫ r rᵀ dm, whose off-diagonal entries ARE ∫xy dm; every dynamic formula of the thesis
(eqs 2.25–2.27, Appendix A) is built from H. (2) Appendix A (A.2s, A.2t): M55 carries
``−2 I6xy sin 2θ6`` and M56 = ``−I6yz C6 − I6xz S6``, which is uᵀ I_tensor z6 only with
tensor_xy = −I6xy etc. (3) With this sign dynamo's M equals every legible Appendix A entry
to ~1e-15 (``dynamo verify carm``); with the opposite sign the entries differ by up to
4 % of √(M_ii M_jj) (M25 by 46 % of itself). (4) Link 3's inertia is physically possible
only under this convention (central eigenvalues 18743, 75321, 76286 kg mm² vs. −69369,
73193, 166527 with the opposite sign).

Link 1 (erratum CA-3 in docs/errata.md): with the printed GOLD signs and this
convention, Link 1's central inertia (origin inertia minus the parallel-axis term) has a
negative eigenvalue (−102692 kg mm²). Link 1 only translates along Z_B, perpendicular
to gravity, so its COM and inertia enter neither M, nor V, nor G (Appendix A contains
only m1); the Lagrangian keeps the printed values. A physics engine, however, rejects a
non-physical body, so :func:`rigid_body_model` (the MJCF export) flips the sign of I1xy
(the alternative, flipping COM1x, is its mirror image with the same eigenvalues and the
same dynamics); the tests show that the choice leaves M and the bias unchanged.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core import inertia as _inertia
from dynamo._core.rigid_body import rigid_body_energies
from dynamo._core.validation import is_concrete
from dynamo.errors import ParameterError
from dynamo.systems import _kinematics, carm_kinematics
from dynamo.systems._system import IdentificationSpec, System
from dynamo.systems.carm_params import (
    JOINT_LIMITS,
    JOINT_NAMES,
    JOINT_TYPES,
    PARAM_UNITS_SI,
    PUBLISHED_PARAMS,
)

__all__ = [
    "PARAMS",
    "N_LINKS",
    "inertia_tensor",
    "link_mass_properties",
    "lagrangian",
    "sample_q",
    "rigid_body_model",
    "central_inertia_eigenvalues",
    "IDENTIFICATION_NAMES",
    "IDENTIFICATION",
    "SYSTEM",
]

#: Published parameters, SI (Tables 2.2, 2.3, eq 2.28), products of inertia as printed.
PARAMS = dict(PUBLISHED_PARAMS)
N_LINKS = 6
#: Gravity direction in {B}: the thesis's g̃ = (0, 9810, 0) mm/s² points along +Y_B.
GRAVITY_DIRECTION = (0.0, 1.0, 0.0)


def inertia_tensor(p, i: int, dtype=None) -> jax.Array:
    """Inertia tensor of link ``i`` (1..6) about its frame origin, frame-{i} axes, ``(3, 3)`` kg m².

    The printed products are ``+∫xy dm`` etc. (see the module docstring), so the tensor's
    off-diagonal entries are their negatives.
    """
    g = lambda k: jnp.asarray(p[f"I{i}{k}"], dtype)  # noqa: E731
    xx, yy, zz, xy, xz, yz = (g(k) for k in ("xx", "yy", "zz", "xy", "xz", "yz"))
    return jnp.stack(
        [
            jnp.stack([xx, -xy, -xz]),
            jnp.stack([-xy, yy, -yz]),
            jnp.stack([-xz, -yz, zz]),
        ]
    )


def link_mass_properties(p, i: int, dtype=None):
    """``(mass kg, COM (3,) m in frame {i}, inertia tensor (3, 3) kg m² about the origin)``."""
    com = jnp.stack([jnp.asarray(p[f"COM{i}{a}"], dtype) for a in "xyz"])
    return jnp.asarray(p[f"m{i}"], dtype), com, inertia_tensor(p, i, dtype)


def lagrangian(q, qd, p):
    """L = Σ_links T − V (J). ``q, qd: (6,)`` (m, rad; m/s, rad/s); ``p``: :data:`PARAMS` keys."""
    dtype = q.dtype
    gravity_vector = p["g"] * jnp.asarray(GRAVITY_DIRECTION, dtype)
    props = [link_mass_properties(p, i + 1, dtype) for i in range(N_LINKS)]
    masses, coms, inertias = (jnp.stack(x) for x in zip(*props))

    def link_energies(i, mass, com, inertia):
        def pose(q_):
            T = carm_kinematics.link_transforms(q_, p)[i]
            return T[:3, :3], T[:3, 3]

        return rigid_body_energies(pose, q, qd, mass, com, inertia, gravity_vector)

    # vmap over the link index: the chain (which does not depend on i) is traced once,
    # not once per link, which keeps the compiled M, C, G small.
    kinetic, potential = jax.vmap(link_energies)(jnp.arange(N_LINKS), masses, coms, inertias)
    return jnp.sum(kinetic) - jnp.sum(potential)


def sample_q(key, shape=()):
    """Configurations drawn uniformly inside the joint limits of Section 2.2.1, ``(*shape, 6)``."""
    return carm_kinematics.sample_q(key, shape)


# ---------------------------------------------------------------------------
# Rigid-body description (for physics-engine export, dynamo._mjcf)
# ---------------------------------------------------------------------------


def central_inertia_eigenvalues(mass, com, inertia_origin) -> np.ndarray:
    """Eigenvalues (kg m², ascending) of the inertia about the COM: ``I_o − m(‖c‖²I − ccᵀ)``."""
    com = np.asarray(com, float)
    central = np.asarray(inertia_origin, float) - mass * (com @ com * np.eye(3) - np.outer(com, com))
    return np.linalg.eigvalsh(central)


def rigid_body_model(params=None) -> dict:
    """The arm as a serial chain of rigid bodies, for :mod:`dynamo._mjcf` (plain numpy data).

    Returns ``{"name", "gravity" (3,) m/s², "bodies": [...]}``, one body per link, in
    joint order. Body i's frame is the DH frame {i}; at q = 0 it sits at
    ``pos`` (3,) m / ``rot`` (3, 3) relative to its parent's frame (world = {B}); its joint
    moves it along / about its own z axis (modified DH: ``{i-1}_i T(q_i) = {i-1}_i T(0)
    · Trans_z(d1)`` or ``· Rot_z(θ_i)``). ``mass`` kg, ``com`` (3,) m and ``inertia``
    (3, 3) kg m² (tensor about the frame origin, frame axes) are those of the Lagrangian,
    except Link 1's I1xy, whose sign is flipped to make the body physical (erratum CA-3;
    no effect on the dynamics). The placements are read off ``link_transforms`` at q = 0,
    so the chain is the Lagrangian's.
    """
    p = dict(PARAMS if params is None else params)
    p["I1xy"] = -p["I1xy"]  # erratum CA-3: makes Link 1 physical; Link 1 never rotates
    with jax.enable_x64(True):  # an export is float64 whatever the session's default
        p64 = {k: jnp.asarray(v, jnp.float64) for k, v in p.items()}
        T0 = np.asarray(carm_kinematics.link_transforms(jnp.zeros(N_LINKS, jnp.float64), p64), float)
        props = [[np.asarray(x, float) for x in link_mass_properties(p64, i + 1, jnp.float64)] for i in range(N_LINKS)]
    bodies = []
    parent_T = np.eye(4)
    for i in range(N_LINKS):
        rel = np.linalg.solve(parent_T, T0[i])
        mass, com, inertia = props[i]
        name = JOINT_NAMES[i]
        bodies.append(
            {
                "name": f"link{i + 1}",
                "parent": None if i == 0 else f"link{i}",
                "pos": rel[:3, 3],
                "rot": rel[:3, :3],
                "joint": {
                    "name": name,
                    "type": "slide" if JOINT_TYPES[i] == "prismatic" else "hinge",
                    "axis": np.array([0.0, 0.0, 1.0]),
                    "range": tuple(float(x) for x in JOINT_LIMITS[name]),
                },
                "mass": float(mass),
                "com": com,
                "inertia": inertia,
            }
        )
        parent_T = T0[i]
    return {
        "name": "carm",
        "gravity": float(p["g"]) * np.asarray(GRAVITY_DIRECTION),
        "bodies": bodies,
    }


# ---------------------------------------------------------------------------
# Identification: the standard 10 inertial parameters per link
# ---------------------------------------------------------------------------
# π (60,) = per link i = 1..6, in this order:
#   m_i, m_i·COM_ix, m_i·COM_iy, m_i·COM_iz (kg, kg m): mass and first moment h_i = m_i COM_i,
#   I_ixx, I_iyy, I_izz, I_ixy, I_ixz, I_iyz (kg m²): Table 2.3's entries about the origin of
#   frame {i}, in the THESIS's convention (products = +∫xy dm …; the tensor's off-diagonal
#   entries are their negatives, see the module docstring).
# τ is linear in π: T = ½ m ṗ·ṗ + ṗ·(Ṙ h) + ½ ωᵀ I ω and V = −g·(m p + R h) are linear in
# (m, h, I), and the tensor is linear in the printed entries whatever their sign.
_INERTIA_KEYS = ("xx", "yy", "zz", "xy", "xz", "yz")
#: Names of the 60 entries of π, e.g. ``"m3"``, ``"m3*COM3x"``, ``"I3xy"``.
IDENTIFICATION_NAMES = tuple(
    name
    for i in range(1, N_LINKS + 1)
    for name in (f"m{i}", *(f"m{i}*COM{i}{a}" for a in "xyz"), *(f"I{i}{k}" for k in _INERTIA_KEYS))
)


def _pi_to_params(pi, params):
    """``(π (60,), params) -> params`` with the links' masses, COMs and inertias from π.

    COM_i = h_i / m_i, so the Lagrangian (which uses m_i and m_i·COM_i) sees m_i·COM_i = h_i
    up to one rounding: τ stays affine in π for every π with m_i ≠ 0. (At m_i = 0 — e.g.
    π = 0 for the torque offset — COM_i is set to h_i, which is exact for h_i = 0; a body
    with m_i = 0 and h_i ≠ 0 is outside this map's affine domain.)
    """
    out = dict(params)
    for i in range(N_LINKS):
        block = pi[10 * i : 10 * (i + 1)]
        m, h = block[0], block[1:4]
        safe_m = jnp.where(m == 0, jnp.ones_like(m), m)
        out[f"m{i + 1}"] = m
        for a, hk in zip("xyz", h):
            out[f"COM{i + 1}{a}"] = hk / safe_m
        for k, v in zip(_INERTIA_KEYS, block[4:]):
            out[f"I{i + 1}{k}"] = v
    return out


def _params_to_pi(params):
    """``params -> π (60,)`` (see :data:`IDENTIFICATION_NAMES`)."""
    entries = []
    for i in range(1, N_LINKS + 1):
        m = jnp.asarray(params[f"m{i}"], float)
        entries.append(m)
        entries.extend(m * jnp.asarray(params[f"COM{i}{a}"], float) for a in "xyz")
        entries.extend(jnp.asarray(params[f"I{i}{k}"], float) for k in _INERTIA_KEYS)
    return jnp.stack(entries)


def _physical_pi(theta, params=None):
    """Unconstrained ``θ (60,)`` → π ``(60,)``, physically realizable by construction.

    Per link, ``θ[10i:10i+10]`` is the log-Cholesky vector of its pseudo-inertia
    (:func:`dynamo._core.inertia.log_cholesky_to_pseudo_inertia`): positive mass and a
    positive definite pseudo-inertia, i.e. a realizable body. The tensor's off-diagonal
    entries are converted to the thesis's products (their negatives).
    """
    blocks = []
    for i in range(N_LINKS):
        P = _inertia.log_cholesky_to_pseudo_inertia(theta[10 * i : 10 * (i + 1)])
        m, h, I = _inertia.from_pseudo_inertia(P)
        blocks.append(
            jnp.concatenate([m[None], h, jnp.stack([I[0, 0], I[1, 1], I[2, 2], -I[0, 1], -I[0, 2], -I[1, 2]])])
        )
    return jnp.concatenate(blocks)


def _link1_flipped(params):
    """``params`` with I1xy's sign flipped — the MJCF export's fix of erratum CA-3."""
    out = dict(params)
    out["I1xy"] = -jnp.asarray(params["I1xy"])
    return out


def _pseudo_inertias(params):
    """``(6, 4, 4)`` pseudo-inertias of the links from a params dict."""
    P = []
    for i in range(1, N_LINKS + 1):
        m, com, inertia = link_mass_properties(params, i, float)
        P.append(_inertia.pseudo_inertia(m, m * com, inertia))
    return jnp.stack(P)


def _physical_inverse(params):
    """A ``θ (60,)`` with ``_physical_pi(θ) == π(params)`` for a realizable params dict.

    Link 1 as printed is NOT realizable (erratum CA-3: its central inertia has a negative
    eigenvalue); when it is not but becomes so with I1xy's sign flipped, θ describes the
    flipped link, as the MJCF export (:func:`rigid_body_model`) does. Link 1 only translates,
    perpendicular to gravity, so only m1 enters τ: the flip changes no torque (tested),
    but ``_physical_pi(θ)`` then returns −I1xy in that entry.

    Raises:
      ParameterError: (concrete inputs) a link is not realizable even after that fix.
    """
    P = _pseudo_inertias(params)
    P_flipped = _pseudo_inertias(_link1_flipped(params))
    min_eig = lambda M: jnp.linalg.eigvalsh(M)[..., 0]  # noqa: E731
    use_flip = (min_eig(P[0]) <= 0) & (min_eig(P_flipped[0]) > 0)
    P = P.at[0].set(jnp.where(use_flip, P_flipped[0], P[0]))
    eig = min_eig(P)
    if is_concrete(eig) and not bool(jnp.all(eig > 0)):
        bad = [i + 1 for i in range(N_LINKS) if not float(eig[i]) > 0]
        raise ParameterError(
            f"carm links {bad} are not physically realizable (pseudo-inertia not positive "
            f"definite); the physical parametrization cannot represent them"
        )
    return jnp.concatenate([_inertia.pseudo_inertia_to_log_cholesky(P[i]) for i in range(N_LINKS)])


IDENTIFICATION = IdentificationSpec(
    names=IDENTIFICATION_NAMES,
    to_params=_pi_to_params,
    from_params=_params_to_pi,
    physical=_physical_pi,
    physical_inverse=_physical_inverse,
    note=(
        "pi per link: m, m*COM (x, y, z), I about the frame origin as printed in Table 2.3 "
        "(products +integral xy dm; tensor entry = -I_xy). Link 1 as printed is not "
        "realizable (erratum CA-3): the physical start flips I1xy as the MJCF export does "
        "(no torque changes; only m1 of link 1 enters tau)."
    ),
)


SYSTEM = System(
    name="carm",
    q_names=JOINT_NAMES,
    lagrangian=lagrangian,
    params=PARAMS,
    param_units=PARAM_UNITS_SI,
    positive_params=("L1", "L2", "m1", "m2", "m3", "m4", "m5", "m6", "g"),
    description="GOLD C-Arm positioning arm (Friedman 2008), 1 prismatic + 5 revolute joints",
    sample_q=sample_q,
    identification=IDENTIFICATION,
    kinematics=_kinematics.carm_kinematics(),
)
