"""Published closed-form kinematics and dynamics of the PHANToM 1.5 haptic device.

Source
------
M. C. Cavusoglu and D. Feygin, "Kinematics and Dynamics of Phantom(TM) model 1.5
Haptic Interface", technical report, June 16, 2001 (OCR text at
``shared/seeds/003_5e700c2811a2c380.txt``).

This module is an ORACLE: it is a transcription of the formulas *as printed* in
the paper (equation section, cross-checked against the Mathematica appendix),
and it deliberately imports nothing from ``dynamo``.  Nothing here is derived;
printed formulas are reproduced even where they look suspicious (see
"Known printed inconsistencies" below).

Conventions
-----------
* ``q = (theta1, theta2, theta3)``, shape (3,), radians; ``qd``/``qdd`` shape
  (3,), rad/s and rad/s^2.  Single (unbatched) states; all functions are pure
  ``jax.numpy`` and work under ``jit``/``vmap``/``grad`` (float64-friendly).
* SI units (the paper is MKS).  Torques in N m.
* ``params`` is a ``Mapping[str, float]`` keyed by the paper's symbols:
  l1 l2 l3 l5 l6 ma Iaxx Iayy Iazz mc Icxx Icyy Iczz mbe Ibexx Ibeyy Ibezz
  mdf Idfxx Idfyy Idfzz Ibaseyy g.
* Twists are ordered (v; w) as in Murray-Li-Sastry (MLS).
* Dynamics sign convention (eq 80, "signs corrected to follow the convention in
  MLS"):  tau = M(q) qdd + C(q, qd) qd + N(q).
* The kinematic spatial frame (eqs 2-5) differs from the dynamics frame
  (eqs 25-27); FK/IK/Jacobians use the kinematic frame, as printed.
* The Mathematica listing carries an offset ``h`` which is set to ``h = 0`` in
  its "Numerical Values" block; the printed M, C, N contain no ``h``.

Reconstructions of garbled / missing OCR text
---------------------------------------------
1. Eq (81), M11, prefactor of the third (cos(2 theta3)) term:
   OCR shows ``1/9 (4Iayy - 4Iazz + 4Idfyy - 4Idfzz - l2^2 ma - 4 l3^2 mc)
   cos(2 theta3)``.  Used ``1/8``.  Why: the Mathematica M11 listing groups
   all three bracketed terms under a single ``1/8 (...)``; the Lagrangian in
   the listing has ``1/16 (... + 4 Iayy Cos[2 th3] ...) th1'^2`` (=> 1/8 in
   M11); and the numeric Tau1 coefficient ``-0.000391203 Cos[2 th3]`` equals
   (4Iayy-4Iazz+4Idfyy-4Idfzz-l2^2 ma-4 l3^2 mc)/8 at the listing's values
   (/9 would give -0.000347736).  (The same "8 -> 9" OCR error occurs in the
   listing prefactors of DyEq[[1]], DyEq[[2]], C11 and C31; eq (86) prints C11
   with 1/8 and the listing's C11x shows 1/8.)
2. Eq (90), C23: absent from the OCR of the equation section (the text jumps
   from (89) to (91)).  Used the Mathematica listing
   ``C23 = 1/2 l1 (l2 ma + l3 mc) Cos[th2 - th3] th3'``.  It is confirmed by
   the numeric Tau2 term ``+0.000456149 Cos[th2 - th3] th3'^2``.
3. Eq (75): OCR shows ``I_{baseuu}``.  Used ``Ibaseyy`` (section 3.5 text:
   "the only component ... of interest" is about the y-axis; eq (74) and the
   listing use ``Ibaseyy``; listing value ``Ibaseyy = 11.87*10^-4``).
4. Eqs (60), (70): OCR shows ``10^{-4 ddagger}``, ``10^{-4 S}``; these are
   footnote markers (motor inertia added, transmission 11.6:1), not part of
   the exponent.  Used 11.09e-4 and 7.11e-4 (agrees with listing).
5. Eqs (12)/(13): the OCR duplicates the ``r`` line and drops the label of the
   ``R`` line.  Used R = sqrt(p_x^2 + (p_z + l1)^2) (first line of the block)
   and r = sqrt(p_x^2 + (p_y - l2)^2 + (p_z + l1)^2).
6. Eq (81) outer parentheses: printed as ``M11 = ( 1/8(A) + 1/8(B) cos 2th2
   + 1/8(C) cos 2th3 + l1(l2 ma + l3 mc) cos th2 sin th3 )``, i.e. the last
   term is NOT multiplied by 1/8.  Listing's M11 parentheses are garbled, but
   DyEq[[1]] shows ``1/8(... - 8 l1 (l2 ma + l3 mc) Cos[th2] Sin[th3] th1'')``
   and numeric Tau1 has ``0.000912299 = l1 (l2 ma + l3 mc)``; used the eq (81)
   form.
7. Listing M22 and M32 carry a spurious trailing ``th2''[t]`` factor (listing
   artifact); the listing line for M33 lost its ``M33 =`` label.  Used the
   equation-section forms (82), (84), (85), which have no such factor and
   agree with numeric Tau2/Tau3 (0.0024264, 0.000456149, 0.000931886).
8. Listing symbols ``11, 12, 13, 15, 16`` / ``Tayy`` / ``Layy`` are OCR of
   ``l1, l2, l3, l5, l6`` / ``Iayy``.
9. Iayy: eq (41) prints 0.001843e-4, the listing "Numerical Values" block
   prints 0.0018e-4.  ``PAPER_PARAMS`` uses eq (41); the listing block is
   exported as ``MATHEMATICA_NUMERIC_PARAMS`` (the numeric Tau1..Tau3 were
   evaluated with it; e.g. the sin(2 th3) coefficient 0.00312962 needs
   Iayy = 0.0018e-4 -- with 0.001843e-4 it would round to 0.00312961).
10. g: not in the equation section; g = 9.81 from the listing.

Known printed inconsistencies (transcribed as printed, NOT fixed)
-----------------------------------------------------------------
* C32 (eq 92 and listing): ``+1/2 l1 (l2 ma + l3 mc) cos(th2 - th3) th2'``.
  The printed numeric Tau3 (and the listing's DyEq[[3]]) contain
  ``-0.000456149 Cos[th2 - th3] th2'^2``, i.e. the opposite sign.  Hence
  ``equations_of_motion`` (printed M, C, N) and ``tau_numeric`` (printed
  numeric Tau) differ in tau3 by ``2 * 1/2 l1 (l2 ma + l3 mc) cos(th2-th3)
  th2'^2`` and (Mdot - 2C) is not skew-symmetric in its (2,3)/(3,2) entries,
  contrary to the statement after eq (94).
* The spatial-Jacobian entry J^s[1,2] (0-based) is printed as
  ``l1 (cos th1 - cos th2)``; transcribed as printed.
"""

import math
from collections.abc import Callable, Mapping

import jax.numpy as jnp

__all__ = [
    "MM",
    "PAPER_PARAMS",
    "MATHEMATICA_NUMERIC_PARAMS",
    "PARAM_NAMES",
    "forward_kinematics",
    "inverse_kinematics",
    "spatial_jacobian",
    "body_jacobian",
    "mass_matrix",
    "coriolis_matrix",
    "gravity_vector",
    "equations_of_motion",
    "tau_numeric",
    "TAU_NUMERIC",
    "TAU_NUMERIC_COEFFICIENTS",
]

MM = 1e-3  # metres per millimetre

PARAM_NAMES = (
    "l1",
    "l2",
    "l3",
    "l5",
    "l6",
    "ma",
    "Iaxx",
    "Iayy",
    "Iazz",
    "mc",
    "Icxx",
    "Icyy",
    "Iczz",
    "mbe",
    "Ibexx",
    "Ibeyy",
    "Ibezz",
    "mdf",
    "Idfxx",
    "Idfyy",
    "Idfzz",
    "Ibaseyy",
    "g",
)

#: Published values (SI) from the equation section, eqs (29)-(75); g from listing.
PAPER_PARAMS: "dict[str, float]" = {
    "l1": 0.215,  # (29) m
    "l2": 0.170,  # (30) m
    "l3": 0.0325,  # (31) m
    "l5": -36.8 * MM,  # (63) printed "l5 = -36.8mm"
    "l6": 52.7 * MM,  # (73) printed "l6 = 52.7mm"
    "ma": 0.0202,  # (38) kg
    "Iaxx": 0.4864e-4,  # (40) kg m^2
    "Iayy": 0.001843e-4,  # (41)
    "Iazz": 0.4864e-4,  # (42)
    "mc": 0.0249,  # (49)
    "Icxx": 0.959e-4,  # (51)
    "Icyy": 0.959e-4,  # (52)
    "Iczz": 0.0051e-4,  # (53)
    "mbe": 0.2359,  # (58)
    "Ibexx": 11.09e-4,  # (60) (motor inertia included, footnote)
    "Ibeyy": 10.06e-4,  # (61)
    "Ibezz": 0.591e-4,  # (62)
    "mdf": 0.1906,  # (68)
    "Idfxx": 7.11e-4,  # (70) (motor inertia included, footnote)
    "Idfyy": 0.629e-4,  # (71)
    "Idfzz": 6.246e-4,  # (72)
    "Ibaseyy": 11.87e-4,  # (75) OCR "Ibaseuu"
    "g": 9.81,  # listing "g = 9.81"
}

#: The Mathematica "Numerical Values" block (h = 0 there; h is not a parameter
#: of the printed M, C, N).  Differs from PAPER_PARAMS only in Iayy.
MATHEMATICA_NUMERIC_PARAMS: "dict[str, float]" = dict(PAPER_PARAMS)
MATHEMATICA_NUMERIC_PARAMS.update(
    {
        "l1": 0.215,
        "l2": 0.170,
        "l3": 0.0325,
        "l5": -0.0368,
        "l6": 0.0527,
        "ma": 0.0202,
        "Iaxx": 0.4864e-4,
        "Iayy": 0.0018e-4,
        "Iazz": 0.4864e-4,
        "mc": 0.0249,
        "Icxx": 0.959e-4,
        "Icyy": 0.959e-4,
        "Iczz": 0.0051e-4,
        "mbe": 0.2359,
        "Ibexx": 11.09e-4,
        "Ibeyy": 10.06e-4,
        "Ibezz": 0.591e-4,
        "mdf": 0.1906,
        "Idfxx": 7.11e-4,
        "Idfyy": 0.629e-4,
        "Idfzz": 6.246e-4,
        "Ibaseyy": 11.87e-4,
        "g": 9.81,
    }
)


# ---------------------------------------------------------------------------
# Kinematics (kinematic spatial frame, eqs 2-5)
# ---------------------------------------------------------------------------


def forward_kinematics(q, params: Mapping[str, float]):
    """Forward kinematic map g_st(theta), eq (10).

    Args:
      q: joint angles (theta1, theta2, theta3), shape (3,), rad.
      params: needs "l1", "l2" (m).
    Returns:
      (4, 4) homogeneous transform; translation in metres.
    """
    q = jnp.asarray(q)
    l1, l2 = params["l1"], params["l2"]
    t1, t2, t3 = q[0], q[1], q[2]
    s1, c1 = jnp.sin(t1), jnp.cos(t1)
    s2, c2 = jnp.sin(t2), jnp.cos(t2)
    s3, c3 = jnp.sin(t3), jnp.cos(t3)
    zero = jnp.zeros_like(t1)
    one = jnp.ones_like(t1)
    return jnp.stack(
        [
            jnp.stack([c1, -s1 * s3, c3 * s1, s1 * (l1 * c2 + l2 * s3)]),
            jnp.stack([zero, c3, s3, l2 - l2 * c3 + l1 * s2]),
            jnp.stack([-s1, -c1 * s3, c1 * c3, -l1 + c1 * (l1 * c2 + l2 * s3)]),
            jnp.stack([zero, zero, zero, one]),
        ]
    )


def inverse_kinematics(p, params: Mapping[str, float]):
    """Inverse kinematics, eqs (11)-(20) (physical-workspace branch gamma, alpha > 0).

    Args:
      p: desired end-effector position (p_x, p_y, p_z), shape (3,), m.
      params: needs "l1", "l2" (m).
    Returns:
      (theta1, theta2, theta3), shape (3,), rad.
    """
    p = jnp.asarray(p)
    l1, l2 = params["l1"], params["l2"]
    px, py, pz = p[0], p[1], p[2]
    theta1 = jnp.arctan2(px, pz + l1)  # (11)
    R = jnp.sqrt(px**2 + (pz + l1) ** 2)  # (12)
    r = jnp.sqrt(px**2 + (py - l2) ** 2 + (pz + l1) ** 2)  # (13)
    beta = jnp.arctan2(py - l2, R)  # (14)
    gamma = jnp.arccos((l1**2 + r**2 - l2**2) / (2.0 * l1 * r))  # (16)
    theta2 = gamma + beta  # (17)
    alpha = jnp.arccos((l1**2 + l2**2 - r**2) / (2.0 * l1 * l2))  # (19)
    theta3 = theta2 + alpha - math.pi / 2.0  # (20)
    return jnp.stack([theta1, theta2, theta3])


def spatial_jacobian(q, params: Mapping[str, float]):
    """Spatial manipulator Jacobian J^s(theta), eq (21); columns (v; w), MLS order.

    Args:
      q: shape (3,), rad.
      params: needs "l1", "l2" (m).
    Returns:
      (6, 3): rows 0-2 linear (m/rad), rows 3-5 angular (1).
    """
    q = jnp.asarray(q)
    l1, l2 = params["l1"], params["l2"]
    t1, t2 = q[0], q[1]
    s1, c1 = jnp.sin(t1), jnp.cos(t1)
    s2, c2 = jnp.sin(t2), jnp.cos(t2)
    zero = jnp.zeros_like(t1)
    one = jnp.ones_like(t1)
    return jnp.stack(
        [
            jnp.stack([l1 * one, -l1 * s1 * s2, s1 * (l2 + l1 * s2)]),
            jnp.stack([zero, l1 * c2, l1 * (c1 - c2)]),  # printed "l1(cos th1 - cos th2)"
            jnp.stack([zero, -l1 * c1 * s2, c1 * (l2 + l1 * s2)]),
            jnp.stack([zero, zero, -c1]),
            jnp.stack([one, zero, zero]),
            jnp.stack([zero, zero, s1]),
        ]
    )


def body_jacobian(q, params: Mapping[str, float]):
    """Body manipulator Jacobian J^b(theta), eq (23); columns (v; w), MLS order.

    Args:
      q: shape (3,), rad.
      params: needs "l1", "l2" (m).
    Returns:
      (6, 3): rows 0-2 linear (m/rad), rows 3-5 angular (1).
    """
    q = jnp.asarray(q)
    l1, l2 = params["l1"], params["l2"]
    t2, t3 = q[1], q[2]
    s3, c3 = jnp.sin(t3), jnp.cos(t3)
    zero = jnp.zeros_like(t2)
    one = jnp.ones_like(t2)
    return jnp.stack(
        [
            jnp.stack([l1 * jnp.cos(t2) + l2 * s3, zero, zero]),
            jnp.stack([zero, l1 * jnp.cos(t2 - t3), zero]),
            jnp.stack([zero, -l1 * jnp.sin(t2 - t3), l2 * one]),
            jnp.stack([zero, zero, -one]),
            jnp.stack([c3, zero, zero]),
            jnp.stack([s3, zero, zero]),
        ]
    )


# ---------------------------------------------------------------------------
# Dynamics, eqs (80)-(94):  M(q) qdd + C(q, qd) qd + N(q) = tau
# ---------------------------------------------------------------------------


def mass_matrix(q, params: Mapping[str, float]):
    """Inertia matrix M(theta), eqs (80)-(85).

    M12 = M13 = M21 = M31 = 0 (eq 80).  Eq (81) uses 1/8 on all three bracketed
    terms (OCR "1/9" on the cos(2 theta3) term reconstructed as 1/8, see module
    docstring).

    Args:
      q: shape (3,), rad.
      params: paper symbols (SI).
    Returns:
      (3, 3), kg m^2.
    """
    q = jnp.asarray(q)
    p = params
    l1, l2, l3 = p["l1"], p["l2"], p["l3"]
    ma, mc = p["ma"], p["mc"]
    t2, t3 = q[1], q[2]

    m11 = (
        (1.0 / 8.0)
        * (
            4 * p["Iayy"]
            + 4 * p["Iazz"]
            + 8 * p["Ibaseyy"]
            + 4 * p["Ibeyy"]
            + 4 * p["Ibezz"]
            + 4 * p["Icyy"]
            + 4 * p["Iczz"]
            + 4 * p["Idfyy"]
            + 4 * p["Idfzz"]
            + 4 * l1**2 * ma
            + l2**2 * ma
            + l1**2 * mc
            + 4 * l3**2 * mc
        )
        + (1.0 / 8.0)
        * (4 * p["Ibeyy"] - 4 * p["Ibezz"] + 4 * p["Icyy"] - 4 * p["Iczz"] + l1**2 * (4 * ma + mc))
        * jnp.cos(2 * t2)
        + (1.0 / 8.0)
        * (4 * p["Iayy"] - 4 * p["Iazz"] + 4 * p["Idfyy"] - 4 * p["Idfzz"] - l2**2 * ma - 4 * l3**2 * mc)
        * jnp.cos(2 * t3)
        + l1 * (l2 * ma + l3 * mc) * jnp.cos(t2) * jnp.sin(t3)
    )  # (81)
    m22 = (1.0 / 4.0) * (4 * (p["Ibexx"] + p["Icxx"] + l1**2 * ma) + l1**2 * mc)  # (82)
    m23 = -(1.0 / 2.0) * l1 * (l2 * ma + l3 * mc) * jnp.sin(t2 - t3)  # (83)
    m32 = -(1.0 / 2.0) * l1 * (l2 * ma + l3 * mc) * jnp.sin(t2 - t3)  # (84)
    m33 = (1.0 / 4.0) * (4 * p["Iaxx"] + 4 * p["Idfxx"] + l2**2 * ma + 4 * l3**2 * mc)  # (85)

    zero = jnp.zeros_like(m11)
    m22 = m22 + zero
    m33 = m33 + zero
    return jnp.stack(
        [
            jnp.stack([m11, zero, zero]),
            jnp.stack([zero, m22, m23]),
            jnp.stack([zero, m32, m33]),
        ]
    )


def coriolis_matrix(q, qd, params: Mapping[str, float]):
    """Coriolis/centrifugal matrix C(theta, theta_dot), eqs (86)-(92), as printed.

    C22 = C33 = 0 (eq 80), C21 = -C12 (89), C31 = -C13 (91), C23 from the
    Mathematica listing (eq 90 missing from the OCR), C32 = eq (92) as printed
    (sign disagrees with the printed numeric Tau3; see module docstring).

    Args:
      q: shape (3,), rad.
      qd: shape (3,), rad/s.
      params: paper symbols (SI).
    Returns:
      (3, 3), kg m^2 / s, such that C @ qd is the velocity-product torque.
    """
    q = jnp.asarray(q)
    qd = jnp.asarray(qd)
    p = params
    l1, l2, l3 = p["l1"], p["l2"], p["l3"]
    ma, mc = p["ma"], p["mc"]
    t2, t3 = q[1], q[2]
    t1d, t2d, t3d = qd[0], qd[1], qd[2]

    c11 = (1.0 / 8.0) * (
        -2
        * jnp.sin(t2)
        * (
            (4 * p["Ibeyy"] - 4 * p["Ibezz"] + 4 * p["Icyy"] - 4 * p["Iczz"] + 4 * l1**2 * ma + l1**2 * mc)
            * jnp.cos(t2)
            + 2 * l1 * (l2 * ma + l3 * mc) * jnp.sin(t3)
        )
        * t2d
        + 2
        * jnp.cos(t3)
        * (
            2 * l1 * (l2 * ma + l3 * mc) * jnp.cos(t2)
            + (-4 * p["Iayy"] + 4 * p["Iazz"] - 4 * p["Idfyy"] + 4 * p["Idfzz"] + l2**2 * ma + 4 * l3**2 * mc)
            * jnp.sin(t3)
        )
        * t3d
    )  # (86)
    c12 = (
        -(1.0 / 8.0)
        * (
            (4 * p["Ibeyy"] - 4 * p["Ibezz"] + 4 * p["Icyy"] - 4 * p["Iczz"] + l1**2 * (4 * ma + mc)) * jnp.sin(2 * t2)
            + 4 * l1 * (l2 * ma + l3 * mc) * jnp.sin(t2) * jnp.sin(t3)
        )
        * t1d
    )  # (87)
    c13 = (
        -(1.0 / 8.0)
        * (
            -4 * l1 * (l2 * ma + l3 * mc) * jnp.cos(t2) * jnp.cos(t3)
            - (-4 * p["Iayy"] + 4 * p["Iazz"] - 4 * p["Idfyy"] + 4 * p["Idfzz"] + l2**2 * ma + 4 * l3**2 * mc)
            * jnp.sin(2 * t3)
        )
        * t1d
    )  # (88)
    c21 = -c12  # (89)
    c22 = jnp.zeros_like(c11)  # (80)
    c23 = (1.0 / 2.0) * l1 * (l2 * ma + l3 * mc) * jnp.cos(t2 - t3) * t3d  # (90) listing
    c31 = -c13  # (91)
    c32 = (1.0 / 2.0) * l1 * (l2 * ma + l3 * mc) * jnp.cos(t2 - t3) * t2d  # (92) as printed
    c33 = jnp.zeros_like(c11)  # (80)
    return jnp.stack(
        [
            jnp.stack([c11, c12, c13]),
            jnp.stack([c21, c22, c23]),
            jnp.stack([c31, c32, c33]),
        ]
    )


def gravity_vector(q, params: Mapping[str, float]):
    """Gravity torque vector N(theta), eqs (80), (93)-(94); N1 = 0.

    Args:
      q: shape (3,), rad.
      params: paper symbols (SI), incl. "g" (m/s^2).
    Returns:
      (3,), N m.
    """
    q = jnp.asarray(q)
    p = params
    l1, l2, l3, l5, l6 = p["l1"], p["l2"], p["l3"], p["l5"], p["l6"]
    ma, mc, mbe, mdf, g = p["ma"], p["mc"], p["mbe"], p["mdf"], p["g"]
    t2, t3 = q[1], q[2]
    n2 = (1.0 / 2.0) * g * (2 * l1 * ma + 2 * l5 * mbe + l1 * mc) * jnp.cos(t2)  # (93)
    n3 = (1.0 / 2.0) * g * (l2 * ma + 2 * l3 * mc - 2 * l6 * mdf) * jnp.sin(t3)  # (94)
    n1 = jnp.zeros_like(n2)
    return jnp.stack([n1, n2, n3])


def equations_of_motion(q, qd, qdd, params: Mapping[str, float]):
    """Joint torques tau = M(q) qdd + C(q, qd) qd + N(q), eq (80), from the printed M, C, N.

    Args:
      q: shape (3,), rad.  qd: shape (3,), rad/s.  qdd: shape (3,), rad/s^2.
      params: paper symbols (SI).
    Returns:
      (3,), N m.
    """
    qd = jnp.asarray(qd)
    qdd = jnp.asarray(qdd)
    return mass_matrix(q, params) @ qdd + coriolis_matrix(q, qd, params) @ qd + gravity_vector(q, params)


# ---------------------------------------------------------------------------
# Printed numeric torques (Mathematica appendix, "Tau1", "Tau2", "Tau3")
# ---------------------------------------------------------------------------
# Each entry: key -> (printed number, symbolic expression in params taken from
# the printed M/C/N formulas).  Printed numbers carry the sign they have as a
# stand-alone summand where they appear with a single sign (N2, N3, M11 cos2th3);
# the bracket constants (B_*, D_*, E_*) and the 1/2 l1 (l2 ma + l3 mc) constant
# appear with both signs in the printed Tau expressions and are stored as the
# printed (positive) magnitude; ``tau_numeric`` applies the printed signs.


def _k(p):
    """l1 (l2 ma + l3 mc), common factor of eqs (81), (83)-(84), (86)-(88), (90), (92)."""
    return p["l1"] * (p["l2"] * p["ma"] + p["l3"] * p["mc"])


TAU_NUMERIC_COEFFICIENTS: dict[str, tuple[float, Callable[[Mapping[str, float]], float]]] = {
    # theta1'' coefficient in Tau1 = M11, eq (81):
    "M11_const": (
        0.00283279,
        lambda p: (
            (
                4 * p["Iayy"]
                + 4 * p["Iazz"]
                + 8 * p["Ibaseyy"]
                + 4 * p["Ibeyy"]
                + 4 * p["Ibezz"]
                + 4 * p["Icyy"]
                + 4 * p["Iczz"]
                + 4 * p["Idfyy"]
                + 4 * p["Idfzz"]
                + 4 * p["l1"] ** 2 * p["ma"]
                + p["l2"] ** 2 * p["ma"]
                + p["l1"] ** 2 * p["mc"]
                + 4 * p["l3"] ** 2 * p["mc"]
            )
            / 8
        ),
    ),
    "M11_cos2th2": (
        0.00113189,
        lambda p: (
            (4 * p["Ibeyy"] - 4 * p["Ibezz"] + 4 * p["Icyy"] - 4 * p["Iczz"] + p["l1"] ** 2 * (4 * p["ma"] + p["mc"]))
            / 8
        ),
    ),
    "M11_cos2th3": (
        -0.000391203,  # printed "- 0.000391203 Cos[2 th3[t]]"
        lambda p: (
            (
                4 * p["Iayy"]
                - 4 * p["Iazz"]
                + 4 * p["Idfyy"]
                - 4 * p["Idfzz"]
                - p["l2"] ** 2 * p["ma"]
                - 4 * p["l3"] ** 2 * p["mc"]
            )
            / 8
        ),
    ),
    "M11_cos_th2_sin_th3": (
        0.000912299,
        lambda p: _k(p),
    ),
    # bracket constants of C11/C12/C21 (eqs 86, 87): sin(2 th2) coefficient
    "B_sin2th2": (
        0.00905514,
        lambda p: (
            4 * p["Ibeyy"] - 4 * p["Ibezz"] + 4 * p["Icyy"] - 4 * p["Iczz"] + p["l1"] ** 2 * (4 * p["ma"] + p["mc"])
        ),
    ),
    # 4 l1 (l2 ma + l3 mc): sin th2 sin th3 (eq 87) and cos th2 cos th3 (eq 88)
    "E_4l1_l2ma_l3mc": (
        0.00364919,
        lambda p: 4 * _k(p),
    ),
    # bracket constant of C11/C13/C31 (eqs 86, 88): sin(2 th3) coefficient
    "D_sin2th3": (
        0.00312962,
        lambda p: (
            -4 * p["Iayy"]
            + 4 * p["Iazz"]
            - 4 * p["Idfyy"]
            + 4 * p["Idfzz"]
            + p["l2"] ** 2 * p["ma"]
            + 4 * p["l3"] ** 2 * p["mc"]
        ),
    ),
    # N2 = coefficient * cos th2, eq (93)
    "N2_cos_th2": (
        -0.016298,
        lambda p: 0.5 * p["g"] * (2 * p["l1"] * p["ma"] + 2 * p["l5"] * p["mbe"] + p["l1"] * p["mc"]),
    ),
    # M22, eq (82)
    "M22": (
        0.0024264,
        lambda p: (4 * (p["Ibexx"] + p["Icxx"] + p["l1"] ** 2 * p["ma"]) + p["l1"] ** 2 * p["mc"]) / 4,
    ),
    # 1/2 l1 (l2 ma + l3 mc): magnitude in M23 = M32 (eqs 83, 84),
    # C23 (eq 90 / listing) and C32 (eq 92)
    "half_l1_l2ma_l3mc": (
        0.000456149,
        lambda p: 0.5 * _k(p),
    ),
    # N3 = coefficient * sin th3, eq (94)
    "N3_sin_th3": (
        -0.0737552,
        lambda p: 0.5 * p["g"] * (p["l2"] * p["ma"] + 2 * p["l3"] * p["mc"] - 2 * p["l6"] * p["mdf"]),
    ),
    # M33, eq (85)
    "M33": (
        0.000931886,
        lambda p: (4 * p["Iaxx"] + 4 * p["Idfxx"] + p["l2"] ** 2 * p["ma"] + 4 * p["l3"] ** 2 * p["mc"]) / 4,
    ),
}


def tau_numeric(q, qd, qdd):
    """Printed numeric joint torques Tau1, Tau2, Tau3 (Mathematica appendix).

    Evaluates the printed numeric coefficients in the printed structure
    (computed by the authors with ``MATHEMATICA_NUMERIC_PARAMS``).  Note the
    printed Tau3 has ``-0.000456149 Cos[th2 - th3] th2'^2`` whereas the printed
    C32 (eq 92) implies ``+``.

    Args:
      q: shape (3,), rad.  qd: shape (3,), rad/s.  qdd: shape (3,), rad/s^2.
    Returns:
      (3,), N m.
    """
    q = jnp.asarray(q)
    qd = jnp.asarray(qd)
    qdd = jnp.asarray(qdd)
    t2, t3 = q[1], q[2]
    t1d, t2d, t3d = qd[0], qd[1], qd[2]
    t1dd, t2dd, t3dd = qdd[0], qdd[1], qdd[2]
    s2, c2 = jnp.sin(t2), jnp.cos(t2)
    s3, c3 = jnp.sin(t3), jnp.cos(t3)

    tau1 = (
        t1d
        * (
            (1.0 / 4.0) * (-0.00905514 * jnp.sin(2 * t2) - 0.00364919 * s2 * s3) * t2d
            + (1.0 / 4.0) * (0.00364919 * c2 * c3 + 0.00312962 * jnp.sin(2 * t3)) * t3d
        )
        + (0.00283279 + 0.00113189 * jnp.cos(2 * t2) - 0.000391203 * jnp.cos(2 * t3) + 0.000912299 * c2 * s3) * t1dd
    )
    tau2 = (
        -0.016298 * c2
        + (1.0 / 8.0) * (0.00905514 * jnp.sin(2 * t2) + 0.00364919 * s2 * s3) * t1d**2
        + 0.000456149 * jnp.cos(t2 - t3) * t3d**2
        + 0.0024264 * t2dd
        - 0.000456149 * jnp.sin(t2 - t3) * t3dd
    )
    tau3 = (
        -0.0737552 * s3
        + (1.0 / 8.0) * (-0.00364919 * c2 * c3 - 0.00312962 * jnp.sin(2 * t3)) * t1d**2
        - 0.000456149 * jnp.cos(t2 - t3) * t2d**2
        - 0.000456149 * jnp.sin(t2 - t3) * t2dd
        + 0.000931886 * t3dd
    )
    return jnp.stack([tau1, tau2, tau3])


#: Alias: the printed numeric torque expressions as a callable (q, qd, qdd) -> (3,).
TAU_NUMERIC = tau_numeric


# ---------------------------------------------------------------------------
# Errata (docs/errata.md) and the term structure of the printed numeric torques
# ---------------------------------------------------------------------------


def coriolis_matrix_corrected(q, qd, params: Mapping[str, float]):
    """C of eqs (86)-(92) with erratum PH-1 applied: the sign of C32 (eq 92) reversed.

    C32 = -1/2 l1 (l2 ma + l3 mc) cos(th2 - th3) th2'.  Evidence (docs/errata.md): the
    paper's own numeric Tau3, the listing's DyEq[[3]], the skew-symmetry of Mdot - 2C
    claimed after eq (94), and the Christoffel symbol Gamma_322 = dM32/dth2.
    """
    C = coriolis_matrix(q, qd, params)
    return C.at[2, 1].set(-C[2, 1])


#: The printed numeric Tau1..Tau3 as a list of terms ``(row, printed coefficient,
#: basis(q, qd, qdd))`` so that a model's torques can be regressed on the printed
#: structure and its coefficients compared with the printed numbers.
TAU_NUMERIC_TERMS = (
    (0, -0.00905514 / 4, lambda q, qd, qdd: qd[0] * qd[1] * jnp.sin(2 * q[1])),
    (0, -0.00364919 / 4, lambda q, qd, qdd: qd[0] * qd[1] * jnp.sin(q[1]) * jnp.sin(q[2])),
    (0, 0.00364919 / 4, lambda q, qd, qdd: qd[0] * qd[2] * jnp.cos(q[1]) * jnp.cos(q[2])),
    (0, 0.00312962 / 4, lambda q, qd, qdd: qd[0] * qd[2] * jnp.sin(2 * q[2])),
    (0, 0.00283279, lambda q, qd, qdd: qdd[0]),
    (0, 0.00113189, lambda q, qd, qdd: qdd[0] * jnp.cos(2 * q[1])),
    (0, -0.000391203, lambda q, qd, qdd: qdd[0] * jnp.cos(2 * q[2])),
    (0, 0.000912299, lambda q, qd, qdd: qdd[0] * jnp.cos(q[1]) * jnp.sin(q[2])),
    (1, -0.016298, lambda q, qd, qdd: jnp.cos(q[1])),
    (1, 0.00905514 / 8, lambda q, qd, qdd: qd[0] ** 2 * jnp.sin(2 * q[1])),
    (1, 0.00364919 / 8, lambda q, qd, qdd: qd[0] ** 2 * jnp.sin(q[1]) * jnp.sin(q[2])),
    (1, 0.000456149, lambda q, qd, qdd: jnp.cos(q[1] - q[2]) * qd[2] ** 2),
    (1, 0.0024264, lambda q, qd, qdd: qdd[1]),
    (1, -0.000456149, lambda q, qd, qdd: jnp.sin(q[1] - q[2]) * qdd[2]),
    (2, -0.0737552, lambda q, qd, qdd: jnp.sin(q[2])),
    (2, -0.00364919 / 8, lambda q, qd, qdd: qd[0] ** 2 * jnp.cos(q[1]) * jnp.cos(q[2])),
    (2, -0.00312962 / 8, lambda q, qd, qdd: qd[0] ** 2 * jnp.sin(2 * q[2])),
    (2, -0.000456149, lambda q, qd, qdd: jnp.cos(q[1] - q[2]) * qd[1] ** 2),
    (2, -0.000456149, lambda q, qd, qdd: jnp.sin(q[1] - q[2]) * qdd[1]),
    (2, 0.000931886, lambda q, qd, qdd: qdd[2]),
)
