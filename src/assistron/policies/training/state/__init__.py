"""Training and evaluation of the privileged-state prior (:mod:`assistron.policies.state`).

:mod:`.demos` (image-free expert demonstrations), :mod:`.train` (flow-matching training on the
shared step loop), :mod:`.evaluate` (the closed-loop protocol), :mod:`.cli` (``assistron policy
state ...``).
"""
