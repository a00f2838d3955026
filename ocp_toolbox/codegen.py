"""Compiled CasADi functions for the hot paths, cached on disk.

:func:`compiled` generates C code for a CasADi function, compiles it once with the system C
compiler and loads it back with ``casadi.external``. The shared library is cached under
``$OCP_TOOLBOX_CACHE`` (default ``~/.cache/ocp-toolbox``), keyed by a hash of the generated source
and the CasADi version, so a later process reuses it without compiling. Compilation is written
to a temporary file and renamed into place, so concurrent workers are safe.

When no compiler is found, compilation fails, or ``OCP_TOOLBOX_JIT=0`` is set, the original
(interpreted) function is returned; results are identical, only slower. ``last_status()`` says
what happened.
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
    return os.environ.get("OCP_TOOLBOX_JIT", "1").strip().lower() not in ("0", "false", "off", "no")


def compiled(fun: ca.Function) -> ca.Function:
    """``fun`` compiled to machine code (cached), or ``fun`` itself if that is not possible."""
    name = fun.name()
    if not jit_enabled():
        _STATUS[name] = "interpreted (OCP_TOOLBOX_JIT=0)"
        return fun
    cc = compiler()
    if cc is None:
        _STATUS[name] = "interpreted (no C compiler found)"
        return fun
    try:
        with tempfile.TemporaryDirectory() as tmp:
            cname = f"{name}.c"
            gen = ca.CodeGenerator(cname, {"with_header": False})
            gen.add(fun)
            gen.generate(tmp + os.sep)
            source = Path(tmp, cname).read_bytes()
        digest = hashlib.sha256(source + ca.__version__.encode()).hexdigest()[:20]
        if digest in _LOADED:
            return _LOADED[digest]
        target = cache_dir() / f"{name}_{digest}.so"
        if not target.exists():
            target.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory() as tmp:
                src = Path(tmp, f"{name}.c")
                src.write_bytes(source)
                out = Path(tmp, "lib.so")
                subprocess.run([cc, "-O2", "-fPIC", "-shared", str(src), "-o", str(out), "-lm"],
                               check=True, capture_output=True, timeout=300)
                fd, partial = tempfile.mkstemp(dir=target.parent, suffix=".so.part")
                os.close(fd)
                shutil.copyfile(out, partial)
                os.replace(partial, target)
            _STATUS[name] = f"compiled ({target.name})"
        else:
            _STATUS[name] = f"compiled, cached ({target.name})"
        ext = ca.external(name, str(target))
        _LOADED[digest] = ext
        return ext
    except (OSError, subprocess.SubprocessError, RuntimeError) as exc:
        _STATUS[name] = f"interpreted (compilation failed: {str(exc).splitlines()[0][:200]})"
        return fun


def last_status(name: str) -> str:
    """How the function called ``name`` was last provided: compiled, cached or interpreted."""
    return _STATUS.get(name, "interpreted")
