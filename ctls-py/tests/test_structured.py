"""ctls.solve: the classical structured CTLS problem from NumPy and
scipy.sparse, against independent references."""

import numpy as np
import pytest
import scipy.sparse as sp

import ctls


def tls_by_svd(h, z):
    """Golub and Van Loan's total least squares: the right singular vector
    of [H z] of the smallest singular value."""
    _, _, vt = np.linalg.svd(np.column_stack([h, z]))
    v = vt[-1]
    return -v[:-1] / v[-1]


def unstructured(n, l):
    """Every entry of [H z] its own noise component, column by column."""
    k = n * (l + 1)
    return [sp.csr_matrix((np.ones(n), (np.arange(n), j * n + np.arange(n))), shape=(n, k)) for j in range(l + 1)]


def test_unstructured_problem_is_total_least_squares():
    # With every entry of [H z] independently noisy with one variance, the
    # CTLS minimiser is the classical TLS solution.
    rng = np.random.default_rng(1)
    n, l = 40, 3
    x_true = np.array([1.0, -2.0, 0.5])
    h0 = rng.normal(size=(n, l))
    h = h0 + 0.05 * rng.normal(size=(n, l))
    z = h0 @ x_true + 0.05 * rng.normal(size=n)
    s = ctls.solve(h, z, unstructured(n, l))
    assert s.converged, s.termination
    np.testing.assert_allclose(s.x, tls_by_svd(h, z), rtol=1e-8, atol=1e-10)
    assert s.covariance is not None and s.covariance.shape == (l, l)
    assert s.e.shape == (n * (l + 1),)
    # The perturbation makes the equations hold.
    f = unstructured(n, l)
    corrected = (h + np.column_stack([fj @ s.e for fj in f[:l]])) @ s.x - (z + f[l] @ s.e)
    assert np.max(np.abs(corrected)) < 1e-8


def test_dense_and_sparse_structure_matrices_agree():
    rng = np.random.default_rng(2)
    n, l = 30, 2
    h = rng.normal(size=(n, l))
    z = h @ np.array([0.3, 1.7]) + 0.01 * rng.normal(size=n)
    f = unstructured(n, l)
    a = ctls.solve(h, z, f)
    b = ctls.solve(h, z, [fj.toarray() for fj in f])
    np.testing.assert_array_equal(a.x, b.x)
    assert a.cost == b.cost


def arx(t, seed):
    """Errors-in-variables ARX y(k) = a y(k-1) + b u(k-1): H Toeplitz in the
    noisy samples of y and u (E = [ỹ(0..t), ũ(0..t)])."""
    rng = np.random.default_rng(seed)
    u0 = rng.normal(size=t + 1)
    y0 = np.zeros(t + 1)
    for k in range(1, t + 1):
        y0[k] = 0.8 * y0[k - 1] + 0.5 * u0[k - 1]
    y = y0 + 0.1 * rng.normal(size=t + 1)
    u = u0 + 0.1 * rng.normal(size=t + 1)
    h = np.column_stack([y[:-1], u[:-1]])
    z = y[1:]
    k = 2 * (t + 1)
    fy = ctls.shift(t, k, 0)          # ỹ(k-1)
    fu = ctls.shift(t, k, t + 1)      # ũ(k-1)
    fz = ctls.shift(t, k, 1)          # ỹ(k)
    return h, z, [fy, fu, fz]


def test_toeplitz_problem_dense_and_sparse_paths_agree():
    h, z, f = arx(300, 3)
    dense = ctls.solve(h, z, f, storage="dense")
    sparse = ctls.solve(h, z, f, storage="sparse")
    assert dense.converged and sparse.converged
    np.testing.assert_allclose(sparse.x, dense.x, rtol=1e-9)
    np.testing.assert_allclose(sparse.covariance, dense.covariance, rtol=1e-9)
    assert abs(sparse.x[0] - 0.8) < 0.05 and abs(sparse.x[1] - 0.5) < 0.05


def test_builders_match_their_definitions():
    f = ctls.toeplitz(4, 3, 8, 2)
    assert len(f) == 3
    for j, fj in enumerate(f):
        assert fj.shape == (4, 8)
        d = fj.toarray()
        for i in range(4):
            assert d[i, 2 + i - j] == 1.0 and d[i].sum() == 1.0
    g = ctls.hankel(3, 2, 5)
    assert [(np.argmax(gj.toarray(), axis=1)).tolist() for gj in g] == [[0, 1, 2], [1, 2, 3]]
    s = ctls.selection(5, [4, 0])
    assert s.toarray().tolist() == [[0, 0, 0, 0, 1], [1, 0, 0, 0, 0]]
    with pytest.raises(ValueError, match="Toeplitz column"):
        ctls.toeplitz(4, 3, 8, 0)


def test_noise_covariance_forms():
    rng = np.random.default_rng(4)
    n, l = 25, 2
    h = rng.normal(size=(n, l))
    z = h @ np.array([1.0, 2.0]) + 0.01 * rng.normal(size=n)
    f = unstructured(n, l)
    k = n * (l + 1)
    q = np.full(k, 0.5)
    a = ctls.solve(h, z, f, Q=q)
    b = ctls.solve(h, z, f, Q=np.diag(q))
    np.testing.assert_array_equal(a.x, b.x)


def test_bad_arguments_name_the_argument():
    h = np.ones((5, 2))
    z = np.ones(5)
    f = unstructured(5, 2)
    with pytest.raises(ValueError, match=r"z: expected shape \(5,\), got \(4,\)"):
        ctls.solve(h, z[:4], f)
    with pytest.raises(ValueError, match="F: expected L \\+ 1 = 3 structure matrices, got 2"):
        ctls.solve(h, z, f[:2])
    with pytest.raises(TypeError, match="H: expected real numbers, got an array of dtype complex128"):
        ctls.solve(h + 1j, z, f)
    with pytest.raises(ValueError, match=r"Q: expected shape \(15, 15\)"):
        ctls.solve(h, z, f, Q=np.eye(3))
    with pytest.raises(ValueError, match="weighting: 'l1' is not one of ml, frobenius"):
        ctls.solve(h, z, f, weighting="l1")
    with pytest.raises(ValueError, match="storage: expected one of auto"):
        ctls.solve(h, z, f, storage="gpu")


def test_views_and_integer_arrays_are_accepted():
    rng = np.random.default_rng(5)
    n, l = 20, 2
    h = np.asfortranarray(rng.normal(size=(n, l)))
    z = h @ np.array([1.0, -1.0]) + 0.01 * rng.normal(size=n)
    zz = np.repeat(z, 2)[::2]  # a strided view of the same values
    f = unstructured(n, l)
    a = ctls.solve(h, zz, f)
    b = ctls.solve(np.ascontiguousarray(h), np.ascontiguousarray(z), f)
    np.testing.assert_array_equal(a.x, b.x)
    s = ctls.solve(np.array([[1], [2], [3]]), np.array([2, 4, 6]), unstructured(3, 1))
    np.testing.assert_allclose(s.x, [2.0], rtol=1e-12)


def offsets(groups, seed):
    """`groups` groups of three points on y = c_g + 2x, each point noisy in
    x and y and each group sharing one more noise term (a reading common to
    its three y values): the noise couples each group's equations only, and
    every c_g is local to its group."""
    rng = np.random.default_rng(seed)
    n, l = 3 * groups, groups + 1
    x0 = rng.uniform(0, 5, size=n)
    c = rng.normal(size=groups)
    g = np.repeat(np.arange(groups), 3)
    y = c[g] + 2.0 * x0 + 0.05 * rng.normal(size=n) + np.repeat(0.05 * rng.normal(size=groups), 3)
    x = x0 + 0.05 * rng.normal(size=n)
    h = np.zeros((n, l))
    h[np.arange(n), g] = 1.0
    h[:, -1] = x
    k = 2 * n + groups
    zero = sp.csr_matrix((n, k))
    fx = -sp.csr_matrix((np.ones(n), (np.arange(n), np.arange(n))), shape=(n, k))
    rows = np.concatenate([np.arange(n), np.arange(n)])
    cols = np.concatenate([n + np.arange(n), 2 * n + g])
    fz = -sp.csr_matrix((np.ones(2 * n), (rows, cols)), shape=(n, k))
    return h, y, [zero] * groups + [fx, fz], np.full(k, 0.05**2)


def test_noise_coupled_within_groups_takes_the_block_path_and_agrees():
    h, z, f, q = offsets(40, 5)
    blocks = ctls.solve(h, z, f, Q=q, storage="blocks")
    auto = ctls.solve(h, z, f, Q=q)
    sparse = ctls.solve(h, z, f, Q=q, storage="sparse")
    assert blocks.converged and sparse.converged
    np.testing.assert_allclose(blocks.x, sparse.x, rtol=1e-9)
    np.testing.assert_allclose(auto.x, sparse.x, rtol=1e-9)
    np.testing.assert_allclose(blocks.covariance, sparse.covariance, rtol=1e-8, atol=1e-14)
    assert abs(blocks.x[-1] - 2.0) < 0.05
    # Too few local unknowns for the block path: it is refused by name.
    h, z, f, q = offsets(5, 5)
    with pytest.raises(ValueError, match="statement by blocks"):
        ctls.solve(h, z, f, Q=q, storage="blocks")


def test_blocks_stated_one_by_one_equal_the_problem_stated_whole():
    groups = 40
    h, z, f, q = offsets(groups, 9)
    n = h.shape[0]
    dense = [fj.toarray() for fj in f]
    blocks = []
    for g in range(groups):
        rows = np.arange(3 * g, 3 * g + 3)
        comps = np.concatenate([rows, n + rows, [2 * n + g]])
        columns = [g, groups]  # the block's offset, then the shared slope
        fb = [dense[j][np.ix_(rows, comps)] for j in columns + [groups + 1]]
        blocks.append((h[np.ix_(rows, columns)], z[rows], fb, q[comps]))
    by_blocks = ctls.solve_blocks(blocks, shared=1)
    whole = ctls.solve(h, z, f, Q=q, storage="sparse")
    assert by_blocks.converged and whole.converged
    np.testing.assert_allclose(by_blocks.x, whole.x, rtol=1e-9)
    np.testing.assert_allclose(by_blocks.covariance, whole.covariance, rtol=1e-8, atol=1e-14)
    assert abs(by_blocks.cost - whole.cost) <= 1e-9 * whole.cost
    # The block-by-block LS start is the whole problem's LS.
    ls = np.linalg.lstsq(h, z, rcond=None)[0]
    np.testing.assert_allclose(ctls.structured._block_least_squares(
        [ctls.structured._arrays(*b) for b in blocks], 1), ls, rtol=1e-9)
    # A block with too few columns, or a malformed one, is named.
    bad = list(blocks)
    bad[3] = (np.ones((3, 0)), z[:3], [np.zeros((3, 7))], q[:7])
    with pytest.raises(ValueError, match=r"blocks\[3\]"):
        ctls.solve_blocks(bad, shared=1)
    with pytest.raises(ValueError, match=r"blocks\[0\]: expected \(H, z, F, Q\)"):
        ctls.solve_blocks([blocks[0][:3]] + blocks[1:], shared=1)
