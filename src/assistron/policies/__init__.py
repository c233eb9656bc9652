"""Policies: the embedded flow-matching stand-in for pi0.5, its data, training and evaluation.

* :mod:`assistron.policies.embedded` -- config / model / processor / text encoder / checkpoints.
* :mod:`assistron.policies.data` -- episode protocol, LeRobot-v3 recordings, chunked batches.
* :mod:`assistron.policies.demos` -- scripted-expert demonstrations for training.
* :mod:`assistron.policies.train` -- flow-matching training (resumable).
* :mod:`assistron.policies.evaluate` -- closed-loop policy-alone rollouts in the simulator.
* :mod:`assistron.policies.cli` -- ``assistron policy record | train | eval``.

Submodules are imported on demand (torch is heavy); nothing is imported here.
"""
