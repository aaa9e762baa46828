"""
How numba compiles the package: kernels, and the functions compiled into them.

- :func:`kernel` marks a function that Python calls (the integrator's entry
  points, the plant's step, the controller's friction law): numba compiles
  it on its first call, with a Python wrapper, and caches the machine code
  on disk (``NUMBA_CACHE_DIR``, keyed on the sources by ``import
  friction_arm``).
- :func:`jitable` marks a function that kernels call: numba compiles it into
  each kernel that calls it (``numba.extending.register_jitable``), once per
  process and argument types, and LLVM inlines it where that pays. Called
  from Python it runs as the plain Python it is. It is compiled without
  reference counting (``_nrt=False``): it must not create arrays, and it
  works on its callers' arrays, which they keep alive.
  :func:`allocating` is the same for the few that create arrays.

Why no reference counting: a compiled function that passes an array on to
another one counts a reference to it on the way in and on the way out,
each an atomic operation; on the integrator's hot path (the vector field,
six times a step) those took a third of the run time, more than the
arithmetic. Why no inlining at numba's level (``inline='always'``): every
call site types and lowers the callee's whole tree again, so inlining the
model's functions into the integrator, as the package once did, made its
kernels compile in minutes; LLVM inlines the small ones anyway.

All use ``error_model='numpy'``: a float division by zero gives inf or NaN,
as in numpy, instead of raising ZeroDivisionError. The integrator checks
every state for finiteness, and the compiled code has no paths that raise.
"""

from numba import njit
from numba.extending import register_jitable

OPTIONS = {'error_model': 'numpy'}
NO_REFCOUNTS = {'_nrt': False, **OPTIONS}


def kernel(function):
    """Return ``function`` compiled on its first call, cached on disk (see above)."""
    return njit(cache=True, **OPTIONS)(function)


def jitable(function):
    """Let kernels compile ``function`` into themselves, without reference counting."""
    return register_jitable(**NO_REFCOUNTS)(function)


def allocating(function):
    """Let kernels compile ``function``, which creates arrays, into themselves."""
    return register_jitable(**OPTIONS)(function)
