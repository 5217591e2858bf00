"""The A_H holding law of control.md §3, once: the variable PI's direct action and the
wire-cycle routine's holding step both use it.

``gap = T1 - (M_s* + T_AH)``.  Above ``K_TC / u_sat`` the action is ``K_TC / gap``; at or
below it -- where the law alone would saturate, is singular (gap = 0) or negative --
the output is ``u_sat``: the wire is about to start its martensitic transformation and
letting go would lose the contracted position.
"""

from __future__ import annotations

from .jit import inline_kernel


@inline_kernel
def holding_action(gap, K_TC, u_sat):
    """(saturated, action): ``(True, u_sat)`` at or below the threshold, else ``(False, K_TC / gap)``."""
    if gap <= K_TC / u_sat:
        return True, u_sat
    return False, K_TC / gap
