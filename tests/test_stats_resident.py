"""The loop's per-tick statistics are resident before the first tick (docs/runtime.md "Soak").

Zeros of this size are mapped lazily by the kernel: each page becomes resident when a tick
first writes it, so the resident size of a long run climbed for its first 2^22 ticks (by up
to 256 MiB) and the tick paid the page faults.  ``mincore(2)`` tells which pages of an
array are resident, independently of the rest of the process.
"""

from __future__ import annotations

import ctypes
import mmap
import sys

import numpy as np
import pytest

from orca_ctrl.runtime.loop import LoopStats
from orca_ctrl.runtime.records import STAGES

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="mincore(2) as Linux has it")

_libc = ctypes.CDLL(None, use_errno=True)
_libc.mincore.argtypes = (ctypes.c_void_p, ctypes.c_size_t, ctypes.c_char_p)
PAGE = mmap.PAGESIZE


def resident_fraction(a: np.ndarray) -> float:
    """Share of the pages under ``a``'s buffer that are in memory."""
    start = a.ctypes.data // PAGE * PAGE
    length = a.ctypes.data + a.nbytes - start
    vec = ctypes.create_string_buffer((length + PAGE - 1) // PAGE)
    if _libc.mincore(ctypes.c_void_p(start), ctypes.c_size_t(length), vec) != 0:
        raise OSError(ctypes.get_errno(), "mincore")
    return sum(b & 1 for b in vec.raw) / len(vec.raw)


def test_a_fresh_zeros_array_is_not_resident_so_the_check_can_fail():
    # what the statistics were: the measure tells an untouched buffer from a written one
    # a fresh anonymous mapping: np.zeros may be served from heap pages an earlier test touched
    # (glibc raises its mmap threshold after large frees), a new mapping never is
    buf = mmap.mmap(-1, 8 << 22)
    a = np.frombuffer(buf, dtype=np.float64)
    assert resident_fraction(a) < 0.1
    a[:] = 0.0
    assert resident_fraction(a) == 1.0


@pytest.mark.parametrize("capacity", [1 << 16, 1 << 20, 1 << 22])
def test_the_statistics_are_resident_when_built(capacity):
    st = LoopStats(capacity)
    assert st.lateness.shape == st.compute.shape == (capacity,)
    assert st.stage.shape == (capacity, len(STAGES))
    for a in (st.lateness, st.compute, st.stage):
        # before reading it: a read maps untouched pages to the kernel's shared zero page
        assert resident_fraction(a) == 1.0
        assert not a.any()  # zero, as before
