"""Numba kernels: train physics, the DC circuit at one time step, forward sweeps.

Arrays and scalars in, ``out`` arrays and status codes back. No I/O, no objects
beyond the named tuples of arrays in :mod:`kernels.layout`.
"""
