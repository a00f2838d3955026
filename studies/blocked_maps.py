"""What a map over many points costs per point, compiled point by point and compiled in blocks.

    python studies/blocked_maps.py

For point functions of two_link's equations, compiled (the disk cache; compiled first if
needed), the evaluation of ``f.map(P)`` (CasADi's serial map: one call of the compiled function
per point) against :func:`ocp_toolbox.codegen.blocked_map` (the compiled map over
``OptimalityConditions.BLOCK`` points, mapped, and the remainder), through evaluation buffers
as the backends call them: the best of 15 repeats in alternation, in microseconds, and whether
the outputs are equal to the bit. Prints a Markdown table.
"""
from __future__ import annotations

import sys
import timeit
from pathlib import Path

import numpy as np

import ocp_toolbox as ot
from ocp_toolbox import codegen
from ocp_toolbox.equations import optimality_conditions

ROOT = Path(__file__).resolve().parent
#: (function, points): the HFE residual Jacobian at N = 25 and 3200 (CHFE: 2 points an
#: element), the effort and its derivatives at N = 1000 quintic elements (5 points an element)
#: and at N = 25 cubic ones (4), the measures on a metrics grid
CASES = [("residual_jacobian", 50), ("residual_jacobian", 6400), ("residual", 50),
         ("effort", 5000), ("effort_derivatives", 5000), ("effort_derivatives", 100),
         ("measures", 150)]


class _Buffered:
    """A function evaluated through its buffers (inputs C-ordered (points, rows), outputs by
    their nonzeros), as the backends' workspaces evaluate it."""

    def __init__(self, fun):
        self.outs = [np.zeros(fun.nnz_out(i)) for i in range(fun.n_out())]
        self.buf, self.evaluate = fun.buffer()
        for i, o in enumerate(self.outs):
            self.buf.set_res(i, memoryview(o))
        self.z = None

    def __call__(self, z: np.ndarray) -> list[np.ndarray]:
        """The outputs as the buffers themselves (valid until the next call)."""
        self.z = np.ascontiguousarray(z.T)
        self.buf.set_arg(0, memoryview(self.z))
        self.evaluate()
        return self.outs


def best_us(calls, z, number: int = 100, repeats: int = 15) -> list[float]:
    """Best time of each call in µs, the calls timed in alternation (a slow phase of the
    machine hits both)."""
    best = [float("inf")] * len(calls)
    for _ in range(repeats):
        for k, call in enumerate(calls):
            best[k] = min(best[k], timeit.timeit(lambda: call(z), number=number) / number)
    return [b * 1e6 for b in best]


def main() -> int:
    problem = ot.load_problem(ROOT / "problems" / "two_link.toml")
    oc = optimality_conditions(problem.model)
    B = oc.BLOCK
    print(f"two_link, compiled point functions; block = {B} points; best of 15 in alternation, "
          "µs per map call\n")
    print("| function | points | point by point | in blocks | per point: by point, in blocks "
          "| equal |")
    print("|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for name, P in CASES:
        point = oc.compiled(name)
        bundle = oc._compiled_bundle(wait=True, group=oc._group(name))
        block = bundle.get(codegen.block_name(name, B))
        if point is getattr(oc, name) or block is None:
            print(f"| {name} | {P} | not compiled: {oc.jit_status(name)} | | | |")
            continue
        z = 0.1 * rng.standard_normal((point.size1_in(0), P))
        plain, blocked = _Buffered(point.map(P)), _Buffered(codegen.blocked_map(point, block,
                                                                                 B, P))
        first = [o.copy() for o in plain(z)]
        equal = all(np.array_equal(a, b) for a, b in zip(first, blocked(z)))
        t0, t1 = best_us([plain, blocked], z)
        print(f"| {name} | {P} | {t0:.1f} | {t1:.1f} | {t0 / P:.3f}, {t1 / P:.3f} | "
              f"{'yes' if equal else 'NO'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
