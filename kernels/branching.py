"""Branches decided on the real part, so a kernel runs on complex numbers too.

Every kernel that compares, clips or takes a magnitude does it through the
real part of its operands. For real numbers that is the plain operation,
bit for bit; on complex numbers x + i h dx the branch is the real run's and
the imaginary part is carried through it as a tangent: the forward run and
the adjoint compiled for complex arrays give the derivative of the gradient
along dx (pipeline.optimize.Problem.hessian_vector, docs/model.md,
"Hessian-vector products").
"""
from kernels._jit import inline_kernel


@inline_kernel
def positive_part(z):
    """max(z, 0) by the real part."""
    return z if z.real > 0.0 else 0.0


@inline_kernel
def lesser(a, b):
    """min(a, b) by the real part (a on a tie)."""
    return b if b.real < a.real else a


@inline_kernel
def magnitude(z):
    """|z| continued analytically: z or -z by the sign of its real part
    (abs of a complex number is its modulus, whose derivative is not the tangent's)."""
    return -z if z.real < 0.0 else z


@inline_kernel
def zero_like(z):
    """+0.0 of z's type (a named tuple's fields take one type on every return)."""
    return 0.0 * z + 0.0
