"""The protocols ``orca-ctrl run --scene NAME`` runs, by name.

``wire-track`` (the default) and ``estimator-test`` are the wire-track scene's protocol
(``orca_ctrl.scenes.wire_track``: square strain reference, its metrics); ``gripper-grasp``
the Orca gripper's grasp (``orca_ctrl.scenes.gripper_grasp``: its plant on sim and hil, the
10 Hz P loop); ``hold`` a constant reference (``orca_ctrl.runtime.protocol`` holds the plain time-only references).
"""

from __future__ import annotations

from orca_ctrl.runtime.protocol import ConstantReference, Protocol, SquareReference

__all__ = ["SCENES", "ConstantReference", "SquareReference", "make_protocol"]


def _wire_track(**options):
    from orca_ctrl.scenes.wire_track import WireTrackProtocol, validate_params

    return WireTrackProtocol(validate_params(options))


def _estimator_test():
    from orca_ctrl.scenes.wire_track import (
        ESTIMATOR_TEST,
        WireTrackProtocol,
        validate_params,
    )

    return WireTrackProtocol(validate_params(ESTIMATOR_TEST), estimator_test=True)


def _gripper_grasp(**options):
    from orca_ctrl.scenes.gripper_grasp import GripperGraspProtocol

    return GripperGraspProtocol(**options)


SCENES = {
    "wire-track": _wire_track,
    "wire-track-small": lambda: _wire_track(low=1.0, high=1.2),
    "estimator-test": _estimator_test,
    "hold": lambda: ConstantReference(),
    "gripper-grasp": _gripper_grasp,
}


# the scene options ``orca-ctrl run`` passes through, by scene
SCENE_OPTIONS = {"gripper-grasp": ("current_A", "release_threshold_N")}


def make_protocol(name: str, **options) -> Protocol:
    """The protocol ``name``; ``options``: its scene options (SCENE_OPTIONS), validated by it."""
    try:
        factory = SCENES[name]
    except KeyError:
        raise ValueError(f"scene = {name!r}: allowed one of: {', '.join(sorted(SCENES))}") from None
    extra = sorted(set(options) - set(SCENE_OPTIONS.get(name, ())))
    if extra:
        raise ValueError(
            f"{', '.join(extra)}: not an option of scene {name!r} "
            f"(allowed: {', '.join(SCENE_OPTIONS.get(name, ())) or 'none'})"
        )
    return factory(**options)
