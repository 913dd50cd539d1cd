"""Printed closed forms of the flexible-joint 2-RRR planar parallel manipulator (Korkmaz 2006).

Source
------
Korkmaz, "Inverse dynamics control of flexible joint parallel manipulators", M.S. thesis,
METU 2006 (OCR text at ``shared/seeds/002_b3432780d53afb95.txt``), Chapters 3 and 5.

This module is an ORACLE: the formulas *as printed*, transcribed on their own. It imports
nothing from ``dynamo``; only the tests and ``dynamo.verification`` use it.

Conventions
-----------
* ``theta = (θ1, …, θ5)`` (rad): θ1, θ2 absolute link angles at A and B, θ3 = angle of
  link 3 relative to link 1, θ4 of link 4 relative to link 2, θ5 of link 5 relative to
  link 3 (eqs 5.1–5.5); θ13 = θ1 + θ3, θ24 = θ2 + θ4, θ135 = θ1 + θ3 + θ5.
* SI units. The thesis prints angles in degrees (α, β, eqs 5.157–5.167, Table 5.5);
  :data:`DEG` converts them. Torques of Table 5.5 are motor-side (T^a = T / r, eq 2.6).
* ``params`` keys: L1 L2 L3 L4 L5 d0 g5 d5 alpha beta m1L…m5L I1zz…I5zz m1A m2A m3A
  I1r I2r I3r r1 r2 r3 D1…D6 Dr1 Dr2 Dr3 K1 K2 K3 g.

Reconstructions of garbled OCR (used as stated)
-----------------------------------------------
1. Eq 5.150, third row of Γ^P is printed "1 1 0 1" (cells lost); used [1, 0, 1, 0, 1],
   the row of eq 5.149 (σ̇ = θ̇135).
2. Eq 5.18 labels the link-4 angular velocity ω5; it is ω4 = θ̇24 (the right-hand side).
3. Eq 5.119–5.121 write s(θ35 + β) for sin(θ3 + θ5 + β) (the form of eqs 5.50–5.52).
4. Table 5.4 "D_i'" are the rotor damping constants D^r_i of eqs 2.26, 5.75.
5. Table 3.1 is read row by row: without integral action (2.1, 3.4, 2.7, 1.0)·ω_o^k,
   with integral action (2.8, 5.0, 5.5, 3.4, 1.0)·ω_o^k — the standard ITAE prototypes,
   confirmed by the printed poles (eqs 3.41–3.45), see :func:`itae_poles_printed`.

Suspect / wrong as printed (transcribed as printed, NOT fixed; see docs/errata.md (flexpar))
-----------------------------------------------------------------------------------------
* Q1…Q5 (eqs 5.117–5.121) hold only −∂K/∂θ and ∂U/∂θ: the Ṁθ̇ part of d/dt(∂K/∂θ̇)
  is missing (eqs 5.40–5.44 write d/dt ∂K/∂θ̇ = M θ̈ only), FP-1.
* ∂U/∂θ4 (eq 5.68) and hence Q4 (eq 5.120) repeat the θ2 gravity terms of eq 5.66:
  ``m2 g L2/2 cθ2 + m4 g (L2 cθ2 + L4/2 cθ24)`` instead of ``m4 g L4/2 cθ24``, FP-2.
* Table 5.4 D1…D3 equal 2·0.03·sqrt(K_i I^r_i), i.e. the "3 % damping ratio" uses the
  motor-side rotor inertia with the link-side stiffness; with I^r r² the ratio is 0.03 %.
* Appendix B prints M^{a*}_13 = M13 + M13 C23; the structure of the other entries gives
  M13 + M15 C23 (not used here: we compare the tree M and eliminate by autodiff).

Not printed (left out of this module): link centroidal inertias I1zz…I5zz, g, the stop
time of the simulations.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

DEG = math.pi / 180.0

# Tables 5.2–5.4 as printed (angles converted from degrees).
PAPER_PARAMS = {
    "L1": 1.0,
    "L2": 1.0,
    "L3": 1.0,
    "L4": 1.0,
    "L5": 1.5,
    "d0": 1.8,
    "g5": 0.75,
    "d5": 0.8,
    "alpha": 20.0 * DEG,
    "beta": 7.0 * DEG,
    "m1L": 10.0,
    "m2L": 10.0,
    "m3L": 10.0,
    "m4L": 10.0,
    "m5L": 15.0,
    "m1A": 1.2,
    "m2A": 1.2,
    "m3A": 1.2,
    "I1r": 7.0e-5,
    "I2r": 8.0e-5,
    "I3r": 9.0e-5,
    "r1": 100.0,
    "r2": 100.0,
    "r3": 100.0,
    "D1": 0.0355,
    "D2": 0.0379,
    "D3": 0.0402,
    "D4": 0.0200,
    "D5": 0.0200,
    "D6": 0.0200,
    "Dr1": 0.0003,
    "Dr2": 0.0003,
    "Dr3": 0.0003,
    "K1": 5000.0,
    "K2": 5000.0,
    "K3": 5000.0,
}

# Eqs 5.157–5.164: initial configuration (deg and m as printed, converted).
INITIAL_ACTIVE_DEG = (135.0, 75.0, -90.0)
INITIAL_PASSIVE_DEG = (51.91, -31.46)
INITIAL_TASK = (0.6668, 1.8563, 0.2364)  # x1 (m), x2 (m), x3 (rad)
INITIAL_TASK_X3_DEG = 13.55
# Eqs 5.169–5.174: initial torques after speed reduction (N·m) and rotor angles (rad, deg).
INITIAL_TORQUES = (-128.51, 50.81, 69.34)
INITIAL_PHI_RAD = (2.3305, 1.3192, -1.5569)
INITIAL_PHI_DEG = (133.52, 75.58, -89.20)
# Published integration step (section 5.3.2) and deployment period (eq 5.168).
STEP = 1.5e-4
PERIOD = 0.6
# Section 5.4: model parameters 10 % larger in CT-2, CT-3.
MODEL_ERROR = 0.10

# Table 5.5 (steady-state errors x1, x2 in m, x3 in deg; peak motor torques T^a in N·m;
# peak deflections θi − φi in deg). None where the table prints "-".
TABLE_5_5 = {
    (30.0, "CT-1"): {
        "ss_error": None,
        "peak_torque_motor": (12.23, -4.61, 3.21),
        "peak_deflection_deg": (-15.79, 5.64, -4.07),
    },
    (30.0, "CT-2"): {
        "ss_error": (4.51e-4, 5.24e-4, 1.65e-1),
        "peak_torque_motor": (16.91, -5.93, 3.76),
        "peak_deflection_deg": (-22.16, 7.56, -4.82),
    },
    (30.0, "CT-3"): {
        "ss_error": (8.79e-5, 4.65e-5, 1.22e-2),
        "peak_torque_motor": (45.49, -13.09, 5.35),
        "peak_deflection_deg": (-64.75, 21.26, -7.29),
    },
    (50.0, "CT-1"): {
        "ss_error": None,
        "peak_torque_motor": (-52.25, 15.72, -9.39),
        "peak_deflection_deg": (42.13, 11.59, 6.34),
    },
    (50.0, "CT-2"): {
        "ss_error": (5.45e-5, 3.16e-4, 1.56e-2),
        "peak_torque_motor": (-52.53, 15.78, -9.33),
        "peak_deflection_deg": (-46.79, 13.45, 6.55),
    },
    (50.0, "CT-3"): {
        "ss_error": (2.63e-5, 2.20e-5, 1.01e-3),
        "peak_torque_motor": (-177.40, 53.24, -32.21),
        "peak_deflection_deg": (-147.90, 47.08, 16.01),
    },
}


# Table 3.1 (ITAE feedback gains), coefficients of ω_o^k.
ITAE_WITHOUT_INTEGRAL = (2.1, 3.4, 2.7, 1.0)
ITAE_WITH_INTEGRAL = (2.8, 5.0, 5.5, 3.4, 1.0)
# Eqs 3.41–3.45: printed poles / ω_o.
ITAE_POLES_4 = (
    complex(-0.4240, 1.2630),
    complex(-0.4240, -1.2630),
    complex(-0.6260, 0.4141),
    complex(-0.6260, -0.4141),
)
ITAE_POLES_5 = (
    complex(-0.3764, 1.2920),
    complex(-0.3764, -1.2920),
    complex(-0.8955, 0.0),
    complex(-0.5758, 0.5339),
    complex(-0.5758, -0.5339),
)


def itae_gains(omega_o: float, integral: bool):
    """Table 3.1: (C1, …, C4) or (C1, …, C5) for ω_o (rad/s)."""
    coeffs = ITAE_WITH_INTEGRAL if integral else ITAE_WITHOUT_INTEGRAL
    return tuple(c * omega_o ** (k + 1) for k, c in enumerate(coeffs))


def _angles(theta):
    t1, t2, t3, t4, t5 = (theta[i] for i in range(5))
    return t1, t2, t3, t4, t5, t1 + t3, t2 + t4, t1 + t3 + t5


def mass_matrix(theta, p):
    """Eqs 5.107–5.116: the 5×5 link-side tree mass matrix (kg·m²)."""
    t1, t2, t3, t4, t5, *_ = _angles(theta)
    m1, m2, m3, m4, m5 = p["m1L"], p["m2L"], p["m3L"], p["m4L"], p["m5L"]
    I1, I2, I3, I4, I5 = p["I1zz"], p["I2zz"], p["I3zz"], p["I4zz"], p["I5zz"]
    L1, L2, L3, L4, g5, b = p["L1"], p["L2"], p["L3"], p["L4"], p["g5"], p["beta"]
    c3, c4, c35b, c5b = jnp.cos(t3), jnp.cos(t4), jnp.cos(t3 + t5 + b), jnp.cos(t5 + b)
    J5 = m5 * g5**2 + I5
    M11 = (
        (m1 * L1**2 / 4 + I1)
        + m3 * L1**2
        + m3 * L1 * L3 * c3
        + (m3 * L3**2 / 4 + I3)
        + m5 * L1**2
        + m5 * L3**2
        + J5
        + 2 * m5 * L1 * L3 * c3
        + 2 * m5 * L1 * g5 * c35b
        + 2 * m5 * L3 * g5 * c5b
        + (p["m3A"] * L1**2 + p["I3r"])
    )
    M13 = (
        0.5 * m3 * L1 * L3 * c3
        + (m3 * L3**2 / 4 + I3)
        + m5 * L3**2
        + J5
        + m5 * L1 * L3 * c3
        + m5 * L1 * g5 * c35b
        + 2 * m5 * L3 * g5 * c5b
    )
    M15 = J5 + m5 * L1 * g5 * c35b + m5 * L3 * g5 * c5b
    M22 = (m2 * L2**2 / 4 + I2) + m4 * L2**2 + m4 * L2 * L4 * c4 + (m4 * L4**2 / 4 + I4)
    M24 = 0.5 * m4 * L2 * L4 * c4 + (m4 * L4**2 / 4 + I4)
    M33 = (m3 * L3**2 / 4 + I3) + m5 * L3**2 + J5 + 2 * m5 * L3 * g5 * c5b
    M35 = J5 + m5 * L3 * g5 * c5b
    M44 = m4 * L4**2 / 4 + I4
    M55 = J5
    z = 0.0 * M11
    return jnp.array(
        [
            [M11, z, M13, z, M15],
            [z, M22, z, M24, z],
            [M13, z, M33, z, M35],
            [z, M24, z, M44, z],
            [M15, z, M35, z, M55],
        ]
    )


def rotor_inertias(p):
    """Eqs 5.45–5.47, 5.132: diag(r_i² I^r_i) of the rotor coordinates φ (kg·m²)."""
    return jnp.array([p["r1"] ** 2 * p["I1r"], p["r2"] ** 2 * p["I2r"], p["r3"] ** 2 * p["I3r"]])


def potential_gradient(theta, phi, p):
    """Eqs 5.65–5.72 as printed: ∂U/∂θ (5,) then ∂U/∂φ (3,), N·m (eq 5.68 included as printed)."""
    t1, t2, t3, t4, t5, t13, t24, t135 = _angles(theta)
    g, b = p["g"], p["beta"]
    m1, m2, m3, m4, m5, m3A = p["m1L"], p["m2L"], p["m3L"], p["m4L"], p["m5L"], p["m3A"]
    L1, L2, L3, L4, g5 = p["L1"], p["L2"], p["L3"], p["L4"], p["g5"]
    K = (p["K1"], p["K2"], p["K3"])
    d = [phi[0] - t1, phi[1] - t2, phi[2] - t3]
    dU1 = (
        m1 * g * L1 / 2 * jnp.cos(t1)
        + m3 * g * (L1 * jnp.cos(t1) + L3 / 2 * jnp.cos(t13))
        + m5 * g * (L1 * jnp.cos(t1) + L3 * jnp.cos(t13) + g5 * jnp.cos(t135 + b))
        - K[0] * d[0]
        + m3A * g * L1 * jnp.cos(t1)
    )
    dU2 = m2 * g * (L2 / 2 * jnp.cos(t2)) + m4 * g * (L2 * jnp.cos(t2) + L4 / 2 * jnp.cos(t24)) - K[1] * d[1]
    dU3 = m3 * g * (L3 / 2 * jnp.cos(t13)) + m5 * g * (L3 * jnp.cos(t13) + g5 * jnp.cos(t135 + b)) - K[2] * d[2]
    dU4 = m2 * g * (L2 / 2 * jnp.cos(t2)) + m4 * g * (L2 * jnp.cos(t2) + L4 / 2 * jnp.cos(t24))  # eq 5.68
    dU5 = m5 * g * (g5 * jnp.cos(t135 + b))
    return jnp.stack([dU1, dU2, dU3, dU4, dU5, K[0] * d[0], K[1] * d[1], K[2] * d[2]])


def q_vector(theta, thetad, p):
    """Eqs 5.117–5.121 as printed: Q (5,) = printed Coriolis/centrifugal + gravity terms, N·m."""
    t1, t2, t3, t4, t5, t13, t24, t135 = _angles(theta)
    w1, w2, w3, w4, w5 = (thetad[i] for i in range(5))
    g, b = p["g"], p["beta"]
    m1, m2, m3, m4, m5, m3A = p["m1L"], p["m2L"], p["m3L"], p["m4L"], p["m5L"], p["m3A"]
    L1, L2, L3, L4, g5 = p["L1"], p["L2"], p["L3"], p["L4"], p["g5"]
    s3, s4, s35b, s5b = jnp.sin(t3), jnp.sin(t4), jnp.sin(t3 + t5 + b), jnp.sin(t5 + b)
    Q1 = (
        m1 * g * L1 / 2 * jnp.cos(t1)
        + m3 * g * (L1 * jnp.cos(t1) + L3 / 2 * jnp.cos(t13))
        + m5 * g * (L1 * jnp.cos(t1) + L3 * jnp.cos(t13) + g5 * jnp.cos(t135 + b))
        + m3A * g * L1 * jnp.cos(t1)
    )
    Q2 = m2 * g * (L2 / 2 * jnp.cos(t2)) + m4 * g * (L2 * jnp.cos(t2) + L4 / 2 * jnp.cos(t24))
    Q3 = (
        0.5 * w1**2 * (m3 * L1 * L3 * s3 + 2 * m5 * L1 * L3 * s3 + 2 * m5 * L1 * g5 * s35b)
        + w1 * w3 * (0.5 * m3 * L1 * L3 * s3 + m5 * L1 * L3 * s3 + m5 * L1 * g5 * s35b)
        + w1 * w5 * (m5 * L1 * g5 * s35b)
        + m3 * g * (L3 / 2 * jnp.cos(t13))
        + m5 * g * (L3 * jnp.cos(t13) + g5 * jnp.cos(t135 + b))
    )
    Q4 = (
        0.5 * w2**2 * m4 * L2 * L4 * s4
        + w2 * w4 * 0.5 * m4 * L2 * L4 * s4
        + m2 * g * (L2 / 2 * jnp.cos(t2))
        + m4 * g * (L2 * jnp.cos(t2) + L4 / 2 * jnp.cos(t24))
    )
    Q5 = (
        w1**2 * (m5 * L1 * g5 * s35b + m5 * L3 * g5 * s5b)
        + w3**2 * m5 * L3 * g5 * s5b
        + w1 * w3 * (m5 * L1 * g5 * s35b + 2 * m5 * L3 * g5 * s5b)
        + w1 * w5 * (m5 * L1 * g5 * s35b + m5 * L3 * g5 * s5b)
        + w3 * w5 * m5 * L3 * g5 * s5b
        + m5 * g * (g5 * jnp.cos(t135 + b))
    )
    return jnp.stack([Q1, Q2, Q3, Q4, Q5])


def dissipation_forces(thetad, phid, p):
    """Eqs 5.78–5.85 as printed: ∂D/∂θ̇ (5,) then ∂D/∂φ̇ (3,), N·m (D^r_i r_i² φ̇_i on φ)."""
    D = [p[f"D{i}"] for i in range(1, 7)]
    Dr = [p["Dr1"] * p["r1"] ** 2, p["Dr2"] * p["r2"] ** 2, p["Dr3"] * p["r3"] ** 2]
    rel = [thetad[i] - phid[i] for i in range(3)]
    return jnp.stack(
        [
            D[0] * rel[0],
            D[1] * rel[1],
            D[2] * rel[2],
            (D[3] + D[5]) * thetad[3] - D[5] * thetad[4],
            -D[5] * thetad[3] + (D[4] + D[5]) * thetad[4],
            -D[0] * rel[0] + Dr[0] * phid[0],
            -D[1] * rel[1] + Dr[1] * phid[1],
            -D[2] * rel[2] + Dr[2] * phid[2],
        ]
    )


def constraints(theta, p):
    """Eqs 5.86–5.87: loop closure ψ(θ) (2,), m."""
    t1, t2, t3, t4, t5, t13, t24, t135 = _angles(theta)
    L1, L2, L3, L4, L5 = p["L1"], p["L2"], p["L3"], p["L4"], p["L5"]
    return jnp.stack(
        [
            L1 * jnp.cos(t1) + L3 * jnp.cos(t13) + L5 * jnp.cos(t135) - L2 * jnp.cos(t2) - L4 * jnp.cos(t24) - p["d0"],
            L1 * jnp.sin(t1) + L3 * jnp.sin(t13) + L5 * jnp.sin(t135) - L2 * jnp.sin(t2) - L4 * jnp.sin(t24),
        ]
    )


def constraint_jacobian(theta, p):
    """Eqs 5.92–5.101 (= B, 2×5; B^T of eq 5.104), m/rad."""
    t1, t2, t3, t4, t5, t13, t24, t135 = _angles(theta)
    L1, L2, L3, L4, L5 = p["L1"], p["L2"], p["L3"], p["L4"], p["L5"]
    s1, s13, s135, s2, s24 = jnp.sin(t1), jnp.sin(t13), jnp.sin(t135), jnp.sin(t2), jnp.sin(t24)
    c1, c13, c135, c2, c24 = jnp.cos(t1), jnp.cos(t13), jnp.cos(t135), jnp.cos(t2), jnp.cos(t24)
    return jnp.array(
        [
            [-L1 * s1 - L3 * s13 - L5 * s135, L2 * s2 + L4 * s24, -L3 * s13 - L5 * s135, L4 * s24, -L5 * s135],
            [L1 * c1 + L3 * c13 + L5 * c135, -L2 * c2 - L4 * c24, L3 * c13 + L5 * c135, -L4 * c24, L5 * c135],
        ]
    )


def task_coordinates(theta, p):
    """Eqs 5.142–5.144: (x_p, y_p, σ) in m, m, rad."""
    t1, t2, t3, t4, t5, t13, t24, t135 = _angles(theta)
    L1, L3, d5, a = p["L1"], p["L3"], p["d5"], p["alpha"]
    return jnp.stack(
        [
            L1 * jnp.cos(t1) + L3 * jnp.cos(t13) + d5 * jnp.cos(t135 + a),
            L1 * jnp.sin(t1) + L3 * jnp.sin(t13) + d5 * jnp.sin(t135 + a),
            t135,
        ]
    )


def task_jacobian(theta, p):
    """Eq 5.150: Γ^P (3×5), third row reconstructed as [1, 0, 1, 0, 1]."""
    t1, t2, t3, t4, t5, t13, t24, t135 = _angles(theta)
    L1, L3, d5, a = p["L1"], p["L3"], p["d5"], p["alpha"]
    sa, ca = jnp.sin(t135 + a), jnp.cos(t135 + a)
    z = 0.0 * sa
    return jnp.array(
        [
            [-L1 * jnp.sin(t1) - L3 * jnp.sin(t13) - d5 * sa, z, -L3 * jnp.sin(t13) - d5 * sa, z, -d5 * sa],
            [L1 * jnp.cos(t1) + L3 * jnp.cos(t13) + d5 * ca, z, L3 * jnp.cos(t13) + d5 * ca, z, d5 * ca],
            [1.0 + z, z, 1.0 + z, z, 1.0 + z],
        ]
    )


def det_bu(theta, p):
    """Eq 5.152: det(B^u) = L4 L5 sin(θ24 − θ135) (m²)."""
    t1, t2, t3, t4, t5, t13, t24, t135 = _angles(theta)
    return p["L4"] * p["L5"] * jnp.sin(t24 - t135)


def det_gamma(theta, p):
    """Eq 5.156 as printed: det Γ = −L1 L2 L3 L4 sin θ3 sin θ4."""
    return -p["L1"] * p["L2"] * p["L3"] * p["L4"] * jnp.sin(theta[2]) * jnp.sin(theta[3])


def desired_trajectory(t, period=PERIOD):
    """Eqs 5.165–5.168: x^d(t) = (x_p, y_p, σ) in m, m, rad."""
    s = jnp.where(t <= period, (t - period / (2 * jnp.pi) * jnp.sin(2 * jnp.pi * t / period)) / period, 1.0)
    return jnp.stack([0.70 + 0.5 * s, 1.90 - 0.5 * s, (20.0 + 15.0 * s) * DEG])


def inverse_kinematics(x, p, elbow1=-1.0, elbow2=1.0):
    """Closed-form IK of the two legs from the platform pose (not printed in closed form in
    the thesis, which solves eqs 5.86–5.87 with fsolve): an independent re-derivation used
    only as a cross-check of the library's IK. Branch: sign of θ3 (elbow1) and θ4 (elbow2)."""
    L1, L2, L3, L4, L5, d5, a, d0 = (p[k] for k in ("L1", "L2", "L3", "L4", "L5", "d5", "alpha", "d0"))
    xp, yp, sig = x[0], x[1], x[2]
    ex, ey = xp - d5 * jnp.cos(sig + a), yp - d5 * jnp.sin(sig + a)
    fx, fy = ex + L5 * jnp.cos(sig) - d0, ey + L5 * jnp.sin(sig)
    c3 = (ex**2 + ey**2 - L1**2 - L3**2) / (2 * L1 * L3)
    t3 = elbow1 * jnp.arccos(c3)
    t1 = jnp.arctan2(ey, ex) - jnp.arctan2(L3 * jnp.sin(t3), L1 + L3 * jnp.cos(t3))
    c4 = (fx**2 + fy**2 - L2**2 - L4**2) / (2 * L2 * L4)
    t4 = elbow2 * jnp.arccos(c4)
    t2 = jnp.arctan2(fy, fx) - jnp.arctan2(L4 * jnp.sin(t4), L2 + L4 * jnp.cos(t4))
    return jnp.stack([t1, t2, t3, t4, sig - t1 - t3])
