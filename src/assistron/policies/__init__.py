"""Policies: the runtime backends ``make_policy(spec)`` loads, and their training.

The runtime (what runs in the control loop; it imports neither the simulator nor
:mod:`assistron.policies.training`, by contract):

* :mod:`assistron.policies.registry` -- ``make_policy(spec)`` and the backend registry.
* :mod:`assistron.policies.flow_base` -- what the in-process flow-matching policies share
  (policy, processor, config and checkpoint checks); :mod:`assistron.policies.base` their
  ``plan``; :mod:`assistron.policies.batch` many requests in one call;
  :mod:`assistron.policies.delayed` a wall-time delay around any policy.
* :mod:`assistron.policies.embedded` -- config / model / processor / text encoder / checkpoints.
* :mod:`assistron.policies.state` -- the privileged-state prior (an upper bound, not a VLA).
* :mod:`assistron.policies.paper_regime` (and :mod:`assistron.policies.servo_batch`) -- rung
  (d), a labelled control.
* :mod:`assistron.policies.lerobot`, :mod:`assistron.policies.remote` -- LeRobot policies and
  the ``ws://`` client.

The privileged ``state`` and ``paper_regime`` backends read the simulator's scene model and
sub-tasks, so they import ``assistron.sim``: the contract's named exceptions.

:mod:`assistron.policies.training` -- demonstrations, datasets and frame caches, training,
closed-loop evaluation in the simulator, ``assistron policy record | train | eval``; it may
import the simulator.

Submodules are imported on demand (torch is heavy); nothing is imported here.
"""
