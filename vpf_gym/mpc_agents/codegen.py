"""C code generation, on-disk caching and a low-overhead caller for CasADi Functions.

:func:`build_library` turns a list of CasADi Functions into one shared library compiled
with the system C compiler (``$CC``, else the first of ``gcc``, ``cc``, ``clang``). The
library is cached under ``$VPF_GYM_CACHE`` (default ``~/.cache/vpf_gym``), in ``nmpc/``,
keyed by a SHA-256 of the generated source, the compiler command and the CasADi version,
so a changed problem never reuses a stale binary. Two processes building the same
library at once is safe: each compiles into its own temporary file in the cache
directory and moves it into place with an atomic :func:`os.replace`; both produce
identical bytes.

:class:`CompiledFunction` calls one generated function through :mod:`ctypes` on
preallocated NumPy buffers (no per-call conversion), and :class:`InterpretedFunction`
offers the same interface over the uncompiled CasADi Function, so callers can switch
between the two.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import weakref
from collections.abc import Callable, Sequence
from pathlib import Path

import casadi as ca
import numpy as np

LOG = logging.getLogger(__name__)

CACHE_ENV = "VPF_GYM_CACHE"
# Several controllers in one process may share a library: allow many memory slots.
CFLAGS: tuple[str, ...] = ("-O2", "-fPIC", "-shared", "-DCASADI_MAX_NUM_THREADS=256")

_DoublePtr = ctypes.POINTER(ctypes.c_double)


def cache_dir() -> Path:
    """Directory of the compiled-solver cache (``$VPF_GYM_CACHE/nmpc`` if set)."""
    root = os.environ.get(CACHE_ENV)
    base = Path(root).expanduser() if root else Path.home() / ".cache" / "vpf_gym"
    return base / "nmpc"


COMPILERS = ("gcc", "cc", "clang")  # looked up in this order when $CC is not set


def find_compiler() -> str | None:
    """Path of the C compiler, or ``None`` when there is none.

    ``$CC`` when it is set (and only it: a named compiler that is missing is not
    silently replaced), else the first of :data:`COMPILERS` on ``PATH``.
    """
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc)
    return next((path for name in COMPILERS if (path := shutil.which(name))), None)


def build_library(
    functions: Sequence[ca.Function],
    name: str,
    patch: Callable[[str], str] | None = None,
    compiler: str | None = None,
) -> Path | None:
    """Generate C for ``functions`` into one library ``name``, compile it, cache it.

    ``patch`` may edit the generated source before hashing and compiling. Returns the
    path of the shared library, or ``None`` when no compiler is available (logged at
    INFO only: the caller says how much that costs, e.g. ``NMPCController`` warns) or
    when compilation fails (a logged warning), so callers fall back to the uncompiled
    Functions.
    """
    cc = compiler or find_compiler()
    if cc is None:
        LOG.info("no C compiler found ($CC, gcc, cc, clang); using uncompiled CasADi functions")
        return None
    with tempfile.TemporaryDirectory(prefix="vpf_gym_gen_") as tmp:
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for fn in functions:
            gen.add(fn)
        gen.generate(tmp + os.sep)
        source = Path(tmp, f"{name}.c").read_text()
    if patch is not None:
        source = patch(source)
    key = hashlib.sha256(
        "\n".join([source, cc, " ".join(CFLAGS), ca.__version__]).encode()  # type: ignore[attr-defined]
    ).hexdigest()[:20]
    out_dir = cache_dir()
    target = out_dir / f"{name}_{key}.so"
    if target.exists():
        return target
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        fd, src_tmp = tempfile.mkstemp(prefix=f".{name}_", suffix=".c", dir=out_dir)
        with os.fdopen(fd, "w") as f:
            f.write(source)
        fd, so_tmp = tempfile.mkstemp(prefix=f".{name}_", suffix=".so", dir=out_dir)
        os.close(fd)
        try:
            proc = subprocess.run(
                [cc, *CFLAGS, src_tmp, "-o", so_tmp, "-lm"],
                capture_output=True,
                text=True,
                check=False,
            )
            if proc.returncode != 0:
                LOG.warning(
                    "compiling %s failed (%s); using uncompiled functions:\n%s",
                    name,
                    cc,
                    proc.stderr[-2000:],
                )
                os.unlink(so_tmp)
                return None
            os.replace(so_tmp, target)  # atomic: readers see the old file or the whole new one
        finally:
            os.unlink(src_tmp)
    except OSError as exc:
        LOG.warning(
            "cannot write the solver cache in %s (%s); using uncompiled functions", out_dir, exc
        )
        return None
    return target


class InterpretedFunction:
    """A CasADi Function called on preallocated NumPy buffers (uncompiled)."""

    def __init__(self, fn: ca.Function) -> None:
        self.fn = fn
        self.inputs = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.outputs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]

    def __call__(self) -> int:
        """Evaluate on ``self.inputs`` into ``self.outputs``; returns 0."""
        res = self.fn.call(self.inputs)
        for buf, val in zip(self.outputs, res, strict=True):
            buf[:] = val.nonzeros()
        return 0


class CompiledFunction:
    """One function of a generated shared library, called through :mod:`ctypes`.

    Inputs and outputs live in the NumPy arrays ``inputs`` and ``outputs`` (dense,
    float64), which the C code reads and writes in place.
    """

    def __init__(self, library: ctypes.CDLL, fn: ca.Function) -> None:
        name = fn.name()
        for i in range(fn.n_in()):
            if not fn.sparsity_in(i).is_dense():
                raise ValueError(f"{name}: input {i} must be dense for the ctypes caller")
        for i in range(fn.n_out()):
            if not fn.sparsity_out(i).is_dense():
                raise ValueError(f"{name}: output {i} must be dense for the ctypes caller")
        self.name = name
        self._lib = library  # keep the library alive as long as this caller
        work = getattr(library, f"{name}_work")
        sizes = [ctypes.c_longlong() for _ in range(4)]
        if work(*(ctypes.byref(s) for s in sizes)) != 0:
            raise RuntimeError(f"{name}_work failed")
        sz_arg, sz_res, sz_iw, sz_w = (s.value for s in sizes)
        self.inputs = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.outputs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self._iw = np.zeros(max(sz_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(sz_w, 1), dtype=np.float64)
        self._arg = (_DoublePtr * max(sz_arg, 1))()
        self._res = (_DoublePtr * max(sz_res, 1))()
        for i, buf in enumerate(self.inputs):
            self._arg[i] = buf.ctypes.data_as(_DoublePtr)
        for i, buf in enumerate(self.outputs):
            self._res[i] = buf.ctypes.data_as(_DoublePtr)
        getattr(library, f"{name}_incref")()
        checkout = getattr(library, f"{name}_checkout")
        self._mem = int(checkout())
        if self._mem < 0:
            raise RuntimeError(f"{name}_checkout: no free memory slot")
        weakref.finalize(self, getattr(library, f"{name}_release"), self._mem)
        self._fn = getattr(library, name)
        self._fn.restype = ctypes.c_int
        self._fn.argtypes = [
            ctypes.c_void_p,
            ctypes.c_void_p,
            ctypes.c_void_p,
            ctypes.c_void_p,
            ctypes.c_int,
        ]
        self._args = (
            ctypes.addressof(self._arg),
            ctypes.addressof(self._res),
            self._iw.ctypes.data,
            self._w.ctypes.data,
            self._mem,
        )

    def __call__(self) -> int:
        """Evaluate on ``self.inputs`` into ``self.outputs``; returns the C return code."""
        return int(self._fn(*self._args))


def load_library(path: Path) -> ctypes.CDLL:
    """Load a library built by :func:`build_library`."""
    return ctypes.CDLL(str(path))


def int_symbol(library: ctypes.CDLL, symbol: str) -> ctypes.c_longlong | None:
    """A ``long long`` global exported by the library, or ``None`` if absent."""
    try:
        return ctypes.c_longlong.in_dll(library, symbol)
    except ValueError:
        return None
