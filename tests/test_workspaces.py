"""One cached transcription, many concurrent solves: the model/data split of the backends.

A transcription is immutable once built and every buffer a solve writes lives in its own
workspace, so threads that solve different problems through one transcription must give
results bit-identical to the serial solves (before the split, 44 of 120 such solves returned a
wrong PI with status converged, and some runs ended in a segmentation fault).
"""
from __future__ import annotations

import sys
import threading

import numpy as np
import pytest

import ocp_toolbox as ot
from ocp_toolbox.api import transcribe

HORIZONS = (1.0, 1.3, 1.6, 1.9, 2.2, 2.5, 2.8, 3.1)


def _fingerprint(sol):
    # the PI too: it is read through evaluation buffers of the calling thread's own; and the
    # lazy answers, whose solves at 2N and tests run concurrently in other transcriptions
    return (sol.status, sol.niter, {k: v.tobytes() for k, v in sol.nodal.items()}, sol.pi,
            sol.pi_error_estimate, sol.minimality, sol.minimality_detail)


@pytest.fixture
def fast_switching():
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)         # switch threads as often as possible
    yield
    sys.setswitchinterval(old)


@pytest.mark.parametrize("backend, nodes, repeats", [("chfe", 40, 6), ("qhfe", 12, 4),
                                                     ("indirect-shooting", 20, 1),
                                                     ("collocation", 10, 1)])
def test_threads_through_one_transcription_match_serial_solves(two_link, fast_switching,
                                                               backend, nodes, repeats):
    problems = [two_link.with_horizon(T) for T in HORIZONS]
    tr = transcribe(problems[0], backend, nodes)
    serial = [_fingerprint(ot.solve(p, backend=backend, nodes=nodes)) for p in problems]
    assert all(fp[0] == 0 for fp in serial)
    results: dict[tuple[int, int], tuple] = {}
    errors: list[BaseException] = []

    def work(i):
        try:
            for k in range(repeats):
                sol = ot.solve(problems[i], backend=backend, nodes=nodes)
                results[(i, k)] = _fingerprint(sol)
        except BaseException as exc:     # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(len(problems))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert transcribe(problems[0], backend, nodes) is tr        # one transcription served all
    for (i, _), fp in results.items():
        assert fp == serial[i], f"T = {HORIZONS[i]}: a concurrent solve differs from the serial one"


def test_a_cache_hit_does_not_change_the_transcription(two_link):
    """Per-solve options go to the solve, never onto the cached object."""
    tr = transcribe(two_link, "chfe", 30)
    before = dict(tr.structure)
    loose = ot.solve(two_link, backend="chfe", nodes=30, tol=1e-6, max_iterations=7)
    tight = ot.solve(two_link, backend="chfe", nodes=30)
    assert transcribe(two_link, "chfe", 30) is tr and dict(tr.structure) == before
    assert loose.converged and tight.converged and loose.niter <= tight.niter
    assert "tol = 1e-06" in loose.message and "tol = 1e-10" in tight.message


def test_workspace_is_released_and_reused(two_link):
    tr = transcribe(two_link, "chfe", 24)
    with tr.workspace(two_link.T) as ws:
        first = ws
    with tr.workspace(2.0 * two_link.T) as ws:
        assert ws is first and ws.h == pytest.approx(2.0 * two_link.T / 24)
        # nested use gets a workspace of its own
        with tr.workspace(two_link.T) as inner:
            assert inner is not ws
    np.testing.assert_array_equal(ot.solve(two_link, backend="chfe", nodes=24).nodal["q"],
                                  ot.solve(two_link, backend="chfe", nodes=24).nodal["q"])


@pytest.mark.parametrize("backend, nodes", [("chfe", 9), ("qhfe", 5)])
def test_the_superlu_assembly_is_the_banded_matrix(two_link, backend, nodes):
    """The CSC map (derived from the band operator on first use) assembles the same Newton
    matrix as the band storage, entry for entry, for arbitrary Jacobian nonzeros."""
    tr = transcribe(two_link, backend, nodes)
    st = tr.st
    jnz = np.random.default_rng(7).standard_normal(st.P * st.nnz)
    with tr.workspace(two_link.T) as ws:
        ab = ws.assemble(jnz).reshape(st.ldab, st.n_free, order="F").copy()
        csc = ws.csc_matrix(jnz)
    dense = np.zeros((st.n_free, st.n_free))
    for c in range(st.n_free):                      # LAPACK: A[r, c] = ab[kl + ku + r - c, c]
        for r in range(max(0, c - st.ku), min(st.n_free, c + st.kl + 1)):
            dense[r, c] = ab[st.kl + st.ku + r - c, c]
    assert csc.has_canonical_format
    np.testing.assert_array_equal(csc.toarray(), dense)
