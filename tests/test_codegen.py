"""Compiled point functions (ocp_toolbox.codegen) and the caches of the equations.

* The status of compiled code belongs to the model it was compiled for: two models with the same
  function names never report each other's compilation (issue 15).
* The disk cache is keyed by content and found without generating C code; a library that does
  not compute what it stands for (stale or damaged) is compiled again, never used.
* A bad ``OCP_TOOLBOX_JIT*`` variable is one line naming the variable, exit status 2 (issue 16).
* One model's equations serve several threads at once.
"""
import shutil
import sys
import threading

import numpy as np
import pytest

import ocp_toolbox as ot
from ocp_toolbox import cache, codegen
from ocp_toolbox.cli import main
from ocp_toolbox.equations import OptimalityConditions, optimality_conditions, resolve_form
from ocp_toolbox.errors import ConfigError, InputError
from ocp_toolbox.models import TwoLink

from conftest import PROBLEMS

needs_cc = pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    """An empty compile cache and no JIT settings from the environment."""
    for var in ("OCP_TOOLBOX_JIT", "OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("OCP_TOOLBOX_CACHE", str(tmp_path))
    return tmp_path


def _arm(k: int) -> TwoLink:
    """A two-link arm no other test builds (its own equations and compiled code)."""
    return TwoLink(theta=(2.351 + 0.01 * k, 0.084, 0.102, 38.465, 1.825))


@needs_cc
def test_status_belongs_to_the_model(cache_dir, monkeypatch):
    """Same function names, two models: each reports its own compilation."""
    a, b = OptimalityConditions(_arm(1)), OptimalityConditions(_arm(2))
    monkeypatch.setenv("OCP_TOOLBOX_JIT", "0")
    assert a.hot("residual_jacobian") is a.residual_jacobian
    monkeypatch.delenv("OCP_TOOLBOX_JIT")
    compiled = b.compiled("residual_jacobian")
    assert compiled is not b.residual_jacobian
    assert b.jit_status("residual_jacobian").startswith("compiled (")
    assert a.jit_status("residual_jacobian") == "interpreted (OCP_TOOLBOX_JIT=0)"
    assert a.key != b.key
    z = np.random.default_rng(0).normal(size=12)
    ref = np.array(b.residual_jacobian(z)[1])
    assert np.array_equal(np.array(compiled(z)[1]), ref)   # compiled code: the same numbers


@needs_cc
def test_disk_cache_is_keyed_by_content_and_checked(cache_dir, monkeypatch):
    oc = OptimalityConditions(_arm(3))
    funs = [getattr(oc, name) for name in oc.HOT]
    first = codegen.Bundle(funs, oc.key)
    assert first.load() is None                      # nothing compiled yet
    first.build()
    assert first.target.is_file() and first.target.parent == cache_dir
    # another process (empty in-process cache) finds it without generating or compiling code
    codegen._LOADED.clear()

    def refuse(*args):
        raise AssertionError("generated or compiled again")

    monkeypatch.setattr(codegen, "_compile", refuse)
    monkeypatch.setattr(codegen, "_sources", refuse)
    again = codegen.Bundle(funs, oc.key)
    found = again.load()
    assert found is not None and codegen.status(oc.key, "residual").startswith("compiled, cached")
    monkeypatch.undo()
    monkeypatch.setenv("OCP_TOOLBOX_CACHE", str(cache_dir))
    # a damaged file is not used: it is compiled again
    other = OptimalityConditions(_arm(7))
    bundle = codegen.Bundle([other.residual], other.key)
    bundle.target.write_bytes(b"not a library")
    assert bundle.load() is None
    out = bundle.build()
    assert out["residual"] is not other.residual
    assert codegen.status(other.key, "residual").startswith("compiled (")
    assert bundle.target.stat().st_size > 1000
    assert not list(cache_dir.glob("*.part"))          # no partial file left behind


@needs_cc
def test_a_library_that_computes_other_values_is_not_used(cache_dir):
    """A file under the right name that holds another model's code (a key that missed a change
    of the equations) is refused by the value check and compiled again."""
    right, wrong = OptimalityConditions(_arm(4)), OptimalityConditions(_arm(5))
    names = ("residual", "cost_integrand")
    funs = [getattr(right, name) for name in names]
    codegen.Bundle([getattr(wrong, name) for name in names], right.key).build()   # misfiled
    codegen._LOADED.clear()
    bundle = codegen.Bundle(funs, right.key)
    assert bundle.target.is_file()
    assert bundle.load() is None
    out = bundle.build()
    assert codegen.status(right.key, "residual").startswith("compiled (")
    z = np.random.default_rng(1).normal(size=12)
    assert np.array_equal(np.array(out["residual"](z)), np.array(right.residual(z)))


@pytest.mark.skipif(shutil.which("false") is None, reason="no 'false' program")
def test_a_failing_compiler_leaves_the_interpreter(cache_dir, monkeypatch):
    """Compilation fails: the interpreted functions, the reason in the status, nothing left in
    the cache directory."""
    monkeypatch.setenv("CC", shutil.which("false"))
    oc = OptimalityConditions(_arm(8))
    out = codegen.Bundle([oc.residual], oc.key).build()
    assert out["residual"] is oc.residual
    assert codegen.status(oc.key, "residual").startswith("interpreted (compilation failed: ")
    assert not list(cache_dir.iterdir())


def test_instruction_limit_and_off_switch(cache_dir, monkeypatch):
    oc = OptimalityConditions(_arm(6))
    monkeypatch.setenv("OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS", "10")
    out = codegen.Bundle([oc.residual], oc.key).build()
    assert out["residual"] is oc.residual
    assert "> OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS = 10" in codegen.status(oc.key, "residual")
    monkeypatch.setenv("OCP_TOOLBOX_JIT", "off")
    assert codegen.Bundle([oc.residual], oc.key).build()["residual"] is oc.residual
    assert codegen.status(oc.key, "residual") == "interpreted (OCP_TOOLBOX_JIT=0)"


@pytest.mark.parametrize("var, value, expected", [
    ("OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS", "lots", "expected an integer, got 'lots'"),
    ("OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS", "1e5", "expected an integer, got '1e5'"),
    ("OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS", "-1", "expected a number >= 0"),
    ("OCP_TOOLBOX_JIT", "maybe", "expected one of 1, true, yes, on, 0, false, no, off"),
])
def test_bad_environment_variable(var, value, expected, cache_dir, monkeypatch, capsys):
    """Read when compiled code is first asked for; an InputError names the variable."""
    monkeypatch.setenv(var, value)
    with pytest.raises(ConfigError, match=var) as info:
        codegen.settings()
    assert expected in str(info.value) and isinstance(info.value, InputError)
    # from the command line: one line, exit 2, for a model this process has not built yet
    code = main(["solve", str(PROBLEMS / "two_link.toml"), "--set",
                 "robot.theta=[2.5, 0.084, 0.102, 38.465, 1.825]"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert var in err and expected in err, err


def test_equations_are_cached_by_content():
    """Equal models share one instance; "auto" shares the instance of the form it means."""
    a, b = TwoLink(theta=(3.0, 0.1, 0.2, 9.0, 2.0)), TwoLink(theta=(3.0, 0.1, 0.2, 9.0, 2.0))
    assert a is not b
    assert optimality_conditions(a) is optimality_conditions(b)
    assert optimality_conditions(a) is optimality_conditions(a, resolve_form(a))
    assert optimality_conditions(a, "euler_lagrange") is not optimality_conditions(a)
    assert isinstance(cache.caches()["optimality_conditions"], cache.Cache)


def test_two_threads_evaluate_one_model():
    """map_eval and mapped from several threads at once: the serial numbers, bit for bit."""
    oc = optimality_conditions(TwoLink(theta=(2.9, 0.2, 0.3, 20.0, 2.0)))
    rng = np.random.default_rng(2)
    jobs = [rng.normal(size=(12, size)) for size in (7, 7, 11, 11, 13, 13, 7, 11)]
    serial = [oc.map_eval("residual", z) for z in jobs]
    out = [None] * len(jobs)
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        def work(k):
            for _ in range(20):
                out[k] = (oc.map_eval("residual", jobs[k]),
                          np.asarray(oc.mapped("residual", jobs[k].shape[1])(jobs[k])))
        threads = [threading.Thread(target=work, args=(k,)) for k in range(len(jobs))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(old)
    for ref, (fast, slow) in zip(serial, out):
        assert np.array_equal(fast, ref) and np.array_equal(slow, ref)


def test_urdf_equations_are_smaller_than_the_tensor_form():
    """The 6-joint UR5's point Jacobian with the RNEA-based Euler-Lagrange form: what the
    compile-time budget and the interpreted speed rest on (measured 36 069 instructions, the
    covariant form 425 011: ``python studies/dof_scaling.py --cases ur5``)."""
    pytest.importorskip("pinocchio")
    p = ot.load_problem(PROBLEMS / "ur5.toml")
    oc = optimality_conditions(p.model)
    assert oc.form == "euler_lagrange" and oc.recursive
    assert oc.residual_jacobian.n_instructions() < 40_000
    assert oc.residual.n_instructions() < 5_000


@needs_cc
def test_a_blocked_map_computes_the_map_to_the_bit(cache_dir):
    """A map of any size built from a compiled block of points (codegen.blocked_map) has the
    map's inputs, outputs and sparsity, and its values to the last bit: fewer points than a
    block, one block, whole blocks, and blocks plus a remainder; a dense output (the residual)
    and a sparse one (the Jacobian's nonzeros)."""
    oc = OptimalityConditions(_arm(8))
    B = oc.BLOCK
    out = codegen.Bundle([oc.residual_jacobian], oc.key + "-blocked-test", block=B).build()
    point, block = out["residual_jacobian"], out[codegen.block_name("residual_jacobian", B)]
    assert block is not oc.residual_jacobian and point is not oc.residual_jacobian
    rng = np.random.default_rng(2)
    for size in (B - 3, B, 3 * B, 3 * B + 5):
        reference = oc.residual_jacobian.map(size)
        blocked = codegen.blocked_map(point, block, B, size)
        assert blocked.n_in() == reference.n_in() and blocked.n_out() == reference.n_out()
        for i in range(reference.n_out()):
            assert blocked.sparsity_out(i) == reference.sparsity_out(i)
        z = rng.normal(size=(12, size))
        for a, b in zip(blocked(z), reference(z)):
            assert np.array_equal(np.array(a.nonzeros()), np.array(b.nonzeros()))


@needs_cc
def test_equations_map_compiled_point_functions_in_blocks(cache_dir):
    """Once a model's hot functions are compiled, OptimalityConditions.mapped evaluates them in
    blocks (an MX function around the compiled block map) with the interpreter's values."""
    oc = OptimalityConditions(_arm(9))
    size = 2 * oc.BLOCK + 1
    z = np.random.default_rng(3).normal(size=(12, size))
    interpreted = np.array(oc.residual.map(size)(z))
    assert oc.mapped("residual", size).class_name() == "Map"       # interpreted, unblocked
    oc.compiled("residual")
    assert oc.mapped("residual", size).class_name() == "MXFunction"
    assert np.array_equal(np.array(oc.mapped("residual", size)(z)), interpreted)
