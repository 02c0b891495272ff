"""CasADi solvers whose functions are compiled to machine code with the system C compiler.

A solver built by ``nlpsol`` from an expanded (SX) problem evaluates its functions (the
constraints, their Jacobian, the Hessian of the Lagrangian) in CasADi's virtual machine. Of a
warm re-plan's 50 ms (:mod:`~sphere_rotors.planning.optimal.replan`, 24 stages), 20-30 ms were
those evaluations, 1.1 ms a Hessian; compiled with ``-O1`` one takes 0.2-0.4 ms (more under
load: its 5 MB of machine code stream through a cache shared with other processes).
:func:`compiled_nlpsol` builds the solver as usual, writes the C code of its functions
(CasADi's code generator, the set ``generate_dependencies`` writes), compiles it into a shared
library and builds the same solver on that library (``nlpsol(name, plugin, library)``).

The library is cached in a folder under the user's cache (``$XDG_CACHE_HOME`` or ``~/.cache``,
``sphere_rotors/casadi``), named by a hash of the C code, the compiler and its flags, so a
compilation is paid once per machine and solver plugin (a 24-stage re-plan's 8-10 MB of C:
25-45 s of compiler CPU in a child process, 40-150 s of wall time on a loaded 2-core machine)
and a later process only loads it. One process compiles (a file lock), into a temporary name
renamed when done, so concurrent processes never load half a file.

Where anything is missing or goes wrong (no compiler on ``PATH``, ``SPHERE_ROTORS_COMPILE=0``, a
failed compilation, a library that does not load or evaluates differently from the uncompiled
functions at a test point), the uncompiled solver is returned, silently: the same solution to
rounding, only slower.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .interrupts import solve_interruptibly

#: The compiler's optimisation: with ``-O1`` a 24-stage re-plan's Hessian takes 0.21 ms and
#: compiles in 41-94 s; ``-O0`` 0.34 ms, 21 s; ``-Os`` 195 s (one FATROP library, load 4-10).
FLAGS: tuple[str, ...] = ("-O1",)
#: ``SPHERE_ROTORS_COMPILE=0`` keeps every solver uncompiled.
SWITCH = "SPHERE_ROTORS_COMPILE"
#: Relative agreement required between compiled and uncompiled functions at the test point.
AGREE = 1e-9


@dataclass(frozen=True)
class Build:
    """How a compiled solver's library was obtained (:data:`BUILDS`).

    Attributes
    ----------
    library : str
        Path of the shared library.
    seconds : float
        Wall time of code generation and compilation (0 when loaded from the cache).
    cached : bool
        Whether the library was already in the cache.
    """

    library: str
    seconds: float
    cached: bool


#: The builds of this process, by solver name.
BUILDS: dict[str, Build] = {}


def compiler() -> list[str] | None:
    """The C compiler's command (``$CC``, else ``gcc``, else ``cc``), or None where there is none
    or ``SPHERE_ROTORS_COMPILE=0``."""
    if os.environ.get(SWITCH, "1").strip() == "0":
        return None
    for cmd in (shlex.split(os.environ.get("CC", "")), ["gcc"], ["cc"]):
        if cmd and (path := shutil.which(cmd[0])):
            return [path, *cmd[1:]]
    return None


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/sphere_rotors/casadi`` (default ``~/.cache``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "sphere_rotors" / "casadi"


def compiled_nlpsol(name: str, plugin: str, nlp: dict, opts: dict[str, Any],
                    flags: tuple[str, ...] = FLAGS) -> Any:  # fmt: skip
    """``casadi.nlpsol(name, plugin, nlp, opts)`` with its functions compiled (see the module
    text), or uncompiled where that cannot be done. ``opts`` are the uncompiled solver's
    (``expand`` is dropped for the compiled one: its functions are the expanded ones)."""
    import casadi as ca

    plain = solve_interruptibly(ca.nlpsol, name, plugin, nlp, opts)
    cc = compiler()
    if cc is None:
        return plain
    try:
        build = _library(plain, cc, flags)
    except (OSError, RuntimeError, subprocess.SubprocessError):
        return plain
    try:
        lib_opts = {k: v for k, v in opts.items() if k != "expand"}
        fast = solve_interruptibly(ca.nlpsol, name, plugin, build.library, lib_opts)
        if not _agree(plain, fast):
            raise RuntimeError("the compiled functions differ")
    except (OSError, RuntimeError):  # a damaged library: compiled again by the next process
        with contextlib.suppress(OSError):
            os.unlink(build.library)
        return plain
    BUILDS.setdefault(name, build)  # the first: a compilation, if there was one
    return fast


def _library(solver: Any, cc: list[str], flags: tuple[str, ...]) -> Build:
    """The shared library of ``solver``'s functions, from the cache or compiled into it."""
    import casadi as ca

    began = time.monotonic()
    gen = solve_interruptibly(ca.CodeGenerator, "sphere_rotors_nlp")
    gen.add(solver.oracle())
    for f in solver.get_function():
        gen.add(solver.get_function(f))
    code = gen.dump()
    key = hashlib.sha256("\0".join([code, *cc, *flags, ca.__version__]).encode()).hexdigest()
    folder = cache_dir()
    lib = folder / f"{key[:32]}.so"
    if lib.is_file():
        return Build(str(lib), 0.0, True)
    folder.mkdir(parents=True, exist_ok=True)
    with _locked(folder / f"{key[:32]}.lock"):  # one process compiles, the others wait for it
        if lib.is_file():
            return Build(str(lib), time.monotonic() - began, True)
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            src, out = Path(tmp) / "nlp.c", Path(tmp) / "nlp.so"
            src.write_text(code)
            subprocess.run([*cc, "-shared", "-fPIC", *flags, str(src), "-o", str(out)],
                           check=True, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)  # fmt: skip
            os.replace(out, lib)
    return Build(str(lib), time.monotonic() - began, False)


@contextlib.contextmanager
def _locked(path: Path):
    """An exclusive lock on ``path`` (none where ``fcntl`` is not: Windows)."""
    try:
        import fcntl
    except ImportError:
        yield
        return
    with path.open("w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _agree(plain: Any, fast: Any) -> bool:
    """Whether both solvers have the same functions and these agree at a fixed point."""
    import numpy as np

    names = plain.get_function()
    if sorted(fast.get_function()) != sorted(names):
        return False
    for f in names:
        a, b = plain.get_function(f), fast.get_function(f)
        if a.n_in() != b.n_in() or a.n_out() != b.n_out():
            return False
        args = [np.cos(1.0 + np.arange(a.numel_in(i))).reshape(a.size_in(i), order="F")
                for i in range(a.n_in())]  # fmt: skip
        for ya, yb in zip(a.call(args), b.call(args), strict=True):
            ya, yb = np.asarray(ya.full()), np.asarray(yb.full())
            if ya.shape != yb.shape or not np.allclose(ya, yb, rtol=AGREE, atol=AGREE):
                return False
    return True
