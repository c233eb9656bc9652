"""The builder: :func:`~assistron.assembly.system.build_system` turns a validated
``SystemConfig`` into a policy, a robot, a detector and a loop wired together, and
:class:`~assistron.assembly.realtime.RealtimeRunner` runs that loop against the wall clock.
Used by the applications, the experiments and the server; below them, above every component.
"""
