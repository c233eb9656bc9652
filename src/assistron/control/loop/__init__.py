"""The shared-autonomy loop: Algorithm 1 of the paper, one call of :meth:`step` per control tick.

``pi_sys = (1 - I_int) pi_vla + I_int pi_shared`` (Eq. assistron). Each tick reads the robot and
the user's device; evaluates ``p_it`` only when it can change the mode
(``LoopConfig.detector_every_step`` to log it always); maps the user's twist to joint velocity by
differential IK; lets the :class:`~assistron.control.arbitration.Arbiter` decide the mode; in AUTO
executes the VLA chunk open-loop for ``open_loop_steps`` (8) and re-plans, in ASSIST the policy's
chunk fused with the newest command by the method's blender, re-planned every
``assist_replan_steps`` (an idle user means hold still), in VOICE / STOP holds still; clips the
command with the :class:`~assistron.control.safety.SafetyFilter`; and has the
:class:`~assistron.core.interfaces.Robot` execute it for one period. A ``RobotError`` latches the
e-stop, a ``RobotConnectionError`` ends the run after the tick is logged, a stale camera holds
the arm; a method's behaviour comes from its :class:`~assistron.control.methods.Method`.
"""

from assistron.control.loop.core import SharedAutonomyLoop
from assistron.control.loop.types import LoopConfig, PlanEvent, StepRecord, TickDecision

__all__ = ["LoopConfig", "PlanEvent", "SharedAutonomyLoop", "StepRecord", "TickDecision"]
