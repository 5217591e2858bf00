"""Open-loop scenes (experiments) on the simulated plant.

Closed-loop scenes (wire-track, gripper-grasp) need the controller and live in
``orca_ctrl.scenes`` so that this package never imports the service.
"""
