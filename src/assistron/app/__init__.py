"""What a person starts: the ``assistron`` command (``cli``), a run on a robot with a person
in the loop (``run``), the demonstration (``demo``) and the person's one-line status (``ui``).
The top layer: nothing in the package imports it.
"""
