"""Published parameters of the GOLD C-Arm surgical positioning arm (plain data).

Source
------
D. C. W. Friedman, "Kinematic and Dynamic Analysis of a Surgical Robot Positioning
Arm", MS thesis, University of Washington, 2008 (OCR text at
``shared/seeds/001_359826c91ee7fc42.txt``): Table 2.1 (D-H parameters), Table 2.2
(lengths), Table 2.3 (mass properties), eq (2.28) (gravity), Section 2.2.1 "Joint
Limits", Section 2.2.5 (singular poses).

Only the GOLD arm is given.  Wherever the thesis prints ``±`` / ``∓`` the TOP sign is
the GOLD arm ("When either ± or ∓ is indicated, the top sign refers to the GOLD
C-Arm"), and that is the sign stored here.  This module imports only ``math`` and
``numpy`` and contains no formulas beyond unit conversion.

Joint vector (eq 2.14): ``q = (d1, theta2, theta3, theta4, theta5, theta6)``; d1 is the
prismatic rail joint (along Z_B, zero at the end of the rail nearest the patient's
feet, positive towards the head), the rest are revolute.

Units
-----
``PUBLISHED_PARAMS`` is SI (m, kg, kg m^2, m/s^2).  ``PUBLISHED_PARAMS_THESIS_UNITS``
holds the numbers exactly as printed (mm, kg, kg mm^2, mm/s^2).  SI = printed x factor:

=========  ======================================  ==========  ==========  ===========
key        thesis symbol                           where       printed     SI factor
=========  ======================================  ==========  ==========  ===========
L1..L5     L_1..L_5                                Table 2.2   mm          x 1e-3 -> m
m1..m6     m_i  (mass of Link i)                   Table 2.3   kg          x 1    -> kg
COMix      COM_ix (eq 2.23), COM of Link i in      Table 2.3   mm          x 1e-3 -> m
COMiy      link frame {i}                                      (GOLD sign)
COMiz
Iixx       I_ixx (eq 2.22), "Mass Moment of        Table 2.3   kg mm^2     x 1e-6 -> kg m^2
Iiyy       Inertia matrix centered at the origin
Iizz       of the link frame and aligned with the
           link frame axes"
Iixy       I_ixy, I_ixz, I_iyz (eq 2.22): the      Table 2.3   kg mm^2     x 1e-6 -> kg m^2
Iixz       printed off-diagonal entries, stored                (GOLD sign)
Iiyz       with the printed (GOLD) sign -- see
           the convention below
g          |g~| of eq (2.28), g~ = [0 9810 0 0]^T  eq 2.28     mm/s^2      x 1e-3 -> m/s^2
           (gravity along +Y_B)
=========  ======================================  ==========  ==========  ===========

(i = 1..6.)  Link i is "the portion of the C-Arm that falls between Joints i and
i+1"; its frame {i} is the D-H frame of Table 2.1.  L3, L4, L5 are only used by the
RAVEN port transform (eq 2.4).  The table lists I_i symmetric; the keys store the
upper triangle.

Product-of-inertia sign convention (IMPORTANT)
----------------------------------------------
The thesis's ``I_ixy, I_ixz, I_iyz`` are the product-of-inertia INTEGRALS

    I_ixy = + integral(x y dm),  I_ixz = + integral(x z dm),  I_iyz = + integral(y z dm)

about the link-frame origin, NOT the entries of the inertia tensor (the tensor's
off-diagonal entries are their NEGATIVES: tensor_xy = -I_ixy, ...).  The diagonal
entries I_ixx = integral(y^2 + z^2) dm etc. ARE the tensor's diagonal.
Evidence:

1. Eq (2.24) builds Yoshikawa's pseudo-inertia matrix H_i = integral(r r^T dm) (r
   homogeneous) with diagonal (-I_ixx + I_iyy + I_izz)/2 = integral(x^2 dm) etc. and
   off-diagonal entries I_ixy, I_ixz, I_iyz placed directly, i.e. it uses
   I_ixy = integral(x y dm).  Eqs (2.25)-(2.27) use only H_i, so every dynamic
   formula of the thesis inherits this convention.
2. Appendix A uses them that way, e.g. (A.2s)
   M55 = 1/2 (2 I5zz + I6xx + I6yy + (I6yy - I6xx) cos 2th6 - 2 I6xy sin 2th6):
   joint 5's axis in frame {6} is u = (sin th6, cos th6, 0), and u^T I_tensor u =
   (I6xx+I6yy)/2 + (I6yy-I6xx)/2 cos 2th6 + tensor_xy sin 2th6, so the printed
   "-I6xy" means tensor_xy = -I6xy.  Likewise (A.2t) M56 = -I6yz cos th6 - I6xz sin th6
   = u^T I_tensor z6 requires tensor_xz = -I6xz, tensor_yz = -I6yz.
3. Physical plausibility of Table 2.3 (central inertia = origin inertia minus the
   parallel-axis term must be positive definite): Link 3 is physically possible ONLY
   under this convention (with tensor_xz = +I3xz = -57919 the central tensor has an
   eigenvalue of -69369 kg mm^2; with tensor_xz = -I3xz its eigenvalues are 18743,
   75321, 76286).  Link 5 is possible under both, Links 2, 4, 6 are insensitive.
   Link 1, however, is physically impossible under this convention with the printed
   GOLD signs (central eigenvalues -102692, 108396, 268953 kg mm^2); flipping the sign
   of either COM1x or I1xy (i.e. one ± of the Table taken with the other arm's sign)
   makes it possible (69537, 96718, 108401).  See ``SUSPECT`` below.  Link 1's COM and
   inertia never enter Appendix A (the rail link only translates), only m1 does.

So to build a physical inertia tensor (e.g. for MuJoCo ``fullinertia`` about the frame
origin) use  [[Ixx, -Ixy, -Ixz], [-Ixy, Iyy, -Iyz], [-Ixz, -Iyz, Izz]]  with the
stored values -- and expect Link 1 to fail a positive-definiteness check unless the
suspected sign slip is corrected.

SUSPECT (data)
--------------
* Table 2.3, Link 1: the GOLD signs of COM1x (-48.9 mm) and I1xy (+87026 kg mm^2)
  are mutually inconsistent under the thesis's own convention (item 3 above).  Stored
  as printed.

D-H table (Table 2.1, modified / Craig D-H)
-------------------------------------------
Each row i = 1..6 gives (alpha_{i-1}, a_{i-1}, d_i, theta_i) for the Craig transform
(thesis eq 2.1, whose matrix is not legible in the OCR; the text cites [17] = Craig):

    {i-1}_i T = RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(theta_i) TransZ(d_i).

Printed (top sign = GOLD; GREEN in parentheses):

    i  a_{i-1}  alpha_{i-1}    d_i         theta_i
    1  0        0              d1(t)       0
    2  0        +pi/2 (-pi/2)  0           theta2(t)
    3  0        -pi/2          0           -pi/2 + theta3(t)
    4  L1       0              0           theta4(t)
    5  0        -pi/2 (+pi/2)  +L2 (-L2)   theta5(t)
    6  0        +pi/2 (-pi/2)  0           theta6(t)

Frame {0} is the base frame {B}; "the sixth link frame and the wrist frame are the
same" ({6} = {W}).  ``DH_TABLE`` stores, per row: ``alpha_prev`` (rad, float),
``a_prev`` and ``d`` as length SYMBOLS (``"0"``, ``"L1"``, ``"L2"``, ``"d1"``),
``theta`` as printed (string), ``theta_offset`` (rad, the constant added to the joint
variable), ``d_offset_symbol``/``a_prev_symbol`` for machine use, ``joint`` (the
variable name) and ``type``.

Joint limits (Section 2.2.1, "Joint Limits"), ``JOINT_LIMITS`` in SI
-------------------------------------------------------------------
* d1: "the linear rail ... allows for 2000mm of travel", zero at the foot end ->
  [0, 2.0] m.
* theta2, theta5, theta6: "joint limits defined at -180 and 180 deg" -> [-pi, pi].
* theta3: "For theta2 = 0, this limit is reached when theta3 = -84 deg or +116 deg"
  (self-collision of Links 1 and 3; pose dependent) -> [-84, 116] deg.
* theta4: "When theta3 is set to a slight negative angle, the limits reached by
  Joint 4 are theta4 = -178 deg and +66 deg" (pose dependent) -> [-178, 66] deg.
The theta3/theta4 limits are pose-dependent self-collision limits quoted for one
configuration, not hard stops.

Singular poses (Section 2.2.5), ``SINGULAR_POSES``
--------------------------------------------------
Each entry is a tuple of conditions (lhs, rhs) that must hold simultaneously for
det(B J) = 0 (eq 2.21), written with the thesis's shorthand C2 = cos th2,
S34 = sin(th3 + th4), etc.  ``SINGULAR_THETA3_SOLUTIONS`` transcribes the printed
roots of (S3 L1 ± C3 L2) = 0 (here ± is the sign inside that equation, not
GOLD/GREEN).
"""

import math

__all__ = [
    "PUBLISHED_PARAMS",
    "PUBLISHED_PARAMS_THESIS_UNITS",
    "PARAM_UNITS_SI",
    "PARAM_UNITS_THESIS",
    "SI_FACTOR",
    "DH_TABLE",
    "JOINT_NAMES",
    "JOINT_TYPES",
    "JOINT_LIMITS",
    "JOINT_LIMITS_NOTES",
    "SINGULAR_POSES",
    "SINGULAR_THETA3_SOLUTIONS",
]

M_PER_MM = 1.0e-3
KGM2_PER_KGMM2 = 1.0e-6
DEG = math.pi / 180.0

# ---------------------------------------------------------------------------
# Numbers exactly as printed (thesis units), GOLD (top) signs.
# ---------------------------------------------------------------------------

#: Table 2.2 (mm), Table 2.3 (kg, mm, kg mm^2), eq 2.28 (mm/s^2).
PUBLISHED_PARAMS_THESIS_UNITS = {
    # Table 2.2, lengths (mm)
    "L1": 350.0,
    "L2": 402.0,
    "L3": 15.0,
    "L4": 186.0,
    "L5": 253.0,
    # Table 2.3, Link 1: m1 = 11.96, COM1 = (∓48.9, 168.7, -0.35),
    # I1 = [[416488, ±87026, ∓99], [., 118753, -1029], [., ., 477372]]
    "m1": 11.96,
    "COM1x": -48.9,
    "COM1y": 168.7,
    "COM1z": -0.35,
    "I1xx": 416488.0,
    "I1xy": 87026.0,
    "I1xz": -99.0,
    "I1yy": 118753.0,
    "I1yz": -1029.0,
    "I1zz": 477372.0,
    # Link 2: m2 = 6.74, COM2 = (0, -24.4, -18.5),
    # I2 = [[32534, ∓0.4, ±2.8], [., 27790, -124], [., ., 21409]]
    "m2": 6.74,
    "COM2x": 0.0,
    "COM2y": -24.4,
    "COM2z": -18.5,
    "I2xx": 32534.0,
    "I2xy": -0.4,
    "I2xz": 2.8,
    "I2yy": 27790.0,
    "I2yz": -124.0,
    "I2zz": 21409.0,
    # Link 3: m3 = 6.92, COM3 = (±309.1, -9.9, -24.2),
    # I3 = [[25647, ∓12214, ∓57919], [., 739345, 201], [., ., 737133]]
    "m3": 6.92,
    "COM3x": 309.1,
    "COM3y": -9.9,
    "COM3z": -24.2,
    "I3xx": 25647.0,
    "I3xy": -12214.0,
    "I3xz": -57919.0,
    "I3yy": 739345.0,
    "I3yz": 201.0,
    "I3zz": 737133.0,
    # Link 4: m4 = 2.32, COM4 = (∓0.96, 153.1, 0.97),
    # I4 = [[70283, ∓409, ∓11.8], [., 4644, 153], [., ., 68649]]
    "m4": 2.32,
    "COM4x": -0.96,
    "COM4y": 153.1,
    "COM4z": 0.97,
    "I4xx": 70283.0,
    "I4xy": -409.0,
    "I4xz": -11.8,
    "I4yy": 4644.0,
    "I4yz": 153.0,
    "I4zz": 68649.0,
    # Link 5: m5 = 2.34, COM5 = (∓10.2, 10.6, -51.0),
    # I5 = [[15021, ∓222, ±1081], [., 15032, 187], [., ., 3922]]
    "m5": 2.34,
    "COM5x": -10.2,
    "COM5y": 10.6,
    "COM5z": -51.0,
    "I5xx": 15021.0,
    "I5xy": -222.0,
    "I5xz": 1081.0,
    "I5yy": 15032.0,
    "I5yz": 187.0,
    "I5zz": 3922.0,
    # Link 6: m6 = 0.34, COM6 = (0, 77.4, 0), I6 = diag(2203, 256, 2203)
    "m6": 0.34,
    "COM6x": 0.0,
    "COM6y": 77.4,
    "COM6z": 0.0,
    "I6xx": 2203.0,
    "I6xy": 0.0,
    "I6xz": 0.0,
    "I6yy": 256.0,
    "I6yz": 0.0,
    "I6zz": 2203.0,
    # eq 2.28: g~ = [0 9810 0 0]^T mm/s^2
    "g": 9810.0,
}


def _si_factor(key):
    if key.startswith("L") or key.startswith("COM"):
        return M_PER_MM
    if key.startswith("I"):
        return KGM2_PER_KGMM2
    if key.startswith("m"):
        return 1.0
    if key == "g":
        return M_PER_MM
    raise KeyError(key)


#: Multiplicative factor thesis units -> SI, per key (SI = printed * SI_FACTOR).
SI_FACTOR = {k: _si_factor(k) for k in PUBLISHED_PARAMS_THESIS_UNITS}

#: The published parameters in SI (m, kg, kg m^2, m/s^2), thesis symbols as keys.
#: Products of inertia keep the printed sign: Iixy = +integral(x y dm) (see docstring).
#: (Computed as printed / round(1/SI_FACTOR) so that e.g. 350 mm -> 0.35 exactly.)
PUBLISHED_PARAMS = {k: v / round(1.0 / SI_FACTOR[k]) for k, v in PUBLISHED_PARAMS_THESIS_UNITS.items()}

PARAM_UNITS_SI = {
    k: (
        "m"
        if (k.startswith("L") or k.startswith("COM"))
        else "kg m^2"
        if k.startswith("I")
        else "kg"
        if k.startswith("m")
        else "m/s^2"
    )
    for k in PUBLISHED_PARAMS
}
PARAM_UNITS_THESIS = {
    k: (
        "mm"
        if (k.startswith("L") or k.startswith("COM"))
        else "kg mm^2"
        if k.startswith("I")
        else "kg"
        if k.startswith("m")
        else "mm/s^2"
    )
    for k in PUBLISHED_PARAMS
}

# ---------------------------------------------------------------------------
# Table 2.1 (GOLD), modified (Craig) D-H.
# ---------------------------------------------------------------------------

JOINT_NAMES = ("d1", "theta2", "theta3", "theta4", "theta5", "theta6")
JOINT_TYPES = ("prismatic", "revolute", "revolute", "revolute", "revolute", "revolute")

#: One dict per row i = 1..6: alpha_{i-1} [rad], a_{i-1} [symbol], d_i [symbol],
#: theta_i [as printed] and machine-friendly offsets.  Lengths are symbols of
#: Table 2.2 (look them up in PUBLISHED_PARAMS); "d1" is the prismatic variable.
DH_TABLE = (
    {
        "i": 1,
        "alpha_prev": 0.0,
        "a_prev": "0",
        "d": "d1",
        "theta": "0",
        "theta_offset": 0.0,
        "joint": "d1",
        "type": "prismatic",
        "printed": ("0", "0", "d1(t)", "0"),
    },
    {
        "i": 2,
        "alpha_prev": +math.pi / 2,
        "a_prev": "0",
        "d": "0",
        "theta": "theta2",
        "theta_offset": 0.0,
        "joint": "theta2",
        "type": "revolute",
        "printed": ("0", "±pi/2", "0", "theta2(t)"),
    },
    {
        "i": 3,
        "alpha_prev": -math.pi / 2,
        "a_prev": "0",
        "d": "0",
        "theta": "-pi/2 + theta3",
        "theta_offset": -math.pi / 2,
        "joint": "theta3",
        "type": "revolute",
        "printed": ("0", "-pi/2", "0", "-pi/2 + theta3(t)"),
    },
    {
        "i": 4,
        "alpha_prev": 0.0,
        "a_prev": "L1",
        "d": "0",
        "theta": "theta4",
        "theta_offset": 0.0,
        "joint": "theta4",
        "type": "revolute",
        "printed": ("L1", "0", "0", "theta4(t)"),
    },
    {
        "i": 5,
        "alpha_prev": -math.pi / 2,
        "a_prev": "0",
        "d": "L2",
        "theta": "theta5",
        "theta_offset": 0.0,
        "joint": "theta5",
        "type": "revolute",
        "printed": ("0", "∓pi/2", "±L2", "theta5(t)"),
    },
    {
        "i": 6,
        "alpha_prev": +math.pi / 2,
        "a_prev": "0",
        "d": "0",
        "theta": "theta6",
        "theta_offset": 0.0,
        "joint": "theta6",
        "type": "revolute",
        "printed": ("0", "±pi/2", "0", "theta6(t)"),
    },
)

# ---------------------------------------------------------------------------
# Joint limits (Section 2.2.1), SI.
# ---------------------------------------------------------------------------

JOINT_LIMITS = {
    "d1": (0.0, 2000.0 * M_PER_MM),
    "theta2": (-180.0 * DEG, 180.0 * DEG),
    "theta3": (-84.0 * DEG, 116.0 * DEG),
    "theta4": (-178.0 * DEG, 66.0 * DEG),
    "theta5": (-180.0 * DEG, 180.0 * DEG),
    "theta6": (-180.0 * DEG, 180.0 * DEG),
}

JOINT_LIMITS_NOTES = {
    "d1": "2000 mm of rail travel in the lab setup; zero at the foot end, + towards the head",
    "theta2": "full revolution, limits defined at -180/180 deg (likely reduced later)",
    "theta3": "self-collision Links 1/3, quoted for theta2 = 0: -84 deg / +116 deg",
    "theta4": "pose dependent; quoted for theta3 slightly negative: -178 deg / +66 deg",
    "theta5": "full revolution, limits defined at -180/180 deg (likely reduced later)",
    "theta6": "full revolution, limits defined at -180/180 deg (likely reduced later)",
}

# ---------------------------------------------------------------------------
# Singular poses (Section 2.2.5).  Any one row => det(B J(Theta)) = 0 (eq 2.21).
# ---------------------------------------------------------------------------

SINGULAR_POSES = (
    (("C2", "0"), ("S3", "0")),
    (("S2", "0"), ("C4", "0")),
    (("S2", "0"), ("C34", "0")),
    (("S2", "0"), ("C5", "0")),
    (("C2", "0"), ("S5", "0")),
    (("S3", "0"), ("C4", "0")),
    (("S3", "0"), ("C5", "0")),
    (("C4", "0"), ("S5", "0")),
    (("C34", "0"), ("S5", "0")),
    (("C2", "0"), ("C3", "0"), ("S4", "L1/L2")),
    (("C3", "0"), ("S4", "L1/L2"), ("C5", "0")),
    (("S2", "0"), ("C3", "0"), ("S4", "0")),
    (("C3", "0"), ("S4", "0"), ("S5", "0")),
    (("C2", "0"), ("C4", "1"), ("S3*L1 + C3*L2", "0")),
    (("C4", "1"), ("C5", "0"), ("S3*L1 + C3*L2", "0")),
    (("C2", "0"), ("C4", "-1"), ("S3*L1 - C3*L2", "0")),
    (("C4", "-1"), ("C5", "0"), ("S3*L1 - C3*L2", "0")),
)

#: "The equation (S3 L1 ± C3 L2) = 0 has two solutions:
#:  theta3 = atan2(±L2, -L1) and theta3 = atan2(∓L2, L1)."
SINGULAR_THETA3_SOLUTIONS = {
    "S3*L1 + C3*L2 = 0": ("atan2(L2, -L1)", "atan2(-L2, L1)"),
    "S3*L1 - C3*L2 = 0": ("atan2(-L2, -L1)", "atan2(L2, L1)"),
}
