"""Teleoperation: Xbox gamepad / keyboard / scripted input -> twist -> joint velocity -> ``u``.

Paper, Sec. 4 and Appendix "The Setup of Scene Recovery Experiment". Pipeline per control step::

    frame = device.read()                                  # devices.py (raises DeviceDisconnected)
    twist, gripper, talk = twist_from_axes(frame.axes, frame.buttons, device.gamepad_map)
    qd = TwistIK(model, arm_joints).solve(qpos, twist)     # ik.py (mink QP or DLS)
    meas = user_measurement(qd, normalizer=policy_norm)    # measurement.py, None when idle

Import the submodules directly; this package re-exports only the pure, light mapping (``ik``
pulls in mink/MuJoCo, ``devices`` pygame, ``measurement`` torch).
"""

from assistron.teleop.mapping import (
    DEFAULT_MAP,
    GRIPPER_CLOSE,
    GRIPPER_OPEN,
    GamepadMap,
    GamepadMapError,
    load_gamepad_map,
    twist_from_axes,
)

__all__ = [
    "DEFAULT_MAP",
    "GRIPPER_CLOSE",
    "GRIPPER_OPEN",
    "GamepadMap",
    "GamepadMapError",
    "load_gamepad_map",
    "twist_from_axes",
]
