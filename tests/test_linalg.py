"""rvops.linalg: the covariance check (each failure a CovarianceError naming the record) and the
PSD square root against its definition L L^T = P."""

import numpy as np
import pytest

from rvops.errors import CovarianceError
from rvops.linalg import check_covariance, psd_sqrt, semidefinite_eigh

# L L^T reproduces P to rounding of O(1) entries.
ROOT_RTOL = 1e-12


def test_psd_sqrt_of_a_definite_matrix_is_its_cholesky_factor():
    rng = np.random.default_rng(1)
    A = rng.standard_normal((6, 6))
    P = A @ A.T + np.eye(6)
    L = psd_sqrt(P)
    np.testing.assert_array_equal(L, np.linalg.cholesky(P))
    np.testing.assert_allclose(L @ L.T, P, rtol=ROOT_RTOL)


def test_psd_sqrt_of_a_singular_matrix_reproduces_it():
    v = np.array([1.0, 2.0, -1.0])
    P = np.outer(v, v)  # rank 1: Cholesky fails
    L = psd_sqrt(P)
    np.testing.assert_allclose(L @ L.T, P, rtol=ROOT_RTOL, atol=1e-14)


def test_psd_sqrt_of_an_indefinite_matrix_names_the_label():
    with pytest.raises(CovarianceError, match="epoch 4: covariance is not positive semi-definite"):
        psd_sqrt(np.diag([1.0, -0.5, 2.0]), "epoch 4")


def test_check_covariance_accepts_rounding_asymmetry_and_symmetrises():
    P = np.diag([4.0, 1.0, 2.0])
    P[0, 1], P[1, 0] = 0.1, 0.1 + 1e-12
    out = check_covariance(P, "rec 1")
    np.testing.assert_array_equal(out, out.T)
    assert out[0, 1] == pytest.approx(0.1 + 5e-13, abs=1e-16)


@pytest.mark.parametrize(
    "cov, message",
    [
        (np.eye(2), r"rec 2: covariance must have shape \(3, 3\), got \(2, 2\)"),
        ("abc", "rec 2: covariance is not numeric"),
        (np.diag([1.0, np.nan, 1.0]), "rec 2: covariance has non-finite entries"),
        (np.array([[1, 0.5, 0], [0, 1, 0], [0, 0, 1.0]]), "rec 2: covariance is not symmetric"),
        (np.diag([1.0, 0.0, 1.0]), r"rec 2: covariance is not positive definite \(smallest eig"),
    ],
)
def test_check_covariance_rejects_with_the_record_named(cov, message):
    with pytest.raises(CovarianceError, match=message):
        check_covariance(cov, "rec 2")


def test_check_covariance_in_a_batch_names_the_offending_matrix():
    P = np.tile(np.eye(3), (2, 4, 1, 1))
    P[1, 2] = np.diag([1.0, -1.0, 1.0])
    with pytest.raises(CovarianceError, match=r"pc_x: covariance at index \(1, 2\) is not pos"):
        check_covariance(P, "pc_x", batched=True, require="semidefinite")
    with pytest.raises(CovarianceError, match=r"P at epoch t = 6 s is not positive definite"):
        check_covariance(
            P.reshape(8, 3, 3), "run", "P", batched=True, element=lambda i: f"at epoch t = {i} s"
        )
    singular = np.diag([1.0, 0.0, 1.0])
    np.testing.assert_array_equal(check_covariance(singular, "r", require="semidefinite"), singular)
    with pytest.raises(CovarianceError, match=r"\(\.\.\., 3, 3\)"):
        check_covariance(np.eye(2), "r", batched=True)


def test_semidefinite_eigh_decomposes_and_rejects_as_check_covariance_does():
    """The eigendecomposition kept by the check: V diag(lam) V^T reproduces the covariance
    (rounding asymmetry aside), a singular one passes, and an indefinite one in a batch
    raises the same error as check_covariance(require="semidefinite")."""
    rng = np.random.default_rng(2)
    A = rng.standard_normal((4, 3, 3))
    P = A @ np.swapaxes(A, 1, 2)
    P[1] = np.outer([1.0, 2.0, -1.0], [1.0, 2.0, -1.0])  # rank 1
    P[3, 0, 1] += 1e-12 * np.abs(P[3]).max()  # asymmetric by rounding: accepted
    lam, vec = semidefinite_eigh(P, "pc")
    check_covariance(P, "pc", batched=True, require="semidefinite")
    np.testing.assert_allclose(lam, np.linalg.eigvalsh(P), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(vec * lam[:, None, :] @ np.swapaxes(vec, 1, 2), P, atol=1e-12)
    P[2] = np.diag([1.0, -0.5, 2.0])
    with pytest.raises(CovarianceError) as expected:
        check_covariance(P, "pc", batched=True, require="semidefinite")
    with pytest.raises(
        CovarianceError, match=r"pc: covariance at index \(2,\) is not positive semi"
    ) as got:
        semidefinite_eigh(P, "pc")
    assert str(got.value) == str(expected.value)
