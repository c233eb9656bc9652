"""The control path: one tick of Algorithm 1 and the parts it composes, between a policy's
chunk and the robot's command.

``loop`` (the tick: detector, measurement, arbitration, planner, safety), ``arbitration``
(the AUTO / ASSIST / VOICE / STOP state machine as pure rules), ``blenders`` (how the person's
command and the policy's chunk are fused: posterior guidance, linear, diffusion, direct; each
blender's math beside its class), ``execution`` (asynchronous chunk execution: real-time
chunking, delays, the chunk that is executing while the next is denoised), ``methods`` (the
named method presets of the experiments) and ``safety`` (limits, workspace box, watchdog, NaN
rejection). Uses :mod:`assistron.core` and :mod:`assistron.util`; knows nothing of the
simulator, the policies' backends or the robots' client libraries.
"""
