"""Published closed-form kinematics and dynamics of the GOLD C-Arm positioning arm.

Source
------
D. C. W. Friedman, "Kinematic and Dynamic Analysis of a Surgical Robot Positioning
Arm", MS thesis, University of Washington, 2008 (OCR text at
``shared/seeds/001_359826c91ee7fc42.txt``): eqs (2.3)-(2.6), (2.19), (2.21),
(2.24)-(2.29) and Appendix A (A.1 inertia matrix, A.2 centrifugal/Coriolis terms,
A.3 gravity terms, A.4 torque equations).

This module is an ORACLE.  It transcribes the formulas *as printed* and imports
nothing from ``dynamo`` (only ``math``, ``numpy``, ``jax``, ``jax.numpy``).  Nothing
is derived; printed formulas are kept even where they look wrong (see SUSPECT).

Conventions
-----------
* GOLD arm only: wherever the thesis prints ``±``/``∓`` the TOP sign is used.
  Appendix A is printed for the GOLD arm only.
* ``q = (d1, theta2, theta3, theta4, theta5, theta6)`` (eq 2.14), shape (6,):
  d1 in metres (prismatic, along Z_B), the rest in radians.  ``qd`` shape (6,):
  m/s, rad/s.  Single unbatched states; every function is pure ``jax.numpy`` and
  works under ``jit``/``vmap``/``grad`` in float64.
* ``params``: a mapping in SI keyed by the thesis's symbols (``L1..L5``, ``m1..m6``,
  ``COMix/COMiy/COMiz``, ``Iixx Iixy Iixz Iiyy Iiyz Iizz``, ``g``) as in
  ``dynamo.systems.carm_params.PUBLISHED_PARAMS`` (not imported here).  The
  products of inertia ``Iixy`` etc. are the thesis's ones: +integral(x y dm) about
  the link-frame origin (the inertia TENSOR entry is their negative); see the
  docstring of ``carm_params``.
* Units: every function converts ``params`` (and d1, d1-dot) to the thesis's units
  at the top (mm, kg, kg mm^2, g~ in mm/s^2), evaluates the printed formula there,
  and converts the result back to SI; each docstring states the conversion.
  Angles and angular rates are unit-free in both systems.
* Frames: {B} base frame (X_B towards the centre of the patient, Z_B towards the
  head; gravity along +Y_B, eq 2.28), {1}..{6} the D-H link frames of Table 2.1,
  {W} = {6} the wrist frame, {P} the RAVEN base frame at the MIS port (eq 2.4).
* Dynamics (eq 2.29): tau = M(Theta) Theta'' + V(Theta, Theta') + G(Theta).
* Appendix shorthand: C2 = cos th2, S34 = sin(th3 + th4), S5^2 = sin^2 th5,
  C55 = cos 2th5, C4-5 = cos(th4 - th5), C3344-566 = cos(2th3 + 2th4 - th5 - 2th6):
  every digit before the '-' adds that joint angle, every digit after it
  subtracts it (the OCR drops most minus signs inside the list of examples).

What is implemented
-------------------
=======================  ==========  ==================================================
function                 equation    notes
=======================  ==========  ==================================================
base_to_frame2           (2.3b)      {B}->{2}
frame2_to_wrist          (2.3c)      {2}->{W}
forward_kinematics       (2.3a)      {B}->{W} = (2.3b)(2.3c)
wrist_pose               (2.6)       (X, Y, Z, alpha, beta, gamma), ZYZ Euler angles
raven_port_transform     (2.4)       {W}->{P} (constant)
base_to_port             (2.5)       {B}->{P}
jacobian                 (2.19)      base-frame Jacobian, rows (v; omega)
jacobian_determinant     (2.21)
mass_matrix              (A.2a-u)    M22, M23 (and M32) ILLEGIBLE -> NaN
coriolis_vector          (A.3a-f)    all six V_i ILLEGIBLE -> NaN (see below)
v6_best_reading          (A.3f)      best reading of V6, with its one unresolved term
                                     as an explicit switch; NOT used by
                                     coriolis_vector
gravity_vector           (A.4a-f)
pseudo_inertia           (2.24)      H_i, thesis units
mass_matrix_eq2_25       (2.25)      general (Yoshikawa) form, evaluated numerically
coriolis_vector_eq2_26   (2.26)      general form, evaluated numerically
gravity_vector_eq2_27    (2.27)      general form; ``com_homogeneous`` selects the
                                     4th component of COM_j (1 or 0; see SUSPECT)
=======================  ==========  ==================================================

The eq (2.25)-(2.27) functions need the link transforms 0_kT; they are built from
Table 2.1 with the Craig transform that eq (2.1) refers to ("computed using the D-H
parameters [17]"; the matrix of eq 2.1 itself is missing from the OCR text).  They are
the thesis's printed general method, not the Appendix closed forms.

Reconstructions of ambiguous / garbled OCR (what OCR shows -> what is used, why)
-------------------------------------------------------------------------------
R1. (2.6d) OCR ``alpha = tan 2 (T23, T13)`` -> atan2(T23, T13) (2.6e-g use atan2).
R2. (2.6g) OCR ``gamma = atan2(T21, T22) - alpha T33`` -> used literally:
    gamma = atan2(T21, T22) - alpha*T33 (selected when T13^2 + T23^2 == 0).
R3. (A.2b) M12, m4 group: OCR ``(COM4x C2 S34 + COM4y C2 C34 m4 - COM4z S2 +
    C2 S3 L1) m4`` -> the inner ``m4`` dropped: the copy in tau1 (A.5a, theta2''
    coefficient) lists ``+COM4y C2 C34 m4 - COM4z S2 m4 +
    COM4x C2 S34 m4 + C2 S3 L1 m4`` (one m4 per term).
R4. (A.2c) M13, m5 group: OCR ``... - COM5z S34 + C3 L1 m5 - S34 L2) m5`` -> inner
    ``m5`` dropped (tau1 copy: ``+ C3 L1 m5 - S34 L2 m5``).  The COM6y group's
    stray ``)`` after ``(S3 S4 C5 S6)`` ignored (tau1 copy: -COM6y C4C6S3 -COM6y
    C3C6S4 -COM6y C3C4C5S6 +COM6y C5S3S4S6).
R5. (A.2d) M14: OCR closes ``... - S34 L2)) m6``; read as the m6 group times m6
    (tau1 copy: every m6 term carries its own m6).
R6. (A.2e) M15: OCR ``COM5y (C2 S5 - S2 S34 C - 5)`` -> ``C5`` (tau1 copy:
    ``-(S2 S34 (COM5y C5 + COM5x S5) + C2 (COM5x C5 - COM5y S5)) m5``, identical
    after expansion).
R7. (A.2f) M16: OCR's COM6x group ends ``- S2 C3 S4 C5 C6``; the tau1 copy (A.5a,
    theta6'' coefficient) gives ``C3 S2 (C4 (COM6x C6 - COM6y S6) - C5 S4 (COM6y C6
    + COM6x S6))``, i.e. ``- S2 C3 S4 C5 S6`` for the COM6x group.  Used the tau1
    copy (the A.2f reading would repeat the COM6y group's ``- S2 C3 S4 C5 C6``).
    All other M16 terms agree between the two copies.
R8. (A.2i) M24: (a) in the S3 branch OCR shows ``4 S5^2 (I5xy - I6xz C6) + I6yz S6``
    -> ``4 S5^2 (I5xy - I6xz C6 + I6yz S6)`` (the C3 branch and the tau4 copy show
    it so).  (b) in the C3 branch OCR shows ``2 C5 (I5yz - I6yz C6 - I6yz S6)`` ->
    ``... - I6xz S6`` (tau4 copy, A.5d: ``2C5(I5yz - I6yz C6 - I6xz S6)``; the S3
    branch has ``2 I6xz S6`` in the same slot).
R9. (A.2l) M33: OCR parenthesises ``(-COM5z S4 - L2 S4) + C4 (COM5x C5 - COM5y S5))
    m5`` and ``C4 (COM6z S5) + C5 (...)``; read as the m5 group
    ``(-COM5z S4 - L2 S4 + C4 (COM5x C5 - COM5y S5)) m5`` and the m6 group
    ``(-S4 (COM6y C6 + COM6x S6) + C4 (COM6z S5 + C5 (COM6x C6 - COM6y S6)) - S4 L2)
    m6`` (OCR puts closing parentheses at line ends throughout; the same groups
    appear in G3/G4 and M34).
R10. (A.2m) M34: the tail after ``+ 4 L1 (`` is garbled (repetition loop).  Its
    legible fragments (``(COM4x C4 - COM4y S4) m4 + (-COM5z S4 - L2 S4 + C4 (COM5x
    C5 ...``, ``C4 (COM6z S5 + C5 (COM6x C6 ...``, ``(COM6y C6 + COM6x S6)``) are
    those of the L1 group of M33 (R9); used that group.  M34's inertia group shows
    ``+ 4 I6xz S55-6 + 4 I6xz S55-6 + 4 I6xz S556 + 4 I6xz S556`` -> same as R11.
    MODERATE confidence.
R11. (A.2p) M44 (and M34): the inertia group ends ``- 8 I5xy S55 + 2 I6xy S55-66 +
    4 I6xz S55-6 + 4 I6xz S55-6 + 4 I6xz S556``; the identical group printed in
    M33 reads ``... + 4 I6xz S55-6 + 4 I6xy S66 - 2 I6xy S5566 + 4 I6xz S556``, and
    the same group appears negated in A.3b/A.5b/A.5d (``... - 4 I6xz S55-6 - 4 I6xy
    S66 + 2 I6xy S5566 - 4 I6xz S556``).  Used the M33 form (the duplicated
    ``4 I6xz S55-6`` is an OCR repetition that overwrote ``4 I6xy S66 - 2 I6xy
    S5566``).  M34/M44/M33 then share one group, as their printed structure
    (M33 = M44 + I3zz + L1 terms) indicates.
R12. (A.2t) M56: OCR ``I_{6uz}`` -> I6yz (tau6 copy: ``-(I6yz C6 + I6xz S6)``).
R13. (A.4c) G3: OCR ``(C34 (COM6y C6) + (COM6x S6) + ...)`` -> C34 (COM6y C6 +
    COM6x S6) (line-end parenthesis; same group in G4 and tau3/tau4).
R14. (A.4d) G4: OCR ``S34 (COM5x C5)) m5`` (``- COM5y S5`` lost) and ``S34 (COM6z
    S5) + C5 (...)``; the tau4 copy (A.5d) reads ``(COM5z C34 + S34 (COM5x C5 -
    COM5y S5)) m5 + (C34 (COM6y C6 + COM6x S6) + S34 (COM5z S5 + C5 (COM6x C6 -
    COM6y S6))) m6`` (its ``COM5z S5`` is in turn a misprint of the ``COM6z S5`` of
    G3/tau3).  Used  (COM5z C34 + S34 (COM5x C5 - COM5y S5)) m5 +
    (C34 (COM6y C6 + COM6x S6) + S34 (COM6z S5 + C5 (COM6x C6 - COM6y S6))) m6.
R15. G: the printed literal 9810 is g~ of eq (2.28) in mm/s^2; the code uses
    ``g_mm = params["g"] * 1000`` (identical for the published g = 9.81 m/s^2).
R16. (A.3f) V6 (only in ``v6_best_reading``): index misreads resolved with the two
    other printed copies of the same group (the theta6' group of V2 in A.3b and
    of tau2 in A.5b): ``-2 I6xy C33445-66`` -> C334455-66, ``-2 I6xz C33445-6`` ->
    C334455-6 (both other copies; and C33445-66 / C33445-6 already occur as separate
    terms, which a simplified Mathematica sum never repeats), ``+2 I6xz C334456``
    -> C3344556 (both other copies); a dangling ``+ 2 I6xy`` at a line end (no
    counterpart in either copy) dropped; ``C4 C5 (COM6y C6 + COM6y S6)`` ->
    ``COM6x S6`` and ``-2 C3 (COM6y C6 S3 S4 S66 + COM6x S6)`` -> ``-2 C3 (COM6y C6
    + COM6x S6)`` (tau6 copy, A.5f); ``S3 (C4 (I6zz + I6xy C66 + I6xy S66)) + S4
    (I6zz + I6xy S66) + (I6xx - I6yy) C66 + 2 I6xy S66)`` -> ``S3 (C4 (I6zz +
    (I6xx - I6yy) C66 + 2 I6xy S66) + S4 (...))`` (tau6 copy); theta4'theta5'
    coefficient ``2 (2 C5 (I6xz C6 - I6yz S6) - S5 (I6zz C6 - I6yz S6)) + ...`` ->
    ``2 (2 C5 (I6xz C6 - I6yz S6) - S5 (I6zz + (I6yy - I6xx) C66 - 2 I6xy S66))``
    (tau6 copy); the printed ``1/4(...) theta4'^2 + (...) theta5'^2 + 2(...)
    theta4' theta5'`` are read as inside the ``16( ... )`` bracket opened before
    the theta3' group (no closing parenthesis intervenes; the final one closes it;
    the closing parenthesis of the outer ``1/32(`` is missing in print).

ILLEGIBLE (returned as NaN; not invented)
-----------------------------------------
* M22 (A.2h) [and M22 in tau2, A.5b]: A.2h is legible only up to the link-5 part
  (and even there shows ``2 COM5z C34 (S3 L1 + 2 C34 L2) + (S3 L1 + 2 C34 L2)^2``,
  which cannot be checked against a second copy); its link-6 part and the I5/I6
  terms are a repetition-garbled tail.  The tau2 copy (theta2'' coefficient) gives
  the inertia part legibly (``1/16 (32 C34^2 (m5+m6) L2^2 + ... + 32 I2zz + 16 I3xx
  + ...)``) but its L1 part is lost.  No complete reading exists.
* M23 = M32 (A.2g) [and the theta3'' coefficient of tau2 / theta2'' of tau3]: A.2g
  is a repetition loop after ~25 terms; the tau2 copy is nearly complete but
  contains a ~100-fold repetition of ``+ 4 I4xz S3 S4`` (which may have swallowed
  terms) and a garbled ending (``(COM5y C5 + COM5x C5 + S5 (COM6y S6 - ...``,
  ``COM4x m4`` vs ``COM4z m4``); the tau3 copy is garbled throughout.
* V1 (A.3a): the OCR of A.3a starts in the middle (at the m4 theta3'^2 term); the
  missing theta2'^2 terms are in the tau1 copy but its theta2' theta3..6 cross
  terms are a repetition loop.  The legible tail also conflicts with tau1 (e.g.
  A.3a's second m6 group is labelled theta5'^2, tau1's theta6'^2).
* V2 (A.3b): interleaved with repetition loops (e.g. ``16 I4xx S3344`` x5,
  ``I6yy S33445566`` x20); not recoverable.
* V3 (A.3c): inertia part truncated (``... 4 I4xz S34 \\dots``, then garbled
  block); the later theta3/theta4/theta5 groups are legible but incomplete.
* V4 (A.3d): printed prefactor ``1/29`` (probably 1/32) and a repetition-garbled
  middle (``2 I6xy C66 S5^2 - ...`` x10).
* V5 (A.3e): truncated mid-term (``... S5 (COM6y S6 - CO``) followed by a garbled
  block.
* V6 (A.3f): everything is legible or resolvable (R16) EXCEPT one term of the
  theta3'^2 coefficient: ``16((-2 I6xy C66 S5^2 + 2 I6xy S66 ...`` in A.3f vs
  ``16((-2 I6xy C66 S5^2 + 2 I6yz S66 ...`` in tau6 (A.5f); both copies are
  garbled right after it.  ``coriolis_vector`` therefore returns NaN for V6 too;
  ``v6_best_reading`` exposes the three possibilities (I6xy / I6yz / term absent).
  (With the published parameters I6xy = I6yz = 0, so the three coincide; see S5.)

Cross-check (informative; nothing was changed because of it)
-----------------------------------------------------------
The reconstructions above were chosen from the printed copies alone.  Evaluated
afterwards with the published parameters at 256 random states, every transcribed
M entry (all but M22, M23) equals the thesis's own general formula eq (2.25)
(``mass_matrix_eq2_25``) to <= 6e-15 relative; G5, G6 equal eq (2.27); G3, G4
equal eq (2.27) only with the COM padded by 0 (S1); V6 (best reading) equals
eq (2.26) except the theta3' theta5' term (S5).  With non-zero link-6 products of
inertia (I6xy, I6xz, I6yz, COM6x, COM6z perturbed) the transcribed M entries still
equal eq (2.25) (<= 2e-15 abs), and of the three readings of the ambiguous V6 term
only "term absent" (``s66_term=None``) agrees with eq (2.26).

SUSPECT (printed as such; transcribed unchanged)
------------------------------------------------
S1. Gravity (A.4c, A.4d): G3 and G4 contain NO L1 or L2 terms, although joint 3's
    axis is horizontal (z3 = y2 = (-S2, 0, C2) in {B}) and the origins of frames
    4..6 are offset from it by L1 (and L2).  This is what eq (2.27) gives if COM_j
    is padded to a 4-vector with a 0 (rotation-only) instead of a 1; with the
    homogeneous 1 the frame-origin translation terms (m4+m5+m6) L1 ... and
    (m5+m6) L2 ... appear.  G5 and G6 are unaffected (origins 5, 6 lie on
    axes 5, 6).  ``gravity_vector`` keeps the printed form; compare with
    ``gravity_vector_eq2_27(com_homogeneous=1.0 / 0.0)``.
S2. (A.4 preamble) "The formulas ... have been multiplied by 10^-6, and therefore
    have units N m" -- applied to tau1 too, but tau1 (prismatic) is in
    kg mm/s^2 and needs 10^-3 to become N.  (Here M, V, G are converted entry by
    entry; tau is not transcribed.)
S3. Table 2.3 Link 1 data (see carm_params): physically inconsistent under the
    thesis's own product-of-inertia convention; irrelevant to Appendix A (Link 1
    only translates; only m1 appears there).
S4. (A.3d) V4's printed prefactor ``1/29`` (all sibling entries use 1/16 or 1/32).
S5. (A.3f) V6 as read (``v6_best_reading``): the theta3' theta5' term is printed as
    ``16 ( ... + (2 C5 (I6xz C6 - I6yz S6) - S5 (...)) th5' ) th3' / 32`` in both
    copies (A.3f and tau6, A.5f), i.e. with HALF the weight of the analogous
    theta4' theta5' term ``16 * 2 (same bracket) th4' th5' / 32``.  Evaluating the
    thesis's own eq (2.26) gives exactly twice the printed theta3' theta5' term
    (all other V6 terms agree with eq 2.26 to ~1e-17 N m).  Not changed.
S6. (2.6g) ``gamma = atan2(T21, T22) - alpha T33``: for beta = 0 (T33 = 1) this is the
    usual gamma = atan2(r21, r22) - alpha; transcribed literally.
"""

import math

import numpy as np
import jax
import jax.numpy as jnp

__all__ = [
    "MM_PER_M",
    "KGMM2_PER_KGM2",
    "ILLEGIBLE_M_ENTRIES",
    "ILLEGIBLE_V_ENTRIES",
    "base_to_frame2",
    "frame2_to_wrist",
    "forward_kinematics",
    "wrist_pose",
    "raven_port_transform",
    "base_to_port",
    "jacobian",
    "jacobian_determinant",
    "mass_matrix",
    "coriolis_vector",
    "v6_best_reading",
    "gravity_vector",
    "pseudo_inertia",
    "mass_matrix_eq2_25",
    "coriolis_vector_eq2_26",
    "gravity_vector_eq2_27",
]

MM_PER_M = 1000.0  # mm per m
KGMM2_PER_KGM2 = 1.0e6  # kg mm^2 per kg m^2
_M_PER_MM = 1.0 / MM_PER_M
_KGM2_PER_KGMM2 = 1.0 / KGMM2_PER_KGM2

#: 0-based (row, col) of mass-matrix entries that are illegible (NaN), both halves.
ILLEGIBLE_M_ENTRIES = ((1, 1), (1, 2), (2, 1))
#: 0-based indices of V entries that are illegible (NaN): all of them.
ILLEGIBLE_V_ENTRIES = (0, 1, 2, 3, 4, 5)

# Output scaling thesis -> SI for generalized-force-like vectors (G, V):
# index 0 (prismatic d1): kg mm / s^2 -> N (x 1e-3);
# indices 1..5 (revolute): kg mm^2 / s^2 -> N m (x 1e-6).
_FORCE_SCALE = np.array([1e-3, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6])
# Per-coordinate length scale: M_ij(SI) = M_ij(thesis) * s_i * s_j with
# s = (1, 1e-3, ..., 1e-3):  M11 kg -> kg;  M1j kg mm -> kg m;  Mij kg mm^2 -> kg m^2.
_COORD_SCALE = np.array([1.0, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3])


def _thesis_units(params):
    """``params`` (SI) -> dict in the thesis's units (mm, kg, kg mm^2, mm/s^2)."""
    out = {}
    for k, v in params.items():
        if k.startswith("L") or k.startswith("COM"):
            out[k] = v * MM_PER_M
        elif k.startswith("I"):
            out[k] = v * KGMM2_PER_KGM2
        elif k == "g":
            out[k] = v * MM_PER_M
        else:  # masses (kg)
            out[k] = v
    return out


class _Trig:
    """C('34') = cos(th3 + th4), S('3344-566') = sin(2th3 + 2th4 - th5 - 2th6), ..."""

    def __init__(self, q):
        self._th = {str(i + 1): q[i] for i in range(1, 6)}

    def angle(self, code):
        pos, _, neg = code.partition("-")
        a = 0.0
        for ch in pos:
            a = a + self._th[ch]
        for ch in neg:
            a = a - self._th[ch]
        return a

    def C(self, code):
        return jnp.cos(self.angle(code))

    def S(self, code):
        return jnp.sin(self.angle(code))


def _mat(rows):
    return jnp.stack([jnp.stack([jnp.asarray(x) for x in r]) for r in rows])


# ---------------------------------------------------------------------------
# Kinematics, eqs (2.3)-(2.6)
# ---------------------------------------------------------------------------


def base_to_frame2(q, params):
    """{B}->{2} transform, eq (2.3b), GOLD signs.

    Printed (thesis units; top sign GOLD)::

        [[C2, -S2, 0, 0], [0, 0, ∓1, 0], [±S2, ±C2, 0, d1], [0, 0, 0, 1]]

    Args:
      q: (6,) joint vector (d1 in m, angles in rad).
      params: unused (kept for a uniform signature).
    Returns:
      (4, 4); translation converted mm -> m (x 1e-3), rotation unitless.
    """
    del params
    q = jnp.asarray(q)
    d1 = q[0] * MM_PER_M
    c2, s2 = jnp.cos(q[1]), jnp.sin(q[1])
    z = jnp.zeros_like(c2)
    o = jnp.ones_like(c2)
    T = _mat([[c2, -s2, z, z], [z, z, -o, z], [s2, c2, z, d1], [z, z, z, o]])
    return T.at[:3, 3].multiply(_M_PER_MM)


def frame2_to_wrist(q, params):
    """{2}->{W} transform, eq (2.3c), GOLD signs.

    Printed (thesis units; top sign GOLD)::

        [[S34 C5 C6 + C34 S6, C34 C6 - S34 C5 S6, ±S34 S5, S3 L1 + C34 L2],
         [∓S5 C6,             ±S5 S6,             C5,      0            ],
         [C34 C5 C6 - S34 S6, -S34 C6 - C34 C5 S6, ±C34 S5, C3 L1 - S34 L2],
         [0, 0, 0, 1]]

    Args:
      q: (6,) joint vector.  params: needs L1, L2 (m).
    Returns:
      (4, 4); translation mm -> m (x 1e-3).
    """
    q = jnp.asarray(q)
    p = _thesis_units(params)
    L1, L2 = p["L1"], p["L2"]
    t = _Trig(q)
    S3, C3 = t.S("3"), t.C("3")
    S34, C34 = t.S("34"), t.C("34")
    S5, C5 = t.S("5"), t.C("5")
    S6, C6 = t.S("6"), t.C("6")
    z = jnp.zeros_like(S3)
    o = jnp.ones_like(S3)
    T = _mat(
        [
            [S34 * C5 * C6 + C34 * S6, C34 * C6 - S34 * C5 * S6, S34 * S5, S3 * L1 + C34 * L2],
            [-S5 * C6, S5 * S6, C5, z],
            [C34 * C5 * C6 - S34 * S6, -S34 * C6 - C34 * C5 * S6, C34 * S5, C3 * L1 - S34 * L2],
            [z, z, z, o],
        ]
    )
    return T.at[:3, 3].multiply(_M_PER_MM)


def forward_kinematics(q, params):
    """{B}->{W} transform, eq (2.3a): B_W T = B_2 T (2.3b) @ 2_W T (2.3c).

    ({W} = {6}: "for the C-Arm, the sixth link frame and the wrist frame are the same".)

    Args:
      q: (6,) joint vector.  params: needs L1, L2 (m).
    Returns:
      (4, 4) homogeneous transform, translation in metres.
    """
    return base_to_frame2(q, params) @ frame2_to_wrist(q, params)


def wrist_pose(q, params):
    """Wrist pose (X, Y, Z, alpha, beta, gamma), eq (2.6), from T = eq (2.3a).

    X = T14, Y = T24, Z = T34 (2.6a-c);  alpha = atan2(T23, T13) (2.6d);
    beta = atan2(sqrt(T13^2 + T23^2), T33) (2.6e);  gamma = atan2(T32, -T31) (2.6f);
    if T13^2 + T23^2 == 0:  gamma = atan2(T21, T22) - alpha T33 (2.6g, literal).
    ZYZ Euler angles about the base frame's moving axes (Z_B, Y_B', Z_B'').

    Returns:
      (6,): X, Y, Z in m (T is already SI), alpha, beta, gamma in rad.
      (Gradients are not finite at T13 = T23 = 0 because of the sqrt.)
    """
    T = forward_kinematics(q, params)
    alpha = jnp.arctan2(T[1, 2], T[0, 2])
    beta = jnp.arctan2(jnp.sqrt(T[0, 2] ** 2 + T[1, 2] ** 2), T[2, 2])
    degenerate = (T[0, 2] ** 2 + T[1, 2] ** 2) == 0.0
    gamma = jnp.where(
        degenerate,
        jnp.arctan2(T[1, 0], T[1, 1]) - alpha * T[2, 2],
        jnp.arctan2(T[2, 1], -T[2, 0]),
    )
    return jnp.stack([T[0, 3], T[1, 3], T[2, 3], alpha, beta, gamma])


def raven_port_transform(params):
    """{W}->{P} (wrist to RAVEN base frame at the MIS port), eq (2.4), GOLD sign.

    Printed (mm)::  [[0, 1, 0, -L3], [0, 0, -1, L5], [-1, 0, 0, ∓L4], [0, 0, 0, 1]]

    Args:
      params: needs L3, L4, L5 (m).
    Returns:
      (4, 4); translation mm -> m.
    """
    p = _thesis_units(params)
    L3, L4, L5 = (jnp.asarray(p[k]) * 1.0 for k in ("L3", "L4", "L5"))
    z = jnp.zeros_like(L3)
    o = jnp.ones_like(L3)
    T = _mat([[z, o, z, -L3], [z, z, -o, L5], [-o, z, z, -L4], [z, z, z, o]])
    return T.at[:3, 3].multiply(_M_PER_MM)


def base_to_port(q, params):
    """{B}->{P}, eq (2.5): B_P T = B_2 T  2_W T  W_P T.  (4, 4), translation in m."""
    return base_to_frame2(q, params) @ frame2_to_wrist(q, params) @ raven_port_transform(params)


# ---------------------------------------------------------------------------
# Jacobian, eqs (2.19), (2.21)
# ---------------------------------------------------------------------------


def jacobian(q, params):
    """Base-frame Jacobian B J(Theta), eq (2.19), GOLD signs.

    B nu = B J(Theta) Theta-dot (eq 2.20) with B nu = (B v_W ; B omega_W) (eq 2.16):
    rows 0-2 the linear velocity of the wrist-frame origin, rows 3-5 the angular
    velocity of the wrist, both expressed in the base frame {B}; columns follow
    Theta = (d1, th2, ..., th6) (eq 2.14).

    Printed (top sign GOLD)::

      [[0, -S2 (S3L1 + C34L2), C2 (C3L1 - S34L2), -C2 S34 L2, 0, 0],
       [0, 0, ±S3L1 ± C34L2, ±C34 L2, 0, 0],
       [1, ±C2 (S3L1 + C34L2), ±S2 (C3L1 - S34L2), ∓S2 S34 L2, 0, 0],
       [0, 0, -S2, -S2, ±C2 C34, ±C2 S34 S5 - S2 C5],
       [0, ∓1, 0, 0, S34, -C34 S5],
       [0, 0, ±C2, ±C2, S2 C34, ±C2 C5 + S2 S34 S5]]

    Units: rows 0-2 x columns 1-5 are mm (per rad) -> m (x 1e-3); the d1 column is
    unitless (m/s per m/s); rows 3-5 are unitless (rad/s per rad/s; 0 for d1).
    Returns (6, 6).
    """
    q = jnp.asarray(q)
    p = _thesis_units(params)
    L1, L2 = p["L1"], p["L2"]
    t = _Trig(q)
    S2, C2 = t.S("2"), t.C("2")
    S3, C3 = t.S("3"), t.C("3")
    S34, C34 = t.S("34"), t.C("34")
    S5, C5 = t.S("5"), t.C("5")
    z = jnp.zeros_like(S2)
    o = jnp.ones_like(S2)
    J = _mat(
        [
            [z, -S2 * (S3 * L1 + C34 * L2), C2 * (C3 * L1 - S34 * L2), -C2 * S34 * L2, z, z],
            [z, z, S3 * L1 + C34 * L2, C34 * L2, z, z],
            [o, C2 * (S3 * L1 + C34 * L2), S2 * (C3 * L1 - S34 * L2), -S2 * S34 * L2, z, z],
            [z, z, -S2, -S2, C2 * C34, C2 * S34 * S5 - S2 * C5],
            [z, -o, z, z, S34, -C34 * S5],
            [z, z, C2, C2, S2 * C34, C2 * C5 + S2 * S34 * S5],
        ]
    )
    return J.at[:3, 1:].multiply(_M_PER_MM)


def jacobian_determinant(q, params):
    """det{B J(Theta)}, eq (2.21), GOLD signs.

    Printed:  L1 (±S2 S3^2 S5 L1 + C34 (C2 C4 C5 ± S2 S3 S5) L2)   [mm^2]

    Returns:
      scalar in m^2 (mm^2 x 1e-6); equals det(jacobian(q)) if (2.19) and (2.21) agree.
    """
    q = jnp.asarray(q)
    p = _thesis_units(params)
    L1, L2 = p["L1"], p["L2"]
    t = _Trig(q)
    S2, C2 = t.S("2"), t.C("2")
    S3 = t.S("3")
    C4 = t.C("4")
    C34 = t.C("34")
    S5, C5 = t.S("5"), t.C("5")
    det = L1 * (S2 * S3**2 * S5 * L1 + C34 * (C2 * C4 * C5 + S2 * S3 * S5) * L2)
    return det * _M_PER_MM**2


# ---------------------------------------------------------------------------
# Inertia matrix, Appendix A.1 (A.2a-u)
# ---------------------------------------------------------------------------


def _mass_matrix_thesis(q, p):
    """Upper triangle of M (A.2a-u) in thesis units; dict {(i, j): value}, 1-based."""
    t = _Trig(q)
    C, S = t.C, t.S
    C2, S2 = C("2"), S("2")
    C3, S3 = C("3"), S("3")
    C4, S4 = C("4"), S("4")
    C5, S5 = C("5"), S("5")
    C6, S6 = C("6"), S("6")
    C34, S34 = C("34"), S("34")
    C55, S55 = C("55"), S("55")
    C66, S66 = C("66"), S("66")
    L1, L2 = p["L1"], p["L2"]
    m1, m2, m3, m4, m5, m6 = (p["m%d" % i] for i in range(1, 7))
    X = {i: p["COM%dx" % i] for i in range(1, 7)}
    Y = {i: p["COM%dy" % i] for i in range(1, 7)}
    Z = {i: p["COM%dz" % i] for i in range(1, 7)}

    def I(i, ab):  # noqa: E743
        return p["I%d%s" % (i, ab)]

    M = {}
    # (A.2a)
    M[1, 1] = m1 + m2 + m3 + m4 + m5 + m6
    # (A.2b)  [R3]
    M[1, 2] = (
        (X[2] * C2 - Y[2] * S2) * m2
        + (X[3] * C2 * S3 + Y[3] * C2 * C3 - Z[3] * S2) * m3
        + (X[4] * C2 * S34 + Y[4] * C2 * C34 - Z[4] * S2 + C2 * S3 * L1) * m4
        + (
            X[5] * (C2 * C5 * S34 + S2 * S5)
            + Y[5] * (C5 * S2 - C2 * S34 * S5)
            + Z[5] * C2 * C34
            + C2 * (S3 * L1 + C34 * L2)
        )
        * m5
        + (
            X[6] * (C6 * S2 * S5 + C2 * (C4 * (C5 * C6 * S3 + C3 * S6) + S4 * (C3 * C5 * C6 - S3 * S6)))
            + Y[6] * (C2 * (C3 * (C4 * C6 - C5 * S4 * S6) - S3 * (C6 * S4 + C4 * C5 * S6)) - S2 * S5 * S6)
            + Z[6] * (C2 * S34 * S5 - C5 * S2)
            + C2 * (S3 * L1 + C34 * L2)
        )
        * m6
    )
    # (A.2c)  [R4]
    M[1, 3] = S2 * (
        (X[3] * C3 - Y[3] * S3) * m3
        + (X[4] * C34 - Y[4] * S34 + C3 * L1) * m4
        + (X[5] * C34 * C5 - Y[5] * C34 * S5 - Z[5] * S34 + C3 * L1 - S34 * L2) * m5
        + (
            X[6] * (C3 * C4 * C5 * C6 - S3 * S4 * C5 * C6 - S3 * C4 * S6 - C3 * S4 * S6)
            + Y[6] * (S3 * S4 * C5 * S6 - C3 * C4 * C5 * S6 - S3 * C4 * C6 - C3 * S4 * C6)
            + Z[6] * C34 * S5
            + C3 * L1
            - S34 * L2
        )
        * m6
    )
    # (A.2d)  [R5]
    M[1, 4] = S2 * (
        (X[4] * C34 - Y[4] * S34) * m4
        + (X[5] * C34 * C5 - Y[5] * C34 * S5 - Z[5] * S34 - S34 * L2) * m5
        + (
            X[6] * (C3 * (C4 * C5 * C6 - S4 * S6) - S3 * (C5 * C6 * S4 + C4 * S6))
            + Y[6] * (S4 * (C5 * S3 * S6 - C3 * C6) - C4 * (C6 * S3 + C3 * C5 * S6))
            + Z[6] * C34 * S5
            - S34 * L2
        )
        * m6
    )
    # (A.2e)  [R6]
    M[1, 5] = (-X[5] * (S2 * S34 * S5 + C2 * C5) + Y[5] * (C2 * S5 - S2 * S34 * C5)) * m5 + (
        -X[6] * (S2 * S34 * S5 * C6 + C2 * C5 * C6)
        + Y[6] * (S2 * S34 * S5 * S6 + C2 * C5 * S6)
        + Z[6] * (S2 * S34 * C5 - C2 * S5)
    ) * m6
    # (A.2f)  [R7: last COM6x term "- S2 C3 S4 C5 S6" from the tau1 copy]
    M[1, 6] = (
        X[6] * (C2 * S5 * S6 - S2 * S3 * S4 * C6 - S2 * S3 * C4 * C5 * S6 + S2 * C3 * C4 * C6 - S2 * C3 * S4 * C5 * S6)
        + Y[6]
        * (S2 * S3 * S4 * S6 + C2 * S5 * C6 - S2 * S3 * C4 * C5 * C6 - S2 * C3 * C4 * S6 - S2 * C3 * S4 * C5 * C6)
    ) * m6
    # (A.2h), (A.2g): ILLEGIBLE
    nan = jnp.full_like(C2, jnp.nan)
    M[2, 2] = nan
    M[2, 3] = nan
    # (A.2i)  [R8]
    A24 = (
        -4 * (I(5, "xy") - I(6, "xz") * C6 + I(6, "yz") * S6) * C5**2
        - I(6, "xx") * S55 * S6**2
        + I(6, "yy") * S55 * S6**2
        + 4 * I(4, "xz")
        + I(6, "xx") * C6**2 * S55
        - I(6, "yy") * C6**2 * S55
        + 2 * I(5, "xx") * S55
        - 2 * I(5, "yy") * S55
        + I(6, "xx") * S55
        + I(6, "yy") * S55
        - 2 * I(6, "zz") * S55
        + 4 * S5**2 * (I(5, "xy") - I(6, "xz") * C6 + I(6, "yz") * S6)
        + 2 * I(6, "xy") * S55 * S66
    )
    B24 = (
        2 * I(4, "yz")
        + C5 * (-2 * I(5, "yz") + 2 * I(6, "yz") * C6 + 2 * I(6, "xz") * S6)
        - S5 * (2 * I(5, "xz") + 2 * I(6, "xy") * C66 + (I(6, "yy") - I(6, "xx")) * S66)
    )
    B24p = (
        -2 * I(4, "yz")
        + 2 * C5 * (I(5, "yz") - I(6, "yz") * C6 - I(6, "xz") * S6)
        + S5 * (2 * I(5, "xz") + 2 * I(6, "xy") * C66 + (I(6, "yy") - I(6, "xx")) * S66)
    )
    P5 = (Y[5] * C5 + X[5] * S5) * m5 - (Z[6] * C5 + S5 * (Y[6] * S6 - X[6] * C6)) * m6
    M[2, 4] = 0.25 * (S3 * (S4 * A24 + 2 * C4 * B24) - C3 * (C4 * A24 + 2 * S4 * B24p) - 4 * S34 * L2 * P5)
    # (A.2j)
    M[2, 5] = 0.5 * (
        -2 * I(6, "xy") * C3 * C4 * C5 * C6**2
        + I(6, "xx") * C4 * S3 * C6**2
        - I(6, "yy") * C4 * S3 * C6**2
        + I(6, "xx") * C3 * S4 * C6**2
        - I(6, "yy") * C3 * S4 * C6**2
        + 2 * I(6, "xy") * C5 * S3 * S4 * C6**2
        - 2 * I(6, "yz") * C3 * C4 * S5 * C6
        + 2 * I(6, "yz") * S3 * S4 * S5 * C6
        + 2 * I(6, "xy") * C3 * C4 * C5 * S6**2
        - I(6, "xx") * C4 * S3 * S6**2
        + I(6, "yy") * C4 * S3 * S6**2
        - I(6, "xx") * C3 * S4 * S6**2
        + I(6, "yy") * C3 * S4 * S6**2
        - 2 * I(6, "xy") * C5 * S3 * S4 * S6**2
        - 2 * I(5, "xz") * C3 * C4 * C5
        - 2 * I(5, "zz") * C4 * S3
        - I(6, "xx") * C4 * S3
        - I(6, "yy") * C4 * S3
        - 2 * I(5, "zz") * C3 * S4
        - I(6, "xx") * C3 * S4
        - I(6, "yy") * C3 * S4
        + 2 * I(5, "xz") * C5 * S3 * S4
        + 2 * I(5, "yz") * C3 * C4 * S5
        - 2 * I(5, "yz") * S3 * S4 * S5
        - 2 * I(6, "xz") * C3 * C4 * S5 * S6
        + 2 * I(6, "xz") * S3 * S4 * S5 * S6
        + I(6, "xx") * C3 * C4 * C5 * S66
        - I(6, "yy") * C3 * C4 * C5 * S66
        + 2 * I(6, "xy") * C4 * S3 * S66
        + 2 * I(6, "xy") * C3 * S4 * S66
        - I(6, "xx") * C5 * S3 * S4 * S66
        + I(6, "yy") * C5 * S3 * S4 * S66
        - 2 * (S3 * L1 + C34 * L2) * ((X[5] * C5 - Y[5] * S5) * m5 + (Z[6] * S5 + C5 * (X[6] * C6 - Y[6] * S6)) * m6)
    )
    # (A.2k)
    M[2, 6] = (
        -I(6, "xz") * C3 * C4 * C5 * C6
        + I(6, "yz") * C4 * S3 * C6
        + I(6, "yz") * C3 * S4 * C6
        + I(6, "xz") * C5 * S3 * S4 * C6
        + I(6, "zz") * C3 * C4 * S5
        - I(6, "zz") * S3 * S4 * S5
        + I(6, "yz") * C3 * C4 * C5 * S6
        + I(6, "xz") * C4 * S3 * S6
        + I(6, "xz") * C3 * S4 * S6
        - I(6, "yz") * C5 * S3 * S4 * S6
        + S3 * S5 * (Y[6] * C6 + X[6] * S6) * L1 * m6
        + C34 * S5 * (Y[6] * C6 + X[6] * S6) * L2 * m6
    )
    # Common groups of (A.2l), (A.2m), (A.2p)  [R9, R10, R11]
    G_L1 = (
        (X[4] * C4 - Y[4] * S4) * m4
        + (-Z[5] * S4 - L2 * S4 + C4 * (X[5] * C5 - Y[5] * S5)) * m5
        + (-S4 * (Y[6] * C6 + X[6] * S6) + C4 * (Z[6] * S5 + C5 * (X[6] * C6 - Y[6] * S6)) - S4 * L2) * m6
    )
    K4 = (
        8 * I(4, "zz")
        + 4 * I(5, "xx")
        + 4 * I(5, "yy")
        + 2 * I(6, "xx")
        + 2 * I(6, "yy")
        + 4 * I(6, "zz")
        - 2 * (2 * I(5, "xx") - 2 * I(5, "yy") + I(6, "xx") + I(6, "yy") - 2 * I(6, "zz")) * C55
        + (I(6, "yy") - I(6, "xx")) * C("55-66")
        - 4 * I(6, "yz") * C("55-6")
        + 2 * I(6, "xx") * C66
        - 2 * I(6, "yy") * C66
        - I(6, "xx") * C("5566")
        + I(6, "yy") * C("5566")
        + 4 * I(6, "yz") * C("556")
        - 8 * I(5, "xy") * S55
        + 2 * I(6, "xy") * S("55-66")
        + 4 * I(6, "xz") * S("55-6")
        + 4 * I(6, "xy") * S66
        - 2 * I(6, "xy") * S("5566")
        + 4 * I(6, "xz") * S("556")
    )
    L2grp = Z[5] * m5 + (Y[6] * C6 + X[6] * S6) * m6
    # (A.2l)
    M[3, 3] = 0.25 * (
        4 * (m4 + m5 + m6) * L1**2
        + 8 * G_L1 * L1
        + 0.5 * (8 * I(3, "zz") + K4)
        + 4 * L2**2 * (m5 + m6)
        + 8 * L2 * L2grp
    )
    # (A.2m)  [R10]
    M[3, 4] = 0.25 * (4 * (m5 + m6) * L2**2 + 8 * L2grp * L2 + 0.5 * K4 + 4 * L1 * G_L1)
    # (A.2n)
    M[3, 5] = (
        I(6, "xy") * S5 * (C6**2 - S6**2)
        - I(6, "yz") * C5 * C6
        + I(6, "yy") * S5 * S6 * C6
        + I(5, "yz") * C5
        + I(5, "xz") * S5
        - I(6, "xz") * C5 * S6
        - 0.5 * I(6, "xx") * S5 * S66
        - S4 * L1 * P5
        + L2 * P5
    )
    # (A.2o)
    M[3, 6] = (
        I(6, "zz") * C5
        + (Y[6] * C6 + X[6] * S6) * L2 * m6 * C5
        + I(6, "xz") * C6 * S5
        - I(6, "yz") * S5 * S6
        + (C4 * (X[6] * C6 - Y[6] * S6) - C5 * S4 * (Y[6] * C6 + X[6] * S6)) * L1 * m6
    )
    # (A.2p)  [R11]
    M[4, 4] = 0.125 * (8 * (m5 + m6) * L2**2 + 16 * L2grp * L2 + K4)
    # (A.2q)
    M[4, 5] = (
        C5 * (I(5, "yz") - I(6, "yz") * C6 - I(6, "xz") * S6)
        + 0.5 * S5 * (2 * I(5, "xz") + 2 * I(6, "xy") * C66 + (I(6, "yy") - I(6, "xx")) * S66)
        + L2 * P5
    )
    # (A.2r)
    M[4, 6] = I(6, "zz") * C5 + (Y[6] * C6 + X[6] * S6) * L2 * m6 * C5 + S5 * (I(6, "xz") * C6 - I(6, "yz") * S6)
    # (A.2s)
    M[5, 5] = 0.5 * (2 * I(5, "zz") + I(6, "xx") + I(6, "yy") + (I(6, "yy") - I(6, "xx")) * C66 - 2 * I(6, "xy") * S66)
    # (A.2t)  [R12]
    M[5, 6] = -I(6, "yz") * C6 - I(6, "xz") * S6
    # (A.2u)
    M[6, 6] = I(6, "zz") + 0.0 * C2
    return M


def mass_matrix(q, params):
    """Inertia matrix M(Theta), Appendix A.1 (eqs A.1, A.2a-u), GOLD arm.

    A.1 states "The inertia matrix M(Theta) is a 6 x 6 symmetric matrix" and prints
    (A.1) with M_ji = M_ij; eq (2.25) also says M_ij = M_ji.  The upper triangle is
    transcribed and mirrored.

    ILLEGIBLE entries (see module docstring) are NaN: M22, M23 = M32
    (``ILLEGIBLE_M_ENTRIES``, 0-based).

    Units (entry by entry, s = (1, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3)):
      M11 kg -> kg; M1j, Mj1 (j >= 2) kg mm -> kg m (x 1e-3);
      Mij (i, j >= 2) kg mm^2 -> kg m^2 (x 1e-6).  I.e. M_SI = M_thesis * s_i * s_j.
    Returns (6, 6).
    """
    q = jnp.asarray(q)
    p = _thesis_units(params)
    Mu = _mass_matrix_thesis(q, p)
    rows = []
    for i in range(1, 7):
        rows.append(jnp.stack([Mu[(i, j)] if j >= i else Mu[(j, i)] for j in range(1, 7)]))
    Mt = jnp.stack(rows)
    s = jnp.asarray(_COORD_SCALE)
    return Mt * s[:, None] * s[None, :]


# ---------------------------------------------------------------------------
# Gravity, Appendix A.3 (A.4a-f)
# ---------------------------------------------------------------------------


def gravity_vector(q, params):
    """Gravity terms G(Theta), Appendix A.3 (eqs A.4a-f), GOLD arm, as printed.

    The printed literal 9810 (= g~ of eq 2.28 in mm/s^2) is taken as
    ``params["g"] * 1000``.  See SUSPECT S1: the printed G3, G4 have no L1/L2 terms.

    Units: G1 kg mm/s^2 -> N (x 1e-3; printed G1 = 0); G2..G6 kg mm^2/s^2 -> N m
    (x 1e-6).  Returns (6,).
    """
    q = jnp.asarray(q)
    p = _thesis_units(params)
    g = p["g"]
    t = _Trig(q)
    C, S = t.C, t.S
    C3, S3 = C("3"), S("3")
    C5, S5 = C("5"), S("5")
    C6, S6 = C("6"), S("6")
    C34, S34 = C("34"), S("34")
    m3, m4, m5, m6 = (p["m%d" % i] for i in (3, 4, 5, 6))
    X = {i: p["COM%dx" % i] for i in range(1, 7)}
    Y = {i: p["COM%dy" % i] for i in range(1, 7)}
    Z = {i: p["COM%dz" % i] for i in range(1, 7)}
    zero = 0.0 * C3
    # (A.4a), (A.4b)
    G1 = zero
    G2 = zero
    grp34 = (
        (Y[4] * C34 + X[4] * S34) * m4
        + (Z[5] * C34 + S34 * (X[5] * C5 - Y[5] * S5)) * m5
        + (C34 * (Y[6] * C6 + X[6] * S6) + S34 * (Z[6] * S5 + C5 * (X[6] * C6 - Y[6] * S6))) * m6
    )
    # (A.4c)  [R13]
    G3 = -g * (Y[3] * C3 + X[3] * S3) * m3 - g * grp34
    # (A.4d)  [R14]
    G4 = -g * grp34
    # (A.4e)
    G5 = -g * C34 * ((Y[5] * C5 + X[5] * S5) * m5 - (Z[6] * C5 + S5 * (Y[6] * S6 - X[6] * C6)) * m6)
    # (A.4f)
    G6 = -g * (C34 * C5 * (Y[6] * C6 + X[6] * S6) + S34 * (X[6] * C6 - Y[6] * S6)) * m6
    Gt = jnp.stack([G1, G2, G3, G4, G5, G6])
    return Gt * jnp.asarray(_FORCE_SCALE)


# ---------------------------------------------------------------------------
# Centrifugal and Coriolis terms, Appendix A.2 (A.3a-f)
# ---------------------------------------------------------------------------


def coriolis_vector(q, qd, params):
    """Centrifugal/Coriolis vector V(Theta, Theta-dot), Appendix A.2 (A.3a-f).

    ALL SIX entries are ILLEGIBLE in the OCR (``ILLEGIBLE_V_ENTRIES``; reasons in
    the module docstring) and are returned as NaN -- nothing is invented.  For V6 a
    best reading with its single unresolved term exposed is ``v6_best_reading``;
    the printed general form is ``coriolis_vector_eq2_26``.

    Units (had they been legible): V1 kg mm/s^2 -> N (x 1e-3), V2..V6
    kg mm^2/s^2 -> N m (x 1e-6).  Returns (6,) of NaN (dtype follows q).
    """
    q = jnp.asarray(q)
    qd = jnp.asarray(qd)
    del params
    return jnp.full((6,), jnp.nan, dtype=jnp.result_type(q, qd, 1.0)) + 0.0 * (q + qd)


def v6_best_reading(q, qd, params, s66_term="I6xy"):
    """Best reading of V6 (A.3f), with the unresolved term as a switch.  NOT VALIDATED.

    Printed structure (thesis units)::

      V6 = 1/32 ( A th2'^2
                  - 32 ( S5 (X3) th3' - S5 (X4) th4' + (X5) th5' ) th2'
                  + 16 ( (C33 th3' + 2 C34 th4' + C35 th5') th3'
                         + 1/4 D44 th4'^2 + D55 th5'^2 + 2 D45 th4' th5' ) )

    with the groups transcribed in the code below (reconstructions R16).  The
    theta3'^2 coefficient C33 contains one term that reads ``+ 2 I6xy S66`` in A.3f
    and ``+ 2 I6yz S66`` in the tau6 copy (A.5f); ``s66_term`` selects it:
    "I6xy" (A.3f), "I6yz" (tau6 copy) or None (term dropped).  Because of this
    ambiguity V6 is listed as ILLEGIBLE and ``coriolis_vector`` returns NaN; use
    this function only to test which reading (if any) agrees with an independent
    computation.  See also SUSPECT S5.  (With the published parameters
    I6xy = I6yz = 0 the three readings coincide.)

    Units: kg mm^2/s^2 -> N m (x 1e-6).  Returns a scalar.
    """
    if s66_term not in ("I6xy", "I6yz", None):
        raise ValueError("s66_term must be 'I6xy', 'I6yz' or None")
    q = jnp.asarray(q)
    qd = jnp.asarray(qd)
    p = _thesis_units(params)
    t = _Trig(q)
    C, S = t.C, t.S
    C3, S3 = C("3"), S("3")
    C4, S4 = C("4"), S("4")
    C5, S5 = C("5"), S("5")
    C6, S6 = C("6"), S("6")
    C34, S34 = C("34"), S("34")
    C66, S66 = C("66"), S("66")
    S55 = S("55")
    L1, L2, m6 = p["L1"], p["L2"], p["m6"]
    X6, Y6 = p["COM6x"], p["COM6y"]

    def I(ab):  # noqa: E743
        return p["I6" + ab]

    d2, d3, d4, d5 = qd[1], qd[2], qd[3], qd[4]
    A_terms = (
        (+8, "xy", C, "3344-566"),
        (+8, "xy", C, "33445-66"),
        (-12, "xy", C, "3344-66"),
        (+2, "xz", C, "3344-556"),
        (-2, "xy", C, "3344-5566"),
        (-4, "xz", C, "3344-56"),
        (-4, "xy", C, "55-66"),
        (-2, "xy", C, "334455-66"),
        (+4, "xz", C, "33445-6"),
        (-4, "xz", C, "55-6"),
        (-2, "xz", C, "334455-6"),
        (+8, "xy", C, "66"),
        (-12, "xy", C, "334466"),
        (-2, "xz", C, "334466-55"),
        (-2, "xy", C, "334466-55"),
        (-4, "xz", C, "33446-5"),
        (-4, "xy", C, "5566"),
        (-2, "xy", C, "33445566"),
        (+4, "xz", C, "334456"),
        (+4, "xz", C, "556"),
        (+2, "xz", C, "3344556"),
        (-8, "xy", C, "334466-5"),
        (-8, "xy", C, "3344566"),
        (+4, "xx", S, "3344-566"),
        (-4, "yy", S, "3344-566"),
        (+4, "xx", S, "33445-66"),
        (-4, "yy", S, "33445-66"),
        (-6, "xx", S, "3344-66"),
        (+6, "yy", S, "3344-66"),
        (+2, "yz", S, "3344-556"),
        (-1, "xx", S, "3344-5566"),
        (+1, "yy", S, "3344-5566"),
        (-4, "yz", S, "3344-56"),
        (-2, "xx", S, "55-66"),
        (+2, "yy", S, "55-66"),
        (-1, "xx", S, "334455-66"),
        (+1, "yy", S, "334455-66"),
        (+4, "yz", S, "33445-6"),
        (-4, "yz", S, "55-6"),
        (-2, "yz", S, "334455-6"),
        (-4, "xx", S, "66"),
        (+4, "yy", S, "66"),
        (+6, "xx", S, "334466"),
        (-6, "yy", S, "334466"),
        (+2, "yz", S, "334466-55"),
        (+1, "xx", S, "334466-55"),
        (-1, "yy", S, "334466-55"),
        (+4, "yz", S, "33446-5"),
        (+2, "xx", S, "5566"),
        (-2, "yy", S, "5566"),
        (+1, "xx", S, "33445566"),
        (-1, "yy", S, "33445566"),
        (-4, "yz", S, "334456"),
        (-4, "yz", S, "556"),
        (-2, "yz", S, "3344556"),
        (+4, "xx", S, "334466-5"),
        (-4, "yy", S, "334466-5"),
        (+4, "xx", S, "3344566"),
        (-4, "yy", S, "3344566"),
    )
    A = sum(c * I(ab) * f(code) for c, ab, f, code in A_terms)
    a6 = Y6 * C6 + X6 * S6  # (COM6y C6 + COM6x S6)
    b6 = X6 * C6 - Y6 * S6  # (COM6x C6 - COM6y S6)
    A = (
        A
        + 32 * S3 * (S3 * (C4 * C5 * a6 + S4 * b6) + C3 * (C5 * S4 * a6 - C4 * b6)) * L1 * m6
        - 32 * C34 * (C3 * (C4 * b6 - C5 * S4 * a6) - S3 * (C4 * C5 * a6 + S4 * b6)) * L2 * m6
    )
    X3 = (
        -2 * I("xy") * C3 * C4 * C5 * C6**2
        + I("xx") * C4 * S3 * C6**2
        - I("yy") * C4 * S3 * C6**2
        + I("xx") * C3 * S4 * C6**2
        - I("yy") * C3 * S4 * C6**2
        + 2 * I("xy") * C5 * S3 * S4 * C6**2
        - 2 * I("yz") * C3 * C4 * S5 * C6
        + 2 * I("yz") * S3 * S4 * S5 * C6
        + 2 * I("xy") * C3 * C4 * C5 * S6**2
        - I("xx") * C4 * S3 * S6**2
        + I("yy") * C4 * S3 * S6**2
        - I("xx") * C3 * S4 * S6**2
        + I("yy") * C3 * S4 * S6**2
        - 2 * I("xy") * C5 * S3 * S4 * S6**2
        + I("zz") * C4 * S3
        + I("zz") * C3 * S4
        - 2 * I("xz") * C3 * C4 * S5 * S6
        + 2 * I("xz") * S3 * S4 * S5 * S6
        + I("xx") * C3 * C4 * C5 * S66
        - I("yy") * C3 * C4 * C5 * S66
        + 2 * I("xy") * C4 * S3 * S66
        + 2 * I("xy") * C3 * S4 * S66
        - I("xx") * C5 * S3 * S4 * S66
        + I("yy") * C5 * S3 * S4 * S66
        - 2 * C3 * a6 * L1 * m6
        + 2 * S34 * a6 * L2 * m6
    )
    u = I("zz") + (I("xx") - I("yy")) * C66 + 2 * I("xy") * S66
    w = 2 * S5 * (I("yz") * C6 + I("xz") * S6) + C5 * (2 * I("xy") * C66 + (I("yy") - I("xx")) * S66)
    X4 = C3 * (C4 * w - S4 * u) - S3 * (C4 * u + S4 * w) - 2 * S34 * a6 * L2 * m6
    v = I("zz") + (I("yy") - I("xx")) * C66 - 2 * I("xy") * S66
    r = 2 * I("xy") * C66 + (I("yy") - I("xx")) * S66
    X5 = C3 * (S4 * r + C4 * (2 * S5 * (I("yz") * S6 - I("xz") * C6) - C5 * v)) + S3 * (
        C4 * r + S4 * (2 * S5 * (I("xz") * C6 - I("yz") * S6) + C5 * v)
    )
    extra = {"I6xy": 2 * I("xy") * S66, "I6yz": 2 * I("yz") * S66, None: 0.0}[s66_term]
    C34g = (
        -2 * I("xy") * C66 * S5**2
        + I("xx") * S66 * S5**2
        - I("yy") * S66 * S5**2
        + I("yz") * C6 * S55
        + I("xz") * S55 * S6
        - 2 * b6 * L2 * m6
    )
    C33g = C34g + extra + 2 * (C4 * C5 * a6 + S4 * b6) * L1 * m6
    C35g = 2 * C5 * (I("xz") * C6 - I("yz") * S6) - S5 * v
    D44 = (
        4 * S5 * (2 * C5 * (I("yz") * C6 + I("xz") * S6) + S5 * ((I("xx") - I("yy")) * S66 - 2 * I("xy") * C66))
        - 8 * b6 * L2 * m6
    )
    D55 = r
    D45 = C35g
    V6 = (1.0 / 32.0) * (
        A * d2**2
        - 32 * (S5 * X3 * d3 - S5 * X4 * d4 + X5 * d5) * d2
        + 16 * ((C33g * d3 + 2 * C34g * d4 + C35g * d5) * d3 + 0.25 * D44 * d4**2 + D55 * d5**2 + 2 * D45 * d4 * d5)
    )
    return V6 * 1e-6


# ---------------------------------------------------------------------------
# General (Yoshikawa) forms, eqs (2.24)-(2.27)
# ---------------------------------------------------------------------------


def _link_transforms_table21(q_mm, p):
    """0_kT, k = 1..6, thesis units (mm), from Table 2.1 (GOLD) via the Craig transform.

    {i-1}_i T = RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(theta_i) TransZ(d_i)
    (eq 2.1 cites [17]; its matrix is missing from the OCR text).  Used ONLY by the
    eq (2.25)-(2.27) functions.  Returns (6, 4, 4).
    """
    half = 0.5 * math.pi
    rows = (  # (alpha_{i-1}, a_{i-1}, d_i, theta_i)
        (0.0, 0.0, q_mm[0], 0.0 * q_mm[0]),
        (+half, 0.0, 0.0, q_mm[1]),
        (-half, 0.0, 0.0, -half + q_mm[2]),
        (0.0, p["L1"], 0.0, q_mm[3]),
        (-half, 0.0, p["L2"], q_mm[4]),
        (+half, 0.0, 0.0, q_mm[5]),
    )
    T = jnp.eye(4, dtype=jnp.result_type(q_mm, 1.0))
    out = []
    for alpha, a, d, theta in rows:
        ca, sa = math.cos(alpha), math.sin(alpha)
        if abs(ca) < 1e-15:
            ca = 0.0
        ct, st = jnp.cos(theta), jnp.sin(theta)
        z = 0.0 * ct
        A = _mat(
            [
                [ct, -st, z, z + a],
                [st * ca, ct * ca, z - sa, -sa * d + z],
                [st * sa, ct * sa, z + ca, ca * d + z],
                [z, z, z, z + 1.0],
            ]
        )
        T = T @ A
        out.append(T)
    return jnp.stack(out)


def pseudo_inertia(params):
    """Pseudo inertia matrices H_i, eq (2.24), i = 1..6, in THESIS units.

    H_i = [[(-Ixx+Iyy+Izz)/2, Ixy, Ixz, m COMx],
           [Ixy, (Ixx-Iyy+Izz)/2, Iyz, m COMy],
           [Ixz, Iyz, (Ixx+Iyy-Izz)/2, m COMz],
           [m COMx, m COMy, m COMz, m]]
    (kg mm^2 in the 3x3 block, kg mm in the last row/column, kg at (4, 4)).
    Returns (6, 4, 4).
    """
    p = _thesis_units(params)
    Hs = []
    for i in range(1, 7):
        xx, yy, zz = p["I%dxx" % i], p["I%dyy" % i], p["I%dzz" % i]
        xy, xz, yz = p["I%dxy" % i], p["I%dxz" % i], p["I%dyz" % i]
        m = p["m%d" % i]
        cx, cy, cz = p["COM%dx" % i], p["COM%dy" % i], p["COM%dz" % i]
        Hs.append(
            _mat(
                [
                    [(-xx + yy + zz) / 2, xy, xz, m * cx],
                    [xy, (xx - yy + zz) / 2, yz, m * cy],
                    [xz, yz, (xx + yy - zz) / 2, m * cz],
                    [m * cx, m * cy, m * cz, m + 0.0 * xx],
                ]
            )
        )
    return jnp.stack(Hs)


def _q_mm(q):
    q = jnp.asarray(q)
    return q.at[0].multiply(MM_PER_M)


def mass_matrix_eq2_25(q, params):
    """M(Theta) from the printed general formula, eq (2.25):

        M_ij = M_ji = sum_{k = max(i, j)}^{n} tr( d(0_kT)/dTheta_j  H_k  d(0_kT)^T/dTheta_i )

    evaluated numerically (jax derivatives of the Table 2.1 transforms, thesis units),
    with H_k from eq (2.24).  Same unit conversion as ``mass_matrix``.  Returns (6, 6).
    """
    p = _thesis_units(params)
    H = pseudo_inertia(params)
    qm = _q_mm(q)
    dT = jax.jacfwd(lambda x: _link_transforms_table21(x, p))(qm)  # (k, a, b, j)
    terms = jnp.einsum("kabj,kbc,kaci->kij", dT, H, dT)
    k = np.arange(6)[:, None, None]
    i = np.arange(6)[None, :, None]
    j = np.arange(6)[None, None, :]
    mask = jnp.asarray((k >= np.maximum(i, j)).astype(float))
    Mt = jnp.sum(terms * mask, axis=0)
    s = jnp.asarray(_COORD_SCALE)
    return Mt * s[:, None] * s[None, :]


def coriolis_vector_eq2_26(q, qd, params):
    """V(Theta, Theta-dot) from the printed general formula, eq (2.26):

        V_i = sum_j sum_m sum_{k = max(i, j, m)}^{n}
              tr( d^2(0_kT)/dTheta_j dTheta_m  H_k  d(0_kT)^T/dTheta_i ) Theta-dot_j Theta-dot_m

    evaluated numerically (thesis units; d1-dot converted m/s -> mm/s).
    Units: V1 kg mm/s^2 -> N (x 1e-3), V2..V6 kg mm^2/s^2 -> N m (x 1e-6).  (6,).
    """
    p = _thesis_units(params)
    H = pseudo_inertia(params)
    qm = _q_mm(q)
    qdm = _q_mm(qd)
    f = lambda x: _link_transforms_table21(x, p)  # noqa: E731
    dT = jax.jacfwd(f)(qm)  # (k, a, b, i)
    ddT = jax.jacfwd(jax.jacfwd(f))(qm)  # (k, a, b, j, m)
    terms = jnp.einsum("kabjm,kbc,kaci->kijm", ddT, H, dT)
    k = np.arange(6)[:, None, None, None]
    i = np.arange(6)[None, :, None, None]
    j = np.arange(6)[None, None, :, None]
    m = np.arange(6)[None, None, None, :]
    mask = jnp.asarray((k >= np.maximum(np.maximum(i, j), m)).astype(float))
    Vt = jnp.einsum("kijm,j,m->i", terms * mask, qdm, qdm)
    return Vt * jnp.asarray(_FORCE_SCALE)


def gravity_vector_eq2_27(q, params, com_homogeneous=1.0):
    """G(Theta) from the printed general formula, eq (2.27):

        G_i = - sum_{j=1}^{n} m_j g~^T d(0_jT)/dTheta_i COM_j,   g~ = [0, g, 0, 0]^T (2.28)

    The product d(0_jT)/dTheta_i COM_j needs COM_j as a homogeneous 4-vector;
    ``com_homogeneous`` is its 4th component: 1.0 (a point; standard) or 0.0
    (direction only -- this variant is the one that drops the L1/L2 terms, cf.
    SUSPECT S1).  g~ uses ``params["g"]`` in mm/s^2.
    Units: G1 kg mm/s^2 -> N (x 1e-3), G2..G6 kg mm^2/s^2 -> N m (x 1e-6).  (6,).
    """
    p = _thesis_units(params)
    qm = _q_mm(q)
    dT = jax.jacfwd(lambda x: _link_transforms_table21(x, p))(qm)  # (j, a, b, i)
    gvec = jnp.array([0.0, 1.0, 0.0, 0.0]) * p["g"]
    com = jnp.stack(
        [
            jnp.stack([p["COM%dx" % j], p["COM%dy" % j], p["COM%dz" % j], com_homogeneous + 0.0 * p["COM%dx" % j]])
            for j in range(1, 7)
        ]
    )
    mass = jnp.stack([p["m%d" % j] + 0.0 * p["COM1x"] for j in range(1, 7)])
    Gt = -jnp.einsum("j,a,jabi,jb->i", mass, gvec, dT, com)
    return Gt * jnp.asarray(_FORCE_SCALE)
