"""The run folder's readers and writer, named here for callers outside the runtime
(``orca_ctrl.runtime.runlog`` owns them)."""

from orca_ctrl.runtime.runlog import (
    EVENTS_FILE,
    SCHEMA,
    TICKS_FILE,
    RunLog,
    make_run_dir,
    read_events,
    read_ticks,
)

__all__ = ["EVENTS_FILE", "SCHEMA", "TICKS_FILE", "RunLog", "make_run_dir", "read_events", "read_ticks"]
