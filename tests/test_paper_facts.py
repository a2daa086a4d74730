"""The two facts of docs/theory.md about the paper's LMI (29)."""

import numpy as np
import pytest

from cosim import design_its
from cosim.design.paper_lmi import dc_gain_r_to_Y, paper_lmi29_matrices, solve_paper_lmi29, vv_block

pytestmark = pytest.mark.slow


def test_vv_block_is_identity_for_any_structured_Q_Z(model, designed):
    """With Q31 = Q32 = 0 (28), the (v,v) block of (29)'s (1,1) entry is exactly I."""
    At, Bt, _ = paper_lmi29_matrices(model, designed["noninteracting"])
    rng = np.random.default_rng(3)
    for _ in range(5):
        L = rng.normal(size=(12, 12))
        Q = np.zeros((18, 18))
        Q[:12, :12] = L @ L.T + np.eye(12)
        Q[12:, 12:] = np.diag(rng.uniform(0.1, 10, 6))
        Z = np.hstack([np.zeros((6, 12)), np.diag(rng.normal(size=6))])
        np.testing.assert_array_equal(vv_block(At, Bt, Q, Z), np.eye(6))


def test_lmi29_with_structure28_infeasible(model, designed):
    status, gamma = solve_paper_lmi29(model, designed["noninteracting"])
    assert status == "infeasible"
    assert gamma is None


@pytest.mark.parametrize("name", ["noninteracting", "its", "paper-noninteracting", "paper-its"])
def test_dc_gain_r_to_Y_is_identity(model, designed, name):
    """Integral action: T_rY(0) = I, so any L2 gain from d containing r is >= 1."""
    np.testing.assert_allclose(dc_gain_r_to_Y(model, designed[name]), np.eye(6), atol=1e-9)


def test_gamma_at_least_one_when_r_in_d(model, spec):
    g = design_its(model, spec, include_reference=True)
    assert g.certificate["gamma_synthesis"] >= 1.0 - 1e-6
