"""The house jit decorator: every kernel is compiled the same way."""
import numba

# cache=True keeps compiled code across processes (workers, CI reruns);
# error_model="numpy" lets a division by zero give inf/nan like numpy instead
# of raising, so kernels check their own denominators.
kernel = numba.njit(cache=True, nogil=True, error_model="numpy")
