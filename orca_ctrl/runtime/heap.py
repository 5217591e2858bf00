"""The process's cyclic GC held off while loops run: one full collection and the heap frozen
when the first holder settles it, the GC back on when the last one releases it.

The GC is the process's, not a loop's: two loops (or a loop and a scene's own) that each turned
it back on at their end would do so under the other one still running.
"""

from __future__ import annotations

import gc
import threading

_lock = threading.Lock()
_holders = 0


def settle() -> None:
    """One holder more; the first collects, freezes the heap and turns the cyclic GC off."""
    global _holders
    with _lock:
        if _holders == 0:
            gc.collect()
            gc.freeze()
            gc.disable()
        _holders += 1


def release() -> None:
    """One holder less; the last turns the GC back on and unfreezes the heap."""
    global _holders
    with _lock:
        if _holders == 0:
            raise RuntimeError("heap.release() without a settle()")
        _holders -= 1
        if _holders == 0:
            gc.enable()
            gc.unfreeze()


def holders() -> int:
    return _holders
