"""The house jit decorators: every kernel is compiled the same way."""
import hashlib
import os
from pathlib import Path

import numba

_HERE = Path(__file__).resolve().parent


def content_cache_dir(sources: Path = _HERE) -> Path:
    """A cache folder named by the hash of every kernel source: numba keys
    its cache on each function's own file, so editing a kernel another one
    calls would otherwise leave the caller's stale machine code running."""
    digest = hashlib.sha256()
    for source in sorted(sources.glob("*.py")):
        digest.update(source.name.encode() + b"\0" + source.read_bytes() + b"\0")
    return sources.parent / ".numba_cache" / digest.hexdigest()[:16]


# Read by numba when each cached function is first compiled or loaded, so it
# must be set before the kernels are decorated. A NUMBA_CACHE_DIR the user set wins.
if not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = str(content_cache_dir())

# cache=True keeps compiled code across processes (workers, CI reruns);
# error_model="numpy" lets a division by zero give inf/nan like numpy instead
# of raising, so kernels check their own denominators.
kernel = numba.njit(cache=True, nogil=True, error_model="numpy")

# Small helpers of a few lines (a table lookup, a profile's segment, the
# diode) are inlined into their callers, which compile them with their own
# flags (a leaf kernel's: no reference counting).
inline_kernel = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")

# Leaf kernels: functions that take the named tuples of arrays, only read
# them and allocate nothing, compiled as real (not IR-inlined) calls without
# the NRT. Reference counting is a compile-time property of the function
# being lowered: IR-inlined code is lowered with its caller's flags, so inside
# an ordinary kernel every tuple or array variable that lives across a loop
# or branch costs an atomic incref and decref per array per call (numba's
# refcount pruning only removes pairs in one basic block or simple
# diamonds/fan-outs). Without the NRT the function emits none and LLVM can
# still inline the helpers it calls. It cannot allocate arrays (compilation
# fails loudly if it tries). `_nrt` is numba's own, undocumented option: a
# numba release without it fails at the first call, and tests/kernels call
# every leaf.
# Passing its ~30 arrays by value still costs ~50 ns a call.
leaf_kernel = numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)

# Kernels whose outer loop is numba.prange over independent trains
# (kernels.best_response), run on numba's thread pool; as plain Python, or
# with one thread, the loop is an ordinary one.
parallel_kernel = numba.njit(cache=True, nogil=True, error_model="numpy", parallel=True)
