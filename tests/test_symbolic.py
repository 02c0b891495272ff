"""Symbolic re-derivation of the reduced model (1)-(13) and of the nilpotent approximation (14)-(31).

Every reference here is derived inside the test with sympy from first principles (elementary
rotations, Ṙ Rᵀ = Ω(ω), rolling without slipping, the momentum integral, Lie brackets, a weighted
Taylor expansion) and only then compared with the library's numeric functions.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import sympy as sp
from scipy.linalg import expm

from sphere_rotors.planning.model import (
    control_fields_G,
    control_matrix_H,
    inputs_from_rotor_speeds,
    montana_matrix,
    rotor_speeds_from_inputs,
)
from sphere_rotors.planning.nilpotent import WEIGHTS, approximate_fields, gamma_matrix
from sphere_rotors.planning.orientation import (
    contact_angles_from_matrix,
    contact_point_on_sphere,
    matrix_from_quaternion,
    orientation_matrix,
    quaternion_from_matrix,
)
from sphere_rotors.planning.params import RobotParams

#: Numeric agreement between a lambdified sympy derivation and the library (double rounding only).
NUM_TOL = 1e-12
#: A singular value below this (relative to the largest) counts as zero in the rank tests.
RANK_TOL = 1e-9
#: Number of random evaluation points per comparison.
N_POINTS = 12
SEED = 20140806

# ------------------------------------------------------------------------------------------------
# Symbols and helpers

th, ph, ps, xx, yy = STATE = sp.symbols("theta phi psi x y", real=True)
k_, c_, R_ = sp.symbols("k c R", positive=True)
XV = sp.Matrix(STATE)
_S = sp.symbols("St Ct Sp Cp Ss Cs")
_TRIG = {
    sp.sin(th): _S[0], sp.cos(th): _S[1], sp.sin(ph): _S[2],
    sp.cos(ph): _S[3], sp.sin(ps): _S[4], sp.cos(ps): _S[5],
}  # fmt: skip
_IDEAL = [_S[0] ** 2 + _S[1] ** 2 - 1, _S[2] ** 2 + _S[3] ** 2 - 1, _S[4] ** 2 + _S[5] ** 2 - 1]


def trig_reduce(expr: sp.Expr) -> sp.Expr:
    """Normal form of a trigonometric rational expression in (ϑ, ϕ, ψ): numerator reduced modulo
    sin² + cos² = 1 (fast and exact, unlike ``simplify``)."""
    e = sp.sympify(expr)
    e = e.subs({sp.tan(a): sp.sin(a) / sp.cos(a) for a in (th, ph, ps)})
    e = sp.together(sp.expand(e.subs(_TRIG)))
    num, den = sp.fraction(e)
    num = sp.expand(num)
    if num == 0:
        return sp.Integer(0)
    rem = sp.reduced(num, _IDEAL, *_S)[1]
    if rem == 0:
        return sp.Integer(0)
    back = {v: k for k, v in _TRIG.items()}
    return sp.factor_terms(sp.together(rem / den)).subs(back)


def is_trig_zero(expr: sp.Expr) -> bool:
    return trig_reduce(expr) == 0


def Rx(a):
    return sp.Matrix([[1, 0, 0], [0, sp.cos(a), -sp.sin(a)], [0, sp.sin(a), sp.cos(a)]])


def Ry(a):
    return sp.Matrix([[sp.cos(a), 0, sp.sin(a)], [0, 1, 0], [-sp.sin(a), 0, sp.cos(a)]])


def Rz(a):
    return sp.Matrix([[sp.cos(a), -sp.sin(a), 0], [sp.sin(a), sp.cos(a), 0], [0, 0, 1]])


def bracket(f: sp.Matrix, g: sp.Matrix) -> sp.Matrix:
    """[f, g] = (∂g/∂x) f − (∂f/∂x) g."""
    return g.jacobian(XV) * f - f.jacobian(XV) * g


def random_states(rng, n, lim=1.3):
    """Random states off the singular lines: |ϑ|, |ϕ| ≤ lim < π/2."""
    return np.column_stack(
        [
            rng.uniform(-lim, lim, n),
            rng.uniform(-lim, lim, n),
            rng.uniform(-math.pi, math.pi, n),
            rng.uniform(-3, 3, n),
            rng.uniform(-3, 3, n),
        ]
    )


# ------------------------------------------------------------------------------------------------
# The derivation, done once per module


@pytest.fixture(scope="module")
def derivation():
    """Orientation, Montana kinematics, H, T and G derived from first principles."""
    rot = Rz(ps).T * Rx(ph).T * Ry(th).T
    dq = sp.Matrix(sp.symbols("dtheta dphi dpsi"))
    rot_dot = sum((rot.diff(q) * d for q, d in zip((th, ph, ps), dq, strict=True)), sp.zeros(3, 3))
    omega_skew = (rot_dot * rot.T).applyfunc(trig_reduce)
    # world-frame angular velocity from the skew matrix Ω(ω) = Ṙ Rᵀ
    w = sp.Matrix([omega_skew[2, 1], omega_skew[0, 2], omega_skew[1, 0]])
    W = w.jacobian(dq)  # ω = W(ϑ, ϕ, ψ) (ϑ̇, ϕ̇, ψ̇)
    A_ang = W.inv().applyfunc(trig_reduce)  # (ϑ̇, ϕ̇, ψ̇) = A_ang ω
    wx, wy, wz = sp.symbols("omega_x omega_y omega_z")
    om = sp.Matrix([wx, wy, wz])
    # rolling without slipping: contact point at rest, centre velocity = ω × (R e_z)
    v_centre = om.cross(sp.Matrix([0, 0, R_]))
    A = A_ang.col_join(v_centre[:2, :].jacobian(om))
    n1, n2 = rot[:, 0], rot[:, 1]
    # momentum integral J ω + Jr (q̇1 n1 + q̇2 n2) = 0, J = diag(Jxx, Jxx, Jzz),
    # Jzz = Jxx / k, Jr = c Jxx  =>  Jr J⁻¹ = c diag(1, 1, k)
    Jxx = sp.Symbol("Jxx", positive=True)
    J = sp.diag(Jxx, Jxx, Jxx / k_)
    Jr = c_ * Jxx
    H = (-Jr * A * J.inv() * n1.row_join(n2)).applyfunc(trig_reduce)
    T = H[:2, :].inv().applyfunc(trig_reduce)  # input transform (11): q̇ = T u gives (ϑ̇, ϕ̇) = u
    G = (H * T).applyfunc(trig_reduce)
    # the fields of (12)-(13) written out by hand; proven equal to H T below
    g1 = sp.Matrix(
        [1, 0, (1 - k_) * sp.sin(ph), -R_ * sp.cos(ph) * sp.cos(ps), R_ * sp.cos(ph) * sp.sin(ps)]
    )
    g2 = sp.Matrix([0, 1, k_ * sp.tan(th) / sp.cos(ph), R_ * sp.sin(ps), R_ * sp.cos(ps)])
    return dict(rot=rot, W=W, A=A, H=H, T=T, G=G, g1=g1, g2=g2, omega_skew=omega_skew)


@pytest.fixture(scope="module")
def brackets(derivation):
    g1, g2 = derivation["g1"], derivation["g2"]
    g3 = bracket(g1, g2)
    g4 = bracket(g1, g3)
    g5 = bracket(g2, g3)
    return g1, g2, g3, g4, g5


@pytest.fixture(scope="module")
def gamma_symbolic(brackets):
    """Γ = [g1 … g5]⁻¹ at (0, 0, ψ0, x0, y0), symbolic in ψ0, k, R."""
    psi0, x0, y0 = sp.symbols("psi0 x0 y0", real=True)
    at = {th: 0, ph: 0, ps: psi0, xx: x0, yy: y0}
    M = sp.Matrix.hstack(*(g.subs(at) for g in brackets)).applyfunc(sp.simplify)
    gam = M.inv().applyfunc(sp.simplify)
    return gam, (psi0, x0, y0)


# ------------------------------------------------------------------------------------------------
# (1)-(3): orientation and contact point


@pytest.mark.slow
def test_orientation_matrix_is_product_of_elementary_rotations(derivation):
    f = sp.lambdify((th, ph, ps), derivation["rot"], "numpy")
    rng = np.random.default_rng(SEED)
    for a, b, c in rng.uniform(-4, 4, (N_POINTS, 3)):
        np.testing.assert_allclose(orientation_matrix(a, b, c), f(a, b, c), atol=NUM_TOL)
    # broadcasting over a batch gives the same matrices
    pts = rng.uniform(-4, 4, (5, 3))
    batch = orientation_matrix(pts[:, 0], pts[:, 1], pts[:, 2])
    for i, (a, b, c) in enumerate(pts):
        np.testing.assert_allclose(batch[i], f(a, b, c), atol=NUM_TOL)


def test_contact_point_is_minus_third_row_of_rotation(derivation):
    rot = derivation["rot"]
    contact = (-R_ * rot[2, :].T).applyfunc(sp.expand)  # Rᵀ (0, 0, −R): the lowest point
    paper = sp.Matrix(
        [-R_ * sp.sin(th) * sp.cos(ph), R_ * sp.sin(ph), -R_ * sp.cos(th) * sp.cos(ph)]
    )
    assert (contact - paper).applyfunc(sp.expand) == sp.zeros(3, 1)
    # the text's eq. (1) shows cos ϑ cos ϕ as the third entry of n1; the product gives sin ϑ cos ϕ
    assert sp.expand(rot[2, 0] - sp.sin(th) * sp.cos(ph)) == 0
    f = sp.lambdify((th, ph, R_), paper, "numpy")
    rng = np.random.default_rng(SEED + 1)
    for a, b in rng.uniform(-3, 3, (N_POINTS, 2)):
        np.testing.assert_allclose(
            contact_point_on_sphere(a, b, 1.7), np.ravel(f(a, b, 1.7)), atol=NUM_TOL
        )


def test_contact_angles_and_quaternions_invert_orientation_matrix():
    rng = np.random.default_rng(SEED + 2)
    for a, b, c in zip(
        rng.uniform(-3, 3, N_POINTS),
        rng.uniform(-1.5, 1.5, N_POINTS),
        rng.uniform(-3, 3, N_POINTS),
        strict=True,
    ):
        rot = orientation_matrix(a, b, c)
        ang = contact_angles_from_matrix(rot)
        np.testing.assert_allclose(orientation_matrix(*ang), rot, atol=1e-12)
        np.testing.assert_allclose(ang, [a, b, c], atol=1e-9)  # branch: |ϑ|, |ψ| ≤ π, |ϕ| < π/2
        q = quaternion_from_matrix(rot)
        assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-14
        np.testing.assert_allclose(matrix_from_quaternion(q), rot, atol=1e-14)


def test_quaternions_are_mujocos():
    """The (w, x, y, z) quaternions of the orientation matrices are MuJoCo's (mju_mat2Quat,
    up to sign) and map back to the same matrices as mju_quat2Mat, in batches of any shape."""
    import mujoco

    rng = np.random.default_rng(SEED + 3)
    ang = rng.uniform([-3, -1.5, -3], [3, 1.5, 3], (N_POINTS, 3))
    rot = orientation_matrix(ang[:, 0], ang[:, 1], ang[:, 2])
    quats = quaternion_from_matrix(rot.reshape(3, 4, 3, 3))
    assert quats.shape == (3, 4, 4)
    for r, q in zip(rot, quats.reshape(-1, 4), strict=True):
        mq = np.zeros(4)
        mujoco.mju_mat2Quat(mq, r.ravel())
        np.testing.assert_allclose(q, mq if mq[0] >= 0 else -mq, atol=1e-14)
        mm = np.zeros(9)
        mujoco.mju_quat2Mat(mm, q)
        np.testing.assert_allclose(matrix_from_quaternion(q), mm.reshape(3, 3), atol=1e-14)
        # A quaternion that is not of unit length is normalised first (MuJoCo's is not).
        np.testing.assert_allclose(matrix_from_quaternion(3.0 * q), r, atol=1e-14)


# ------------------------------------------------------------------------------------------------
# (4)-(5): Montana kinematics


def test_montana_matrix_inverts_rotation_kinematics(derivation):
    """A ω reproduces (ϑ̇, ϕ̇, ψ̇) of Ṙ Rᵀ = Ω(ω) with world-frame ω, and (ẋ, ẏ) = R (ωy, −ωx)."""
    skew = derivation["omega_skew"]
    assert (skew + skew.T).applyfunc(trig_reduce) == sp.zeros(3, 3)  # Ṙ Rᵀ is skew
    W = sp.lambdify((th, ph, ps), derivation["W"], "numpy")
    A = sp.lambdify((th, ph, ps, R_), derivation["A"], "numpy")
    rng = np.random.default_rng(SEED + 3)
    for s in random_states(rng, N_POINTS, lim=1.4):
        Rr = 1.3
        Am = montana_matrix(s, Rr)
        assert Am.shape == (5, 3)
        # (ϑ̇, ϕ̇, ψ̇) -> ω -> (ϑ̇, ϕ̇, ψ̇) is the identity
        np.testing.assert_allclose(Am[:3] @ np.asarray(W(*s[:3]), float), np.eye(3), atol=1e-11)
        np.testing.assert_allclose(Am, np.asarray(A(*s[:3], Rr), float), atol=1e-11)
        np.testing.assert_allclose(Am[3:], [[0, Rr, 0], [-Rr, 0, 0]], atol=0)


def test_montana_angle_rates_match_finite_difference_of_rotation():
    """Independent numeric check of the chart: integrate Ṙ = Ω(ω) R for a short time with a
    fixed ω and compare the contact angles with A ω."""
    rng = np.random.default_rng(SEED + 4)
    h = 1e-6
    for s in random_states(rng, 6):
        om = rng.normal(size=3)
        rot = orientation_matrix(*s[:3])
        Om = np.array([[0, -om[2], om[1]], [om[2], 0, -om[0]], [-om[1], om[0], 0]])
        ap = contact_angles_from_matrix(expm(Om * h) @ rot, reference=s[:3])
        am = contact_angles_from_matrix(expm(-Om * h) @ rot, reference=s[:3])
        np.testing.assert_allclose((ap - am) / (2 * h), montana_matrix(s, 1.0)[:3] @ om, atol=1e-7)


# ------------------------------------------------------------------------------------------------
# (6)-(13): H, the input transform and G


@pytest.mark.parametrize("k", [0.0, 2.5, 4.0, 10.0])
def test_control_matrix_H_matches_momentum_derivation(derivation, k):
    H = sp.lambdify((th, ph, ps, k_, c_, R_), derivation["H"], "numpy")
    rng = np.random.default_rng(SEED + 5)
    for s in random_states(rng, N_POINTS):
        p = RobotParams(R=0.7, k=k, c=0.13)
        np.testing.assert_allclose(
            control_matrix_H(s, p), np.asarray(H(*s[:3], k, 0.13, 0.7), float), atol=NUM_TOL
        )


def test_input_transform_makes_contact_rates_equal_inputs(derivation):
    T = sp.lambdify((th, ph, c_), derivation["T"].subs(k_, 1), "numpy")  # T does not depend on k
    assert all(sp.diff(e, k_) == 0 for e in derivation["T"])
    assert all(sp.diff(e, ps) == 0 for e in derivation["T"])
    rng = np.random.default_rng(SEED + 6)
    for s in random_states(rng, N_POINTS):
        p = RobotParams(R=1.1, k=2.5, c=0.2)
        Tm = np.asarray(T(s[0], s[1], 0.2), float)
        Tlib = np.column_stack(
            [rotor_speeds_from_inputs(s, e, 0.2) for e in np.eye(2)]
        )  # columns: images of the unit inputs
        np.testing.assert_allclose(Tlib, Tm, atol=NUM_TOL)
        u = rng.normal(size=2)
        q = rotor_speeds_from_inputs(s, u, 0.2)
        np.testing.assert_allclose(control_matrix_H(s, p)[:2] @ q, u, atol=NUM_TOL)
        np.testing.assert_allclose(inputs_from_rotor_speeds(s, q, 0.2), u, atol=NUM_TOL)


def test_fields_G_equal_H_times_T(derivation):
    G = derivation["G"]
    # the hand-written (12)-(13) fields are exactly H T (proven symbolically, k, c, R free)
    for j, g in enumerate((derivation["g1"], derivation["g2"])):
        for i in range(5):
            assert is_trig_zero(G[i, j] - g[i]), (i, j, G[i, j])
    Gf = sp.lambdify((th, ph, ps, k_, c_, R_), G, "numpy")
    rng = np.random.default_rng(SEED + 7)
    for k in (0.0, 2.5, 10.0):
        p = RobotParams(R=1.4, k=k, c=0.3)
        for s in random_states(rng, 5):
            np.testing.assert_allclose(
                control_fields_G(s, p), np.asarray(Gf(*s[:3], k, 0.3, 1.4), float), atol=1e-11
            )


# ------------------------------------------------------------------------------------------------
# Lie brackets, rank and Γ (14)-(20)


@pytest.mark.slow
@pytest.mark.parametrize("k", [0.0, 1.7, 2.5, 10.0])
@pytest.mark.parametrize("psi0", [0.0, 0.7, -2.3, math.pi])
def test_gamma_is_inverse_of_bracket_frame(gamma_symbolic, k, psi0):
    gam, (p0, _, _) = gamma_symbolic
    Rr = 1.3
    ref = np.asarray(gam.subs({p0: psi0, k_: k, R_: Rr}).evalf(), float)
    np.testing.assert_allclose(gamma_matrix(psi0, RobotParams(R=Rr, k=k)), ref, atol=NUM_TOL)


def test_gamma_signs_of_gamma42_gamma51(gamma_symbolic):
    """The text shows γ42 = γ51; the derived inverse has γ42 = −γ51 = 1/(3k − 1)."""
    gam, _ = gamma_symbolic
    assert sp.simplify(gam[3, 1] - 1 / (3 * k_ - 1)) == 0
    assert sp.simplify(gam[4, 0] + 1 / (3 * k_ - 1)) == 0
    assert sp.simplify(gam[2, 2] - 1 / (2 * k_ - 1)) == 0


@pytest.mark.parametrize("k", [0.0, 2.5, 10.0])
def test_brackets_span_off_singular_line(brackets, k):
    f = sp.lambdify((th, ph, ps, k_, R_), list(brackets), "numpy")
    rng = np.random.default_rng(SEED + 8)
    for s in random_states(rng, N_POINTS, lim=1.45):
        M = np.column_stack([np.asarray(v, float).ravel() for v in f(*s[:3], k, 1.0)])
        sv = np.linalg.svd(M, compute_uv=False)
        assert sv[-1] > RANK_TOL * sv[0], (s, sv)


@pytest.fixture(scope="module")
def rotor_brackets(derivation):
    """h1, h2 (columns of H at c = 1), h3 = [h1, h2], h4 = [h1, h3], h5 = [h2, h3], h6 = [h1, h4]."""
    H = derivation["H"].subs(c_, 1)
    h1, h2 = H[:, 0], H[:, 1]
    h3 = bracket(h1, h2)
    h4 = bracket(h1, h3)
    h5 = bracket(h2, h3)
    h6 = bracket(h1, h4)
    return sp.lambdify((th, ph, ps, k_, R_), [h1, h2, h3, h4, h5, h6], "numpy")


@pytest.mark.parametrize("k", [1.7, 2.5, 10.0])
def test_rotor_fields_rank_on_singular_line(rotor_brackets, k):
    """On ϑ = ±π/2 the fields h1, h2 of H are regular: {h1, h2, h3, h4, h5} has rank 4 and
    {h1, h2, h3, h4, h6 = [h1, h4]} rank 5 (controllable through the line)."""
    f = rotor_brackets
    rng = np.random.default_rng(SEED + 9)
    for _ in range(6):
        phi, psi = rng.uniform(-1.3, 1.3), rng.uniform(-math.pi, math.pi)
        for theta in (math.pi / 2, -math.pi / 2):
            h = [np.asarray(v, float).ravel() for v in f(theta, phi, psi, k, 1.0)]
            assert np.isfinite(np.concatenate(h)).all()
            sv5 = np.linalg.svd(np.column_stack(h[:5]), compute_uv=False)
            assert sv5[-1] < 1e-13 * sv5[0] and sv5[-2] > RANK_TOL * sv5[0], sv5  # rank 4
            sv6 = np.linalg.svd(np.column_stack([*h[:4], h[5]]), compute_uv=False)
            assert sv6[-1] > RANK_TOL * sv6[0], sv6  # rank 5
    # sanity: off the line h1..h5 already span (rank 5), so the drop is specific to ϑ = ±π/2
    h = [np.asarray(v, float).ravel() for v in f(0.4, 0.3, 0.2, k, 1.0)]
    assert np.linalg.matrix_rank(np.column_stack(h[:5])) == 5


# ------------------------------------------------------------------------------------------------
# Privileged coordinates and the nilpotent truncation (21)-(31)


@pytest.fixture(scope="module")
def weighted_expansion(derivation, gamma_symbolic):
    """Fields of (12) in z = Γ(x − x0), with z_i → ε^{w_i} z_i, Taylor coefficients in ε."""
    gam, (p0, x0, y0) = gamma_symbolic
    z = sp.symbols("z1:6", real=True)
    eps = sp.Symbol("epsilon")
    scaled = sp.Matrix([eps**w * zi for w, zi in zip(WEIGHTS, z, strict=True)])
    x_of_z = sp.Matrix([0, 0, p0, x0, y0]) + gam.inv() * scaled
    sub = dict(zip(STATE, x_of_z, strict=True))
    coeffs = []  # coeffs[field][component] = [c_0, ..., c_{w_j - 1}]
    for g in (derivation["g1"], derivation["g2"]):
        F = gam * g.subs(sub)
        coeffs.append(
            [
                [
                    sp.simplify(sp.diff(F[j], eps, m).subs(eps, 0) / sp.factorial(m))
                    for m in range(WEIGHTS[j])
                ]
                for j in range(5)
            ]
        )
    return coeffs, z, p0


@pytest.mark.slow
def test_weighted_truncation_has_no_terms_below_degree_minus_one(weighted_expansion):
    """In privileged coordinates every component j has weighted order ≥ w_j − 1."""
    coeffs, _, _ = weighted_expansion
    for field_c in coeffs:
        for j, cj in enumerate(field_c):
            for m in range(WEIGHTS[j] - 1):
                assert cj[m] == 0, (j, m, cj[m])


def test_weighted_truncation_equals_approximate_fields(weighted_expansion):
    coeffs, z, p0 = weighted_expansion
    trunc = sp.Matrix([[coeffs[f][j][-1] for f in range(2)] for j in range(5)])
    # the truncation does not depend on ψ0 (z3 measured from the expansion point)
    assert all(sp.simplify(sp.diff(e, p0)) == 0 for e in trunc)
    # and each component is homogeneous of weighted degree w_j − 1
    f = sp.lambdify((*z, k_, R_, p0), trunc, "numpy")
    rng = np.random.default_rng(SEED + 10)
    for k in (0.0, 2.5, 10.0):
        p = RobotParams(R=1.3, k=k)
        for zz in rng.normal(size=(N_POINTS, 5)):
            ref = np.asarray(f(*zz, k, 1.3, 0.9), float)
            np.testing.assert_allclose(approximate_fields(zz, p), ref, atol=NUM_TOL)


def _lie(expr, field):
    return (sp.Matrix([expr]).jacobian(XV) * field)[0]


@pytest.mark.parametrize("psi0", [0.0, 1.1])
def test_gamma_coordinates_are_privileged(derivation, gamma_symbolic, psi0):
    """Lie derivatives of y_j = (Γ(x − x0))_j along g1, g2 of order < w_j vanish at x0, and some
    derivative of order w_j does not (nonholonomic order exactly w_j)."""
    gam, (p0, x0s, y0s) = gamma_symbolic
    vals = {p0: psi0, x0s: 0.4, y0s: -0.2, k_: sp.Rational(5, 2), R_: 1}
    x0 = sp.Matrix([0, 0, psi0, 0.4, -0.2]).subs(vals)
    y = gam.subs(vals) * (XV - x0)
    g = [derivation["g1"].subs(vals), derivation["g2"].subs(vals)]
    at = dict(zip(STATE, x0, strict=True))
    for j in range(5):
        w = WEIGHTS[j]
        for order in range(1, w + 1):
            values = []
            for seq in itertools.product((0, 1), repeat=order):
                e = y[j]
                for i in seq:
                    e = _lie(e, g[i])
                values.append(float(sp.N(e.subs(at))))
            if order < w:
                assert max(abs(v) for v in values) < 1e-12, (j, order, values)
            else:
                assert max(abs(v) for v in values) > 1e-3, (j, order, values)
    assert abs(float(sp.N(y[2].subs(at)))) < 1e-15  # z3 is measured from ψ0
