"""Assistron: Bayesian shared autonomy with off-the-shelf flow-matching VLA models.

The paper's time convention is used throughout (``t=0`` noise, ``t=1`` data); see
:mod:`assistron.flow` and ``docs/`` for the conventions shared by all modules.
"""

__version__ = "0.1.0"
