"""Sparse products on Dr.Jit, for the optimizer's per-vertex and per-face work.

numpy runs an element-wise pass at a time on one core, so a loss over 600k faces reads
and writes a few dozen arrays of 7 MB each; Dr.Jit fuses the passes between two sparse
products into one kernel on every core (and on the GPU under ``cuda_ad_rgb``). The mesh
state stays in numpy: a caller uploads its columns with :func:`upload`, runs the
products and the element-wise work here, and takes the results back as an (N, k) array
with :func:`download`.

Scalars that change from call to call must enter kernels as :func:`opaque` values:
a Python number becomes a literal in the kernel, and every new literal compiles a new
kernel (about 0.1 s each).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .. import backend


def jit_types(dtype: type = np.float32):
    """(module, Float, UInt32) of the active variant's Dr.Jit AD backend (``drjit.llvm.ad``
    or ``drjit.cuda.ad``), Float of ``dtype`` (float32 or float64)."""
    import drjit as dr

    mi = backend.ensure()
    mod = dr.cuda.ad if mi.variant().startswith("cuda") else dr.llvm.ad
    if np.dtype(dtype) == np.float32:
        return mod, mod.Float, mod.UInt32
    if np.dtype(dtype) == np.float64:
        return mod, mod.Float64, mod.UInt32
    raise ValueError(f"jit_types: dtype must be float32 or float64, got {np.dtype(dtype)}")


def upload(cls, array: np.ndarray, dtype) -> object:
    """``array`` (N,) as the Dr.Jit type ``cls`` (an aligned copy, see ``to_drjit``; a
    strided column of an (N, k) array is read in place)."""
    from ..render.scene import to_drjit

    return to_drjit(cls, array, dtype)


def download(rows) -> np.ndarray:
    """(N, k) float64 numpy array whose columns are k Dr.Jit arrays of length N (evaluated
    together; each column written in one pass)."""
    import drjit as dr

    dr.eval(*rows)
    cols = [np.asarray(r) for r in rows]
    out = np.empty((len(cols[0]) if cols else 0, len(cols)))
    for k, c in enumerate(cols):
        out[:, k] = c
    return out


def opaque(cls, value: float):
    """``value`` as an evaluated one-element ``cls``: enters kernels as data, not as a
    literal that would compile a new kernel for every new value."""
    import drjit as dr

    return dr.opaque(cls, value)


class JitCSR:
    """A (M, N) CSR matrix, or its sparsity pattern, applied on Dr.Jit.

    Each output entry loops over its row's stored entries (a symbolic loop: one kernel
    whatever the row lengths, so a new topology compiles nothing). :meth:`row_sums` takes
    any per-entry term; :meth:`__call__` is the matrix product.

    Args:
        matrix: the (M, N) sparse matrix.
        types: :func:`jit_types` of the arrays it is applied to.
        weighted: keep the stored values (False: every entry counts 1, the matrix is a
            0/1 pattern; False is refused for a matrix that holds other values).
    """

    def __init__(self, matrix: sp.spmatrix, types, weighted: bool = True):
        m = sp.csr_matrix(matrix)
        _, self.Float, self.UInt = types
        self.shape = m.shape
        indptr = m.indptr.astype(np.uint32)
        self._start = upload(self.UInt, indptr[:-1], np.uint32)
        self._end = upload(self.UInt, indptr[1:], np.uint32)
        self._index = upload(self.UInt, m.indices, np.uint32)
        ones = bool(np.all(m.data == 1))
        if not weighted and not ones:
            raise ValueError("JitCSR: weighted=False for a matrix with values other than 1")
        self._data = None if ones else upload(self.Float, m.data, np_dtype(self.Float))

    def row_sums(self, term, k: int) -> list:
        """k arrays of length M: for each row i, the sum over its entries (j, column c)
        of ``term(j, c)`` (k Dr.Jit arrays; j indexes the stored entries)."""
        import drjit as dr

        Float, UInt = self.Float, self.UInt

        def body(j, acc):
            c = dr.gather(UInt, self._index, j)
            return j + 1, [a + t for a, t in zip(acc, term(j, c))]

        state = (UInt(self._start), [dr.zeros(Float, self.shape[0]) for _ in range(k)])
        _, acc = dr.while_loop(state, lambda j, acc: j < self._end, body)
        return acc

    def __call__(self, rows: list) -> list:
        """The matrix applied to each of ``rows`` (Dr.Jit arrays of length N)."""
        import drjit as dr

        Float = self.Float

        def term(j, c):
            vals = [dr.gather(Float, x, c) for x in rows]
            if self._data is None:
                return vals
            w = dr.gather(Float, self._data, j)
            return [w * v for v in vals]

        return self.row_sums(term, len(rows))


def np_dtype(cls) -> type:
    """The numpy dtype of a Dr.Jit float array type."""
    return np.float64 if cls.__name__.endswith("64") else np.float32


__all__ = ["JitCSR", "download", "jit_types", "np_dtype", "opaque", "upload"]
