"""Test fakes, fault injectors and tiny models, for the tests and the benchmarks (as
``numpy.testing`` or ``torch.testing`` are): :mod:`.lerobot` (tiny random LeRobot pi0.5 /
SmolVLA, a full-size random pi0.5, an openpi-layout checkpoint writer), :mod:`.detector`
(synthetic wrist-camera episodes), :mod:`.faults` (the plant trace, the faulty policy,
detector and recorder, the system ``assistron run`` builds with a scripted pad) and
:mod:`.franka` (a DROID chunk executed on a Franka, a driving client process). Contract: this
package may import any other Assistron package, and no production code path imports it (the
first layers contract in ``pyproject.toml`` puts it on top). The one exception is a smoke-test
flag: ``assistron detector train|eval --synthetic N`` trains on :mod:`.detector`'s episodes
(its import is named in the contract's ``ignore_imports``). Modules are not imported here, so
``import assistron.testing`` costs nothing.
"""
