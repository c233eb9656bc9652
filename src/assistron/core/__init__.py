"""The math core and the shared types: pure functions and frozen dataclasses that every layer
above may use and that import nothing of Assistron's but :mod:`assistron.errors` and
:mod:`assistron.util`.

``flow`` (the paper's time convention, ``t=0`` noise, ``t=1`` data, and the Euler sampler),
``guidance`` (the posterior guidance term, Eq. guidance3), ``priors`` (closed-form chunk
priors), ``measurement`` (the person's command as a measurement of the chunk), ``action_space``
(the model's action units), ``kinematics`` (forward kinematics and the one damped-least-squares
IK), ``interfaces`` (the protocols and records that cross layers), ``robot_specs`` (each arm's
numbers: DOF, limits, home, TCP) and ``vocabulary`` (each task's prompt and phrases). Tested
against closed forms in ``tests/core``.
"""
