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
