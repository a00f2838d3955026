"""Compiled CasADi functions for the hot paths, cached on disk.

A :class:`Bundle` is a list of CasADi functions compiled together into one shared library:
each function is generated into its own C file, the files are compiled in parallel (one
compiler process per core, largest first) and linked, and the library is loaded back with
``casadi.external``. Libraries are cached under ``$OCP_TOOLBOX_CACHE`` (default
``~/.cache/ocp-toolbox``) and in the process.

Cache key
    The caller may name what is compiled by a content digest (``key``): for the point functions
    of :mod:`ocp_toolbox.equations`, the model's key, the form of (10b) and a digest of the
    source files that build the expressions. Looking such a bundle up costs a file test and a
    ``dlopen``, without generating its C source (half a second for the 6-joint UR5). Without a
    key, the digest of the generated source is used. The file name adds the CasADi version,
    the compiler and its flags. A library loaded from disk is checked against the functions it
    stands for (inputs, outputs, sparsity, and the values at one pseudo-random point to a
    relative 1e-9), so a stale or damaged file is compiled again, never used. Libraries are
    written to a temporary file and renamed into place, so concurrent workers are safe.

When compilation is off (``OCP_TOOLBOX_JIT=0``), no compiler is found, compilation fails, or
the bundle is larger than ``OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS`` (default 100 000) CasADi
instructions, the original (interpreted) functions are used; results are identical, only
slower. :func:`status` says what happened to each function of a bundle.

Blocks: a :class:`Bundle` given ``block = B`` also compiles, in the same C file as each function
f, the function ``f_xB`` = f mapped over B points, whose loop over the points runs in C; a map
of it over many points calls the library once per B points instead of once per point.
CasADi's serial map of a compiled point function adds a call's overhead per point, most of a
small function's time (``python studies/blocked_maps.py`` measures both ways); :func:`blocked_map`
builds the map of any size from the block (the remainder, fewer than B points, from the point
function), with the same values to the bit.

Compiler flags: ``-O1``. For the 6-joint UR5's point Jacobian (36 069 instructions) gcc 12
took 2 s at ``-O0`` and 15-22 s at ``-O1`` or ``-O2``; the ``-O1`` code evaluated 2-3 times
faster than the ``-O0`` code and as fast as the ``-O2`` code, as on the 3-joint arm
(``python studies/dof_scaling.py --flags`` measures it). gcc's time goes to register
allocation and grows a little faster than a function's size (about 0.4 ms per instruction at
10⁵), so the default limit keeps a build near a minute; the UR5's whole bundle (45 529
instructions) builds in 16-19 s, the 3-joint arm's in 3 s (``--speed``).

Environment
    ``OCP_TOOLBOX_JIT`` (``1``/``0``, ``true``/``false``, ``yes``/``no``, ``on``/``off``),
    ``OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS`` (an integer >= 0), ``OCP_TOOLBOX_CACHE`` (a directory),
    ``CC`` (the compiler). A value that cannot be read is an InputError naming the variable.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from .cache import cache, digest
from .errors import ConfigError
from .validate import env_number

__all__ = ["Bundle", "block_function", "block_name", "blocked_map", "compiled", "compiled_bundle",
           "instructions", "status", "cache_dir", "compiler", "jit_enabled",
           "settings", "FLAGS"]

#: no fused multiply-add contraction (gcc's default where the target has FMA, e.g. aarch64):
#: the compiled code rounds operation by operation, as the interpreter's instructions do
FLAGS = ("-O1", "-ffp-contract=off", "-fPIC")
DEFAULT_MAX_INSTRUCTIONS = 100_000
_ON, _OFF = ("1", "true", "yes", "on"), ("0", "false", "no", "off")   # as validate.env_flag

#: loaded libraries, by the library's key: {name: external Function}
_LOADED = cache("codegen.loaded", maxsize=None)
#: what happened to each function, by (bundle key, function name)
_STATUS = cache("codegen.status", maxsize=None)
_PENDING = "interpreted (compilation pending)"


def cache_dir() -> Path:
    root = os.environ.get("OCP_TOOLBOX_CACHE")
    if root:
        return Path(root)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ocp-toolbox"


def compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def jit_enabled() -> bool:
    """``OCP_TOOLBOX_JIT`` (default on); a value that is not one of the words is refused."""
    text = os.environ.get("OCP_TOOLBOX_JIT", "1").strip().lower()
    if text in _ON or text == "":
        return True
    if text in _OFF:
        return False
    raise ConfigError(f"expected one of {', '.join(_ON + _OFF)}, got "
                      f"{os.environ['OCP_TOOLBOX_JIT']!r}", "environment", "OCP_TOOLBOX_JIT")


@dataclass(frozen=True)
class Settings:
    """The environment's compilation settings, read (and checked) once per bundle."""
    enabled: bool
    max_instructions: int
    cc: str | None
    directory: Path


def settings() -> Settings:
    """The current settings; raises an InputError naming a variable that cannot be read."""
    return Settings(jit_enabled(),
                    env_number("OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS", DEFAULT_MAX_INSTRUCTIONS, int,
                               minimum=0),
                    compiler(), cache_dir())


class Bundle:
    """Functions compiled together into one shared library (see the module docstring).

    Parameters
    ----------
    funs : list of casadi.Function
        With distinct names.
    key : str, optional
        A content digest of what the functions compute; default: the digest of their C source.
    block : int, optional
        Also compile each function mapped over ``block`` points, as ``<name>_x<block>`` (see
        the module docstring).

    The environment is read here, in the caller's thread: a bad value raises at once."""

    def __init__(self, funs: list[ca.Function], key: str | None = None,
                 block: int | None = None):
        self.points = list(funs)
        self.blocks = [block_function(f, block) for f in funs] if block else []
        self.funs = self.points + self.blocks
        self.names = [f.name() for f in self.funs]
        self.settings = settings()
        self.size = instructions(self.funs)
        self.key = key or digest("source", _sources(self.funs))
        self.interpreted = {f.name(): f for f in self.funs}

    @property
    def lib_key(self) -> str:
        return digest(self.key, self.names, ca.__version__, self.settings.cc, FLAGS)

    def sources(self) -> list[list[ca.Function]]:
        """The functions of each C file: a function with its block version, if any."""
        if not self.blocks:
            return [[f] for f in self.points]
        return [[f, b] for f, b in zip(self.points, self.blocks)]

    @property
    def target(self) -> Path:
        return self.settings.directory / f"{'+'.join(self.names)[:80]}_{self.lib_key}.so"

    def _record(self, how: str) -> None:
        for name in self.names:
            _STATUS.put((self.key, name), how)

    def _fallback(self, reason: str) -> dict:
        self._record(f"interpreted ({reason})")
        return self.interpreted

    def _refusal(self) -> str | None:
        s = self.settings
        if not s.enabled:
            return "OCP_TOOLBOX_JIT=0"
        if self.size > s.max_instructions:
            return (f"{self.size} instructions > OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS = "
                    f"{s.max_instructions}")
        if s.cc is None:
            return "no C compiler found"
        return None

    def load(self) -> dict | None:
        """The functions without compiling: from this process, from disk (checked), or the
        interpreted ones when compilation is not possible; None when it must be compiled."""
        reason = self._refusal()
        if reason:
            return self._fallback(reason)
        loaded = _LOADED.peek(self.lib_key)
        if loaded is not None:
            self._record(f"compiled, cached ({self.target.name})")
            return loaded
        if not self.target.exists():
            return None
        try:
            result = self._open()
        except (OSError, RuntimeError):
            return None       # unreadable or stale: compile it again
        self._record(f"compiled, cached ({self.target.name})")
        return result

    def build(self) -> dict:
        """Compile (unless :meth:`load` finds it) and load; the interpreted functions if that
        is impossible."""
        found = self.load()
        if found is not None:
            return found
        work = None
        try:
            work = _compile(self.sources(), self.target, self.settings.cc)
            # loaded under the build's own name: a library this process opened from the
            # target's name before (a stale one) cannot be handed back by the dynamic loader
            result = self._open(work / "lib.so")
        except (OSError, subprocess.SubprocessError, RuntimeError) as exc:
            return self._fallback(f"compilation failed: {str(exc).splitlines()[0][:200]}")
        finally:
            if work is not None:
                shutil.rmtree(work, ignore_errors=True)
        self._record(f"compiled ({self.target.name})")
        return result

    def _open(self, path: Path | None = None) -> dict:
        path = self.target if path is None else path
        result = {name: ca.external(name, str(path)) for name in self.names}
        for fun in self.funs:
            _check(fun, result[fun.name()])
        _LOADED.put(self.lib_key, result)
        return result


def instructions(funs) -> int:
    """The CasADi instructions that compiling ``funs`` generates: each function's own and, once
    each, those of the SX and MX functions that an MX function calls (its own count leaves its
    callees out: direct shooting's composed stage functions, which call the right side's
    derivatives)."""
    seen: dict[str, int] = {}

    def visit(f: ca.Function, top: bool = False) -> None:
        if f.name() in seen or not (top or f.is_a("SXFunction") or f.is_a("MXFunction")):
            return
        seen[f.name()] = f.n_instructions()
        if f.is_a("MXFunction"):
            for k in range(f.n_instructions()):
                if f.instruction_id(k) == ca.OP_CALL:
                    visit(f.instruction_MX(k).which_function())
    for fun in funs:
        visit(fun, top=True)
    return sum(seen.values())


def block_name(name: str, block: int) -> str:
    """The name of function ``name``'s block version in a bundle."""
    return f"{name}_x{block}"


def block_function(fun: ca.Function, block: int) -> ca.Function:
    """``fun`` mapped over ``block`` points, as a function of its own (:func:`block_name`;
    code generation emits the loop over the points)."""
    ins = [ca.MX.sym(fun.name_in(i), fun.size1_in(i), fun.size2_in(i) * block)
           for i in range(fun.n_in())]
    return ca.Function(block_name(fun.name(), block), ins, fun.map(block).call(ins),
                       [fun.name_in(i) for i in range(fun.n_in())],
                       [fun.name_out(i) for i in range(fun.n_out())])


def blocked_map(point: ca.Function, block_fun: ca.Function | None, block: int,
                size: int) -> ca.Function:
    """``point`` mapped over ``size`` points, the first ⌊size/block⌋·block of them by
    ``block_fun`` (``point`` mapped over ``block`` points, compiled); the same inputs, outputs
    and values as ``point.map(size)``. Without a block function, or fewer than ``block``
    points: ``point.map(size)`` itself."""
    nb, rem = divmod(size, block)
    if block_fun is None or nb == 0:
        return point.map(size)
    if rem == 0:
        return block_fun.map(nb)
    ins = [ca.MX.sym(point.name_in(i), point.size1_in(i), point.size2_in(i) * size)
           for i in range(point.n_in())]
    heads, tails = zip(*[ca.horzsplit(a, [0, point.size2_in(i) * nb * block,
                                          point.size2_in(i) * size])
                         for i, a in enumerate(ins)])
    outs = [ca.horzcat(a, b) for a, b in zip(block_fun.map(nb).call(list(heads)),
                                             point.map(rem).call(list(tails)))]
    return ca.Function(f"map{size}_{point.name()}", ins, outs,
                       [point.name_in(i) for i in range(point.n_in())],
                       [point.name_out(i) for i in range(point.n_out())])


def _sources(funs) -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator("bundle.c", {"with_header": False})
        for f in funs:
            gen.add(f)
        gen.generate(tmp + os.sep)
        return Path(tmp, "bundle.c").read_bytes()


def _check(fun: ca.Function, ext: ca.Function) -> None:
    """Raise RuntimeError unless ``ext`` has ``fun``'s signature and values (one point)."""
    same = (fun.n_in() == ext.n_in() and fun.n_out() == ext.n_out()
            and all(fun.sparsity_in(i) == ext.sparsity_in(i) for i in range(fun.n_in()))
            and all(fun.sparsity_out(i) == ext.sparsity_out(i) for i in range(fun.n_out())))
    if not same:
        raise RuntimeError(f"{fun.name()}: the cached library has another signature")
    rng = np.random.default_rng(20240611)
    args = [ca.DM(fun.sparsity_in(i), rng.uniform(-1, 1, fun.nnz_in(i)))
            for i in range(fun.n_in())]
    for a, b in zip(fun.call(args), ext.call(args)):
        a, b = np.asarray(a.nonzeros()), np.asarray(b.nonzeros())
        scale = max(1.0, np.nanmax(np.abs(a), initial=0.0))
        if not np.allclose(a, b, rtol=1e-9, atol=1e-9 * scale, equal_nan=True):
            raise RuntimeError(f"{fun.name()}: the cached library computes other values")


#: the compilation job, a process of its own: it outlives the process that started it (a CLI
#: run ends long before a large bundle is compiled), installs the library atomically, and
#: leaves the build directory to that process while it lives (argv: a JSON spec)
_JOB = """
import json, os, shutil, subprocess, sys
from concurrent.futures import ThreadPoolExecutor
spec = json.loads(sys.argv[1])
work, cc, flags = spec["work"], spec["cc"], spec["flags"]

def run(src):
    obj = src[:-2] + ".o"
    subprocess.run([cc, *flags, "-c", src, "-o", obj], check=True, capture_output=True,
                   timeout=1800)
    return obj

try:
    with ThreadPoolExecutor(spec["jobs"]) as pool:
        objs = list(pool.map(run, spec["sources"]))
    lib = os.path.join(work, "lib.so")
    subprocess.run([cc, "-shared", *objs, "-o", lib, "-lm"], check=True, capture_output=True,
                   timeout=600)
    part = os.path.join(work, "target.part")
    try:
        os.link(lib, part)
    except OSError:              # a file system without hard links
        shutil.copyfile(lib, part)
    os.replace(part, spec["target"])
except subprocess.CalledProcessError as exc:
    sys.stderr.write((exc.stderr or b"").decode(errors="replace").strip()[-4000:] or str(exc))
    sys.exit(1)
except subprocess.TimeoutExpired as exc:
    sys.stderr.write(f"error: {exc}")
    sys.exit(1)
finally:
    if os.getppid() != spec["parent"]:
        shutil.rmtree(work, ignore_errors=True)
"""
_STALE_BUILD_S = 3600.0


def _compile(groups, target: Path, cc: str) -> Path:
    """One C file per group of functions (a function and its block version, which share the
    function's code), compiled in parallel (largest first) and linked by a separate process
    into ``target``; returns the build directory, which holds the library as ``lib.so`` (the
    caller removes it). Raises OSError or RuntimeError on failure."""
    target.parent.mkdir(parents=True, exist_ok=True)
    now = time.time()
    for old in target.parent.glob(".build-*"):      # left by a process that ended mid-build
        try:
            if now - old.stat().st_mtime > _STALE_BUILD_S:
                shutil.rmtree(old, ignore_errors=True)
        except OSError:                               # removed meanwhile by another process
            pass
    work = Path(tempfile.mkdtemp(prefix=".build-", dir=target.parent))
    try:
        _run_job(groups, work, target, cc)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    return work


def _run_job(groups, work: Path, target: Path, cc: str) -> None:
    sources = []
    for group in sorted(groups, key=lambda g: -g[0].n_instructions()):
        name = group[0].name()
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for f in group:
            gen.add(f)
        gen.generate(str(work) + os.sep)
        sources.append(str(work / f"{name}.c"))
    spec = {"work": str(work), "cc": cc, "flags": list(FLAGS), "sources": sources,
            "target": str(target), "jobs": max(1, min(len(sources), os.cpu_count() or 1)),
            "parent": os.getpid()}
    job = subprocess.Popen([sys.executable, "-c", _JOB, json.dumps(spec)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                           start_new_session=True)
    _, err = job.communicate()
    if job.returncode != 0:
        lines = err.decode(errors="replace").strip().splitlines()
        why = [ln for ln in lines if "error" in ln.lower()] or lines[-1:]
        raise RuntimeError(why[0] if why else f"the compiler job failed ({job.returncode})")


# -- the simple interface ------------------------------------------------------------------------
def compiled(fun: ca.Function) -> ca.Function:
    """``fun`` compiled to machine code (cached), or ``fun`` itself if that is not possible."""
    return compiled_bundle([fun])[fun.name()]


def compiled_bundle(funs: list[ca.Function], key: str | None = None) -> dict[str, ca.Function]:
    """Several functions compiled into one shared library, waiting for the compiler.

    Returns ``{name: function}``, each compiled, or the original functions if compilation is off,
    impossible, or the bundle exceeds the instruction limit."""
    return Bundle(funs, key).build()


def status(key: str, name: str) -> str:
    """How function ``name`` of the bundle ``key`` is provided: compiled, cached, interpreted
    (with the reason), or pending."""
    return _STATUS.peek((key, name), _PENDING)
