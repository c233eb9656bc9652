"""Simulated users: profiles, intent, humanizer, gamepad encoder and drive policy, composed
by :class:`~assistron.users.simulated.SimulatedUser` (see its module docstring)."""
