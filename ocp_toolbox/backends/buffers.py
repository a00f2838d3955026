"""CasADi function calls through evaluation buffers, into NumPy arrays.

Calling a CasADi ``Function`` with NumPy arguments converts them to ``DM`` and back, and that
conversion costs more than the evaluation of a small function; it also creates CasADi objects,
whose reference counts are not safe to touch from several threads at once. A
:class:`BufferedCall` instead evaluates through ``Function.buffer()`` into arrays it owns: no
conversion, and one per solve, so concurrent solves never share one.

CasADi stores a (rows, cols) matrix column-major, which is the memory of a C-ordered
(cols, rows) NumPy array: the buffers are allocated that way and returned transposed.
"""
from __future__ import annotations

import numpy as np

try:   # SciPy's kernels Y += A X into a fixed buffer, without A @ X's dispatch and allocation
    from scipy.sparse._sparsetools import csr_matvec as _csr_matvec
    from scipy.sparse._sparsetools import csr_matvecs as _csr_matvecs
except ImportError:   # pragma: no cover - private module moved; the public product is used
    _csr_matvec = _csr_matvecs = None


def csr_into(A, x: np.ndarray, out: np.ndarray) -> np.ndarray:
    """out = A x for a CSR matrix ``A`` with summed duplicates, written into the buffer ``out``
    (C-ordered, A.shape[0] · k values): ``x`` a vector, or an (A.shape[1], k) matrix of k
    columns."""
    x = np.ascontiguousarray(x, dtype=float)
    if _csr_matvec is None:   # pragma: no cover
        out[...] = (A @ x).reshape(out.shape)
        return out
    out.fill(0.0)
    if x.ndim == 1:
        _csr_matvec(A.shape[0], A.shape[1], A.indptr, A.indices, A.data, x, out.reshape(-1))
    else:
        _csr_matvecs(A.shape[0], A.shape[1], x.shape[1], A.indptr, A.indices, A.data,
                     x.reshape(-1), out.reshape(-1))
    return out


class BufferedCall:
    """``fun`` evaluated into its own buffers; every input and output must be dense."""

    def __init__(self, fun):
        for i in range(fun.n_in()):
            if not fun.sparsity_in(i).is_dense():
                raise ValueError(f"{fun.name()}: input {i} is not dense")
        for i in range(fun.n_out()):
            if not fun.sparsity_out(i).is_dense():
                raise ValueError(f"{fun.name()}: output {i} is not dense")
        self.fun = fun
        self.ins = [np.zeros((fun.size2_in(i), fun.size1_in(i))) for i in range(fun.n_in())]
        self.outs = [np.zeros((fun.size2_out(i), fun.size1_out(i))) for i in range(fun.n_out())]
        buf, self._evaluate = fun.buffer()
        for i, a in enumerate(self.ins):
            buf.set_arg(i, memoryview(a))
        for i, o in enumerate(self.outs):
            buf.set_res(i, memoryview(o))
        self._buf = buf            # must outlive its evaluator

    def __call__(self, *args) -> list[np.ndarray]:
        """The outputs (fresh arrays of the function's shapes) at the inputs ``args``; raises
        CasADi's RuntimeError when the evaluation fails (an integrator, say)."""
        return [o.T.copy() for o in self.views(*args)]

    def views(self, *args) -> list[np.ndarray]:
        """The outputs at ``args`` as the buffers themselves, in CasADi's memory layout (an
        output (rows, cols) as a C-ordered (cols, rows) array): no copy, valid until the next
        call of this BufferedCall."""
        for a, dst in zip(args, self.ins):
            dst[...] = np.asarray(a, dtype=float).reshape(dst.shape[::-1]).T
        self._evaluate()
        return self.outs


def call(fun, *args) -> list[np.ndarray]:
    """``fun`` at ``args`` through a fresh buffer (see the module docstring)."""
    return BufferedCall(fun)(*args)
