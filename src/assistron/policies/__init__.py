"""Policies: the embedded flow-matching stand-in for pi0.5, its data, training and evaluation.

* :mod:`assistron.policies.flow_base` -- what the in-process flow-matching policies share
  (policy, processor, config and checkpoint checks); :mod:`assistron.policies.base` their
  ``plan``.
* :mod:`assistron.policies.embedded` -- config / model / processor / text encoder / checkpoints.
* :mod:`assistron.policies.state` -- the privileged-state prior (an upper bound, not a VLA).
* :mod:`assistron.policies.data` -- episode protocol, LeRobot-v3 recordings, chunked batches.
* :mod:`assistron.policies.demos` -- scripted-expert demonstrations for training.
* :mod:`assistron.policies.train` -- flow-matching training (resumable) and the step loop the
  state prior's trainer runs too.
* :mod:`assistron.policies.evaluate` -- closed-loop policy-alone rollouts in the simulator.
* :mod:`assistron.policies.cli` -- ``assistron policy record | train | eval``.

Submodules are imported on demand (torch is heavy); nothing is imported here.
"""
