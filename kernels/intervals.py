"""Control intervals <-> per-step arrays: the optimiser's commands are one
value per interval of a train's steps, the kernels take one per step.

Interval i belongs to train ``train[i]`` and covers its steps
[first_step[i], first_step[i] + length[i]).
"""
from kernels._jit import kernel


@kernel
def spread(values, train, first_step, length, out):
    """Each interval's value over its steps of ``out`` (N, K); the other steps are left as they are."""
    for i in range(values.shape[0]):
        j = train[i]
        for k in range(first_step[i], first_step[i] + length[i]):
            out[j, k] = values[i]


@kernel
def gather(per_step, train, first_step, length, out):
    """The steps of every interval of ``per_step`` (N, K), interval after
    interval, into ``out`` (sum of lengths,)."""
    n = 0
    for i in range(train.shape[0]):
        j = train[i]
        for k in range(first_step[i], first_step[i] + length[i]):
            out[n] = per_step[j, k]
            n += 1
