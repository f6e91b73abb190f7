"""The fused Gaussian-terms kernel for the CPU, compiled on first use (`gaussian_terms.c`).

Why native code: the per-step NLL, its gradient and the assignment distance are ~60 arithmetic operations
per step; as PyTorch elementwise kernels that is ~60 trips through memory, while one compiled loop reads
the predictions once and writes the per-step gradient once (docs/performance.md). The library is built
with the system C compiler into a cache folder keyed by the source, the flags, the compiler and the CPU
(``-march=native``), by a temporary name then a rename, so concurrent processes never load a partial
file. Without a compiler, or with ``UNITRAJ_AWTA_NATIVE=0``, `library` returns None and the caller uses
the PyTorch implementation (same values and gradients).

Environment: ``UNITRAJ_AWTA_NATIVE=0`` disables the kernel; ``UNITRAJ_AWTA_KERNEL_DIR`` sets the cache
folder (default ``$XDG_CACHE_HOME/unitraj_awta`` or ``~/.cache/unitraj_awta``); ``CC`` the compiler.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import threading
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import torch

SOURCE = Path(__file__).with_name("gaussian_terms.c")
FLAGS = ("-O3", "-ffast-math", "-march=native", "-fPIC")  # compile only: see _build
LIBS = ("-lmvec", "-lm")
_DEFINES = {
    torch.float32: ("f32", ("-DREAL=float", "-DEXP=expf", "-DLOG=logf", "-DSQRT=sqrtf", "-DFABS=fabsf",
                            "-DFMIN=fminf", "-DFMAX=fmaxf")),
    torch.float64: ("f64", ("-DREAL=double", "-DEXP=exp", "-DLOG=log", "-DSQRT=sqrt", "-DFABS=fabs",
                            "-DFMIN=fmin", "-DFMAX=fmax")),
}
#: Steps below which a call stays on one thread (splitting costs more than it saves).
PARALLEL_MIN_STEPS = 65536

_lock = threading.Lock()
_libs: dict[torch.dtype, ctypes.CDLL | None] = {}
_pool: ThreadPoolExecutor | None = None


def enabled() -> bool:
    return os.environ.get("UNITRAJ_AWTA_NATIVE", "1") != "0"


def cache_dir() -> Path:
    if os.environ.get("UNITRAJ_AWTA_KERNEL_DIR"):
        return Path(os.environ["UNITRAJ_AWTA_KERNEL_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "unitraj_awta"


def _cpu_flags() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next((line for line in f if line.startswith("flags")), "")
    except OSError:
        return ""


def _build(dtype: torch.dtype) -> ctypes.CDLL:
    suffix, defines = _DEFINES[dtype]
    cc = os.environ.get("CC", "gcc")
    version = subprocess.run([cc, "--version"], capture_output=True, text=True, check=True).stdout
    key = hashlib.sha256("\0".join([SOURCE.read_text(), *FLAGS, "-c/-shared", *LIBS, *defines, version,
                                     _cpu_flags()])
                         .encode()).hexdigest()[:16]
    folder = cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    lib = folder / f"gaussian_terms_{suffix}_{key}.so"
    if not lib.is_file():
        tmp = folder / f".{lib.name}.{os.getpid()}.{threading.get_ident()}.tmp"
        obj = tmp.with_suffix(".o")
        try:
            # compiled with -ffast-math, linked without it: linking a shared library with -ffast-math adds
            # crtfastmath.o (GCC < 13), whose constructor would set flush-to-zero for the whole process
            subprocess.run([cc, *FLAGS, *defines, "-c", "-o", str(obj), str(SOURCE)], check=True,
                           capture_output=True, text=True)
            subprocess.run([cc, "-shared", "-o", str(tmp), str(obj), *LIBS], check=True, capture_output=True,
                           text=True)
            os.replace(tmp, lib)
        finally:
            tmp.unlink(missing_ok=True)
            obj.unlink(missing_ok=True)
    handle = ctypes.CDLL(str(lib))
    p, n, i = ctypes.c_void_p, ctypes.c_long, ctypes.c_int
    handle.gaussian_forward.argtypes = [p, n, n, n, p, n, n, n, n, p, n, n, n, i, n, n, p, p, p, p]
    handle.gaussian_forward.restype = None
    handle.gaussian_backward.argtypes = [p, n, n, p, p, n, n, p]
    handle.gaussian_backward.restype = None
    return handle


def library(dtype: torch.dtype) -> ctypes.CDLL | None:
    """The compiled kernel for `dtype` (float32 / float64), or None where it cannot be built (warned once)."""
    if dtype not in _DEFINES or not enabled():
        return None
    if dtype in _libs:
        return _libs[dtype]
    with _lock:
        if dtype not in _libs:
            try:
                _libs[dtype] = _build(dtype)
            except (OSError, subprocess.CalledProcessError, StopIteration) as exc:
                detail = getattr(exc, "stderr", "") or exc
                warnings.warn(f"unitraj_awta: the native Gaussian-terms kernel could not be built ({detail}); "
                              "using the PyTorch implementation", RuntimeWarning, stacklevel=3)
                _libs[dtype] = None
    return _libs[dtype]


def run_split(fn, total: int, steps_per_unit: int) -> None:
    """Call ``fn(lo, hi)`` over ``range(total)`` in contiguous parts, one per intra-op thread of torch
    (the C calls release the GIL), or once when the work is small."""
    threads = min(torch.get_num_threads(), total)
    if threads <= 1 or total * steps_per_unit < PARALLEL_MIN_STEPS:
        fn(0, total)
        return
    global _pool
    with _lock:
        if _pool is None or _pool._max_workers < threads:  # noqa: SLF001
            _pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="unitraj_awta_kernel")
    bounds = [total * j // threads for j in range(threads + 1)]
    futures = [_pool.submit(fn, lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:]) if hi > lo]
    for f in futures:
        f.result()
