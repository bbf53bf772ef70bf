"""The one place that sets numba's flags for every kernel of the solver.

``cache=True`` so that compiled kernels persist between runs (CI's cold start compiles once);
``error_model="numpy"`` so that a division by zero gives inf/NaN instead of a Python exception
inside a hot loop; no fastmath, because the contact kernels compare signs and tolerances.
"""
import numba

JIT_OPTIONS = dict(cache=True, nogil=True, error_model="numpy", fastmath=False)


def jit(*args, **kwargs):
    """``numba.njit`` with the solver's options; ``@jit`` or ``@jit(parallel=True)``."""
    options = {**JIT_OPTIONS, **kwargs}
    if args and callable(args[0]):
        return numba.njit(**options)(args[0])
    return numba.njit(*args, **options)


def compiled_entry(kernel, *args):
    """The compiled code of ``kernel`` (a ``jit`` function) for the types of ``args``, called
    with no per-call type dispatch.

    Numba's dispatcher types every argument of every call before converting it: an empty
    function of ``solve_nlgs_assembled``'s 16 arguments costs ~1.0 us a call through it, ~0.6 us
    through its compiled entry point, which only converts them (a one-contact solve is ~1.3 us).
    For loops over many small problems, e.g. timing a solver against a C library's call. Every
    call must pass arguments of exactly the types of ``args`` (arrays of the same dtype,
    dimensions and layout): the entry point does not check them.
    """
    signature = tuple(numba.typeof(value) for value in args)
    kernel.compile(signature)
    return kernel.overloads[signature].entry_point
