"""The shared-autonomy loop: Algorithm 1 of the paper, one call of :meth:`step` per control tick.

``pi_sys = (1 - I_int) pi_vla + I_int pi_shared`` (Eq. assistron). Each tick:

1. read the robot (images, joints, gripper) and the user's device (twist, buttons, talk);
2. ``p_it = f_theta(I_wrist)`` from the interaction detector (close-/open-detector by gripper),
   only when it can change the mode (``LoopConfig.detector_every_step`` to log it always);
3. the user's twist -> joint velocity by differential IK (the :class:`Guidance` the policy
   normalizes with its own statistics);
4. the :class:`~assistron.control.arbitration.Arbiter` decides AUTO / ASSIST / VOICE / STOP;
5. AUTO: execute the VLA chunk open-loop for ``open_loop_steps`` (8, as DROID clients do),
   then re-plan; the chunk's last gripper value is cached as the VLA's gripper intent.
   ASSIST: ``pi_shared`` -- the policy's chunk fused with the newest command by the method's
   blender (posterior guidance for Assistron), re-planned every ``assist_replan_steps``; an idle
   user in ASSIST means hold still. VOICE / STOP: hold still;
6. the :class:`~assistron.control.safety.SafetyFilter` clips every command before the robot sees it;
7. the :class:`~assistron.core.interfaces.Robot` executes it for one period (the simulated table
   steps its physics, a real arm holds it for two periods at most: its own watchdog).

A robot's reflex or control error (:class:`~assistron.errors.RobotError`) latches the e-stop;
the person's reset asks the robot to recover. A robot that is gone
(:class:`~assistron.errors.RobotConnectionError`) ends the run after the tick is logged. A
stale camera (a :class:`~assistron.core.interfaces.RobotStep` fault) holds the arm without latching.

What a method does is read from its :class:`~assistron.control.methods.Method` descriptor (Direct:
the user's command goes straight to the robot; VLA: voice only, the VLA has full authority, gripper
included; assist-only: the robot moves only while the user commands, the blending ablation).
"""

from assistron.control.loop.core import SharedAutonomyLoop
from assistron.control.loop.types import LoopConfig, PlanEvent, StepRecord, TickDecision

__all__ = ["LoopConfig", "PlanEvent", "SharedAutonomyLoop", "StepRecord", "TickDecision"]
