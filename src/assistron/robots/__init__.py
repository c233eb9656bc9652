"""Robot backends: ``--robot SPEC`` (:mod:`.registry`), the Franka through franky-control
(:mod:`.franka`), real cameras through LeRobot's camera classes (:mod:`.cameras`) and franky-sim
on loopback for tests, benchmarks and trying the stack without an arm (:mod:`.franky_sim`).

The simulated table's backend lives with the simulation (:mod:`assistron.sim.robot`); the arms'
numbers in :mod:`assistron.core.robot_specs`. ``docs/robots.md`` says how to bring up an FR3 and how
to add a robot.
"""
