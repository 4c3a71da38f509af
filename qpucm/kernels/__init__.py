"""Compiled kernels of the hot path (numba), shared by the reference objects and the
compiled QP step.

Every kernel is plain Python that numba compiles on first use (``cache=True``): with
``NUMBA_DISABLE_JIT=1`` the same source runs as Python, for coverage and debugging. See
:mod:`qpucm.kernels.jit` for the cache directory and the one-line "compiling kernels"
message.
"""
