"""Compiled CasADi functions for the hot paths, cached on disk.

:func:`compiled` generates C code for a CasADi function, compiles it once with the system C
compiler and loads it back with ``casadi.external``. The shared library is cached under
``$OCP_TOOLBOX_CACHE`` (default ``~/.cache/ocp-toolbox``), keyed by a hash of the generated source
and the CasADi version, so a later process reuses it without compiling. Compilation is written
to a temporary file and renamed into place, so concurrent workers are safe.

When no compiler is found, compilation fails, ``OCP_TOOLBOX_JIT=0`` is set, or the function is
larger than ``OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS`` (default 50 000) CasADi instructions, the
original (interpreted) function is returned; results are identical, only slower.
``last_status()`` says what happened. The size limit exists because gcc's time grows steeply
with the generated source: the 2-link bundle (a few thousand instructions) compiles in well under
a second, while the 6-joint UR5's (over 10⁵ instructions) would take minutes, longer than the
interpreter needs for a whole solve; ``ocp-toolbox bench`` reports the compile time it measures.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

_STATUS: dict[str, str] = {}
_LOADED: dict[str, ca.Function] = {}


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
    from .validate import env_flag
    return env_flag("OCP_TOOLBOX_JIT", True)


def compiled(fun: ca.Function) -> ca.Function:
    """``fun`` compiled to machine code (cached), or ``fun`` itself if that is not possible."""
    return compiled_bundle([fun])[fun.name()]


def compiled_bundle(funs: list[ca.Function]) -> dict[str, ca.Function]:
    """Several functions compiled into one shared library (one compiler run).

    Returns ``{name: function}``, each compiled, or the original functions if compilation is off,
    impossible, or the bundle exceeds the instruction limit."""
    names = [f.name() for f in funs]
    interpreted = {f.name(): f for f in funs}

    def fallback(reason: str):
        for name in names:
            _STATUS[name] = f"interpreted ({reason})"
        return interpreted

    if not jit_enabled():
        return fallback("OCP_TOOLBOX_JIT=0")
    from .validate import env_number
    limit = env_number("OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS", 50000, int, minimum=0)
    size = sum(f.n_instructions() for f in funs)
    if size > limit:
        return fallback(f"{size} instructions > OCP_TOOLBOX_JIT_MAX_INSTRUCTIONS = {limit}")
    cc = compiler()
    if cc is None:
        return fallback("no C compiler found")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            gen = ca.CodeGenerator("bundle.c", {"with_header": False})
            for f in funs:
                gen.add(f)
            gen.generate(tmp + os.sep)
            source = Path(tmp, "bundle.c").read_bytes()
        digest = hashlib.sha256(source + ca.__version__.encode()).hexdigest()[:20]
        if digest in _LOADED:
            return _LOADED[digest]
        target = cache_dir() / f"{'+'.join(names)[:80]}_{digest}.so"
        how = "compiled, cached"
        if not target.exists():
            how = "compiled"
            target.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory() as tmp:
                src = Path(tmp, "bundle.c")
                src.write_bytes(source)
                out = Path(tmp, "lib.so")
                subprocess.run([cc, "-O2", "-fPIC", "-shared", str(src), "-o", str(out), "-lm"],
                               check=True, capture_output=True, timeout=600)
                fd, partial = tempfile.mkstemp(dir=target.parent, suffix=".so.part")
                os.close(fd)
                shutil.copyfile(out, partial)
                os.replace(partial, target)
        result = {name: ca.external(name, str(target)) for name in names}
        for name in names:
            _STATUS[name] = f"{how} ({target.name})"
        _LOADED[digest] = result
        return result
    except (OSError, subprocess.SubprocessError, RuntimeError) as exc:
        return fallback(f"compilation failed: {str(exc).splitlines()[0][:200]}")


def last_status(name: str) -> str:
    """How the function called ``name`` was last provided: compiled, cached or interpreted."""
    return _STATUS.get(name, "interpreted (compilation pending)")
