"""Model invariants against closed forms from the paper's appendix and docs/theory.md."""

from types import SimpleNamespace

import numpy as np
import pytest

from cosim import AvisModel, AvisParameters
from cosim.core.errors import ParameterError
from cosim.core.model import point_jacobian, skew


def test_skew_is_cross_product():
    rng = np.random.default_rng(1)
    p, v = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(skew(p) @ v, np.cross(p, v), rtol=0, atol=1e-15)


def test_point_motion_matches_eq3():
    # Eq. (3): x_p = x + x0 - y0 phi_z + z0 phi_y, etc.
    q = np.array([0.1, 0.2, 0.3, 0.01, 0.02, 0.03])
    x0, y0, z0 = 0.4, -0.6, -0.2
    x, y, z, px, py, pz = q
    expected = [x - y0 * pz + z0 * py, y + x0 * pz - z0 * px, z - x0 * py + y0 * px]
    np.testing.assert_allclose(point_jacobian([x0, y0, z0]) @ q, expected, rtol=1e-15)


def test_spring1_force_matches_A2(model):
    # (A2): spring 1 deflection along x is (x - x_b) + b phi_z - c phi_y, etc.
    p = model.params
    q = np.array([1e-3, 2e-3, -1e-3, 4e-4, -3e-4, 2e-4])
    x, y, z, px, py, pz = q
    J1 = point_jacobian(p.spring_positions[0])
    expected = [x + p.b * pz - p.c * py, y + p.a * pz + p.c * px, z - p.a * py - p.b * px]
    np.testing.assert_allclose(J1 @ q, expected, rtol=1e-14)


def test_K_D_symmetric_psd(model):
    for mat in (model.K, model.D):
        np.testing.assert_array_equal(mat, mat.T)
        assert np.linalg.eigvalsh(mat).min() >= -1e-9 * np.abs(mat).max()


def test_K_closed_form(model):
    p = model.params
    k = 14180.0
    K = model.K
    # translational stiffness sums over the four springs (docs/theory.md)
    np.testing.assert_allclose(np.diag(K)[:3], 4 * k, rtol=1e-15)
    np.testing.assert_allclose(K[3, 3], 4 * k * (p.b ** 2 + p.c ** 2), rtol=1e-14)
    np.testing.assert_allclose(K[4, 4], 4 * k * (p.a ** 2 + p.c ** 2), rtol=1e-14)
    np.testing.assert_allclose(K[5, 5], 4 * k * (p.a ** 2 + p.b ** 2), rtol=1e-14)
    # y couples to phi_x and x to phi_y through c
    np.testing.assert_allclose(K[1, 3], 4 * k * p.c, rtol=1e-14)
    np.testing.assert_allclose(K[0, 4], -4 * k * p.c, rtol=1e-14)
    assert K[2, 3] == K[2, 4] == K[5, 0] == 0.0


def test_natural_frequencies_literal_table1(model):
    """Six modes from closed forms: z and phi_z alone, (x, phi_y) and (y, phi_x) pairs."""
    p, k = model.params, 14180.0
    kt, kc = 4 * k, 4 * k * p.c

    def pair(J, krot):
        # det([[kt - w2 m, -/+kc], [., krot - w2 J]]) = 0
        a, b, c = p.m * J, -(kt * J + krot * p.m), kt * krot - kc ** 2
        return np.sqrt(np.roots([a, b, c]))

    w = np.concatenate([[np.sqrt(kt / p.m), np.sqrt(4 * k * (p.a ** 2 + p.b ** 2) / p.Jzz)],
                        pair(p.Jyy, 4 * k * (p.a ** 2 + p.c ** 2)),
                        pair(p.Jxx, 4 * k * (p.b ** 2 + p.c ** 2))])
    np.testing.assert_allclose(model.natural_frequencies(), np.sort(w) / (2 * np.pi),
                               rtol=1e-12)
    # the vertical mode of the text: 2.23 Hz (docs/theory.md)
    assert np.sqrt(kt / p.m) / (2 * np.pi) == pytest.approx(2.2335, abs=1e-4)


def test_Ba_column1(model):
    p = model.params
    np.testing.assert_allclose(model.Ba[:, 0], [1, 0, 0, 0, -(p.c + p.l_xz), p.l_xy],
                               rtol=1e-15)


def test_Ba_matches_A1_torque_sums(model):
    p = model.params
    f = np.arange(1.0, 9.0)
    fx1, fx2, fy1, fy2, fz1, fz2, fz3, fz4 = f
    U = model.Ba @ f
    np.testing.assert_allclose(U[:3], [fx1 + fx2, fy1 + fy2, fz1 + fz2 + fz3 + fz4])
    np.testing.assert_allclose(U[3], p.l_zy * (fz2 + fz3 - fz1 - fz4)
                               + (p.c + p.l_yz) * (fy1 + fy2))
    np.testing.assert_allclose(U[4], p.l_zx * (fz3 + fz4 - fz1 - fz2)
                               - (p.c + p.l_xz) * (fx1 + fx2))
    np.testing.assert_allclose(U[5], p.l_yx * (fy1 - fy2) + p.l_xy * (fx1 - fx2))


def test_pseudo_inverses(model):
    np.testing.assert_allclose(model.Ba @ model.Ba_pinv, np.eye(6), atol=1e-14)
    np.testing.assert_allclose(model.R_pinv @ model.R, np.eye(6), atol=1e-14)


def test_R_follows_A4(model):
    """Rows y1 and y2 differ (Eq. 6 prints them equal; A4 is right, docs/theory.md)."""
    p = SimpleNamespace(**model.params.sensor_arms)
    R = model.R
    np.testing.assert_allclose(R[2], [0, 1, 0, p.L_yz, 0, p.L_yx], rtol=1e-15)
    np.testing.assert_allclose(R[3], [0, 1, 0, p.L_yz, 0, -p.L_yx], rtol=1e-15)
    np.testing.assert_allclose(R[0], [1, 0, 0, 0, -p.L_xz, p.L_xy], rtol=1e-15)
    np.testing.assert_allclose(R[4], [0, 0, 1, -p.L_zy, -p.L_zx, 0], rtol=1e-15)
    np.testing.assert_allclose(R[6], [0, 0, 1, p.L_zy, p.L_zx, 0], rtol=1e-15)


def test_sensor_positions_are_parameters():
    R = AvisModel(AvisParameters(L_zx=0.5)).R
    assert R[4, 4] == -0.5


def test_state_space_blocks(model):
    np.testing.assert_array_equal(model.A[:6, 6:], np.eye(6))
    np.testing.assert_allclose(model.A[6:, :6], -np.linalg.solve(model.M, model.K))
    np.testing.assert_allclose(model.B[6:], np.linalg.inv(model.M))
    np.testing.assert_allclose(model.Bg[6:, :6], np.linalg.solve(model.M, model.K))
    np.testing.assert_allclose(model.Bg[6:, 6:], np.linalg.solve(model.M, model.D))


def test_matrices_read_only(model):
    with pytest.raises(ValueError):
        model.K[0, 0] = 1.0


def test_com_offset_moves_every_point():
    """An off-centre payload: the lever arms shift by -com_offset; K gains y-phi_z coupling
    Σ k_y p_x = -4 k_y dx, zero for the symmetric table."""
    dx = 0.02
    p0, p1 = AvisParameters(), AvisParameters(com_offset=[dx, 0.0, 0.0])
    np.testing.assert_allclose(p1.spring_positions, p0.spring_positions - [dx, 0, 0])
    np.testing.assert_allclose(p1.sensor_positions, p0.sensor_positions - [dx, 0, 0])
    assert AvisModel(p0).K[1, 5] == 0.0
    assert AvisModel(p1).K[1, 5] == pytest.approx(-4 * 14180.0 * dx, rel=1e-12)
    with pytest.raises(Exception, match=r"'com_offset' must be 3 finite numbers"):
        AvisParameters(com_offset=[0.0, np.nan, 0.0])


def test_a_geometry_is_computed_once_and_only_the_mass_changes():
    """Models of one geometry share its matrices (a sweep over the mass builds one a
    run); another mass changes M and A, another geometry its own K, and a geometry
    that leaves an axis unobserved is still refused after a good one was kept."""
    from cosim.core import model as model_mod
    a, b = AvisModel(AvisParameters(m=250.0)), AvisModel(AvisParameters(m=350.0))
    for name in AvisModel.GEOMETRY:
        assert getattr(a, name) is getattr(b, name), name
    np.testing.assert_array_equal(b.M[0, 0], 350.0)
    np.testing.assert_allclose(b.A[6:, :6], -np.linalg.inv(b.M) @ b.K, rtol=1e-15)
    assert not np.array_equal(a.A, b.A)
    fresh = model_mod.AvisModel.__new__(model_mod.AvisModel)     # no cache: computed
    fresh.params = AvisParameters(m=350.0)
    for name in AvisModel.GEOMETRY:
        np.testing.assert_array_equal(getattr(b, name), getattr(fresh, name), name)
    stiff = AvisModel(AvisParameters(spring_stiffness=2e4))
    assert stiff.K is not a.K and not np.array_equal(stiff.K, a.K)
    with pytest.raises(ParameterError, match="R has rank"):
        AvisModel(AvisParameters(L_xy=0.0, L_yx=0.0, L_zx=0.0, L_zy=0.0))
    assert len(model_mod._GEOMETRY) <= model_mod._GEOMETRY_KEPT
