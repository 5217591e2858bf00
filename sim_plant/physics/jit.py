"""The one way our kernels are compiled.

cache=True: compiled code is reused across processes (the folder is keyed by
source, see sim_plant._numba_cache).  error_model="numpy": a division by zero
yields inf/NaN instead of a per-division Python check; our kernels guard their
denominators explicitly (physics.md's numerical hazards), and the check cost
about a third of a lumped step.

``inline_kernel``: small helpers called many times per step are inlined at numba-IR
level; a plain call into a separately cached kernel measured ~100 ns (vs ~30 ns inlined).
"""

from numba import njit

kernel = njit(cache=True, error_model="numpy")
inline_kernel = njit(cache=True, error_model="numpy", inline="always")


def compiled_entry(dispatcher, *args):
    """The compiled entry point of a numba ``dispatcher`` for exactly the types of ``args``
    (compiled, or loaded from the cache, now).

    Calling it skips numba's per-call type dispatch, about 0.2 µs of a 1-3 µs kernel call,
    and with it every type check: an int array or a strided view would be read as the
    bound type and a float given for an integer is truncated.  Callers bind it only to
    arrays they own or checked (and fall back to the dispatcher for anything else).
    """
    from numba import typeof

    return dispatcher.compile(tuple(typeof(a) for a in args))
