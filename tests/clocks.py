"""Test clocks shared by the loop tests."""

from orca_ctrl.loop import VirtualClock


class ScriptedClock(VirtualClock):
    """Virtual time, with the tick at given indices starting late by a given number of seconds."""

    def __init__(self, late_at):
        super().__init__()
        self.late_at = dict(late_at)
        self.calls = 0

    def sleep_until(self, deadline):
        super().sleep_until(deadline)
        self.t += self.late_at.get(self.calls, 0.0)
        self.calls += 1
