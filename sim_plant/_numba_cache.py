"""Point numba's on-disk cache at a folder keyed by the source of our kernels.

numba's cache checks only the file that defines a kernel, so an edit to a helper
in another file (sma.py used by plant_kernels.py) would load a stale compiled
kernel.  Keying the cache folder by a hash of every package source makes any
edit start a fresh cache.  Must run before numba is first imported; an explicit
NUMBA_CACHE_DIR from the user wins.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path


def configure() -> None:
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha1()
    for pkg in ("drivers", "sim_plant", "orca_ctrl"):  # drivers: sample-slot constants are baked in
        for f in sorted((root / pkg).rglob("*.py")):
            digest.update(f.name.encode())
            digest.update(f.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    os.environ["NUMBA_CACHE_DIR"] = str(base / "orca-ctrl" / f"numba-{digest.hexdigest()[:12]}")


configure()
