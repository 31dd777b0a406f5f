"""optimize.jit_csr: sparse products on Dr.Jit equal scipy's."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from mitremesh.optimize.jit_csr import JitCSR, download, jit_types, upload


def _matrix(rng, shape, density=0.2):
    m = sp.random(*shape, density=density, random_state=rng, format="lil")
    m[3] = 0.0  # an empty row
    return m.tocsr()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_products_equal_scipy(mi, dtype):
    rng = np.random.default_rng(0)
    types = jit_types(dtype)
    x = rng.normal(size=(40, 3))
    cols = [upload(types[1], x[:, k], dtype) for k in range(3)]
    tol = 1e-5 if dtype == np.float32 else 1e-12
    for shape in ((50, 40), (7, 40)):  # two shapes: the same kernels serve both
        m = _matrix(rng, shape)
        out = download(JitCSR(m, types)(cols))
        np.testing.assert_allclose(out, m @ x, rtol=tol, atol=tol)
        pattern = m.copy()
        pattern.data[:] = 1.0
        out = download(JitCSR(pattern, types, weighted=False)(cols))
        np.testing.assert_allclose(out, pattern @ x, rtol=tol, atol=tol)
        assert out.shape == (shape[0], 3) and out.dtype == np.float64
        assert not out[3].any()


def test_row_sums_see_each_entry_and_patterns_refuse_values(mi):
    rng = np.random.default_rng(1)
    types = jit_types(np.float64)
    m = _matrix(rng, (30, 20))
    csr = JitCSR(m, types)

    def term(j, c):  # the entry's index and its column
        return [types[1](j), types[1](c)]

    got = download(csr.row_sums(term, 2))
    rows = np.repeat(np.arange(30), np.diff(m.indptr))
    want_j = np.bincount(rows, np.arange(m.nnz), minlength=30)
    want_c = np.bincount(rows, m.indices, minlength=30)
    np.testing.assert_array_equal(got, np.stack([want_j, want_c], axis=1))
    with pytest.raises(ValueError, match="weighted=False"):
        JitCSR(m, types, weighted=False)
