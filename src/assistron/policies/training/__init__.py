"""Training and evaluation of the policy backends: the side that drives the simulator.

Recording scripted-expert demonstrations (:mod:`.demos`), the episode protocol, recordings,
frame caches and chunked batches (:mod:`.data`), the flow-matching training and its step loop
(:mod:`.train`), closed-loop policy-alone rollouts in the simulator (:mod:`.evaluate`), the
``assistron policy ...`` command line (:mod:`.cli`), and the same for the privileged-state prior
(:mod:`.state`). The contract (import-linter, ``pyproject.toml``): this package may import
``assistron.sim``; nothing in the runtime -- what ``make_policy(spec)`` loads and runs in the
control loop: the backends, their models, processors and normalizers, the registry -- imports
this package or the simulator (the privileged ``state`` and ``paper_regime`` backends read the
simulator's scene, the named exceptions). Submodules are imported on demand; nothing here.
"""
