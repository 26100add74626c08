"""The house jit decorators: every kernel is compiled the same way."""
import numba

# cache=True keeps compiled code across processes (workers, CI reruns);
# error_model="numpy" lets a division by zero give inf/nan like numpy instead
# of raising, so kernels check their own denominators.
kernel = numba.njit(cache=True, nogil=True, error_model="numpy")

# The one exception: small per-node functions called inside the time loops
# take the named tuples of arrays; a real call would incref/decref every
# array in them (about 300 ns per call), so numba inlines them instead.
inline_kernel = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
