"""The house jit decorators: every kernel is compiled the same way."""
import numba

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
