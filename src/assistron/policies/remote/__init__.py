"""The ``ws://HOST:PORT`` policy backend: a client of any openpi-protocol policy server
(:mod:`.client`) and the protocol it speaks (:mod:`.protocol`: openpi's msgpack-numpy messages,
no pickle). The server side is :mod:`assistron.serving`, which imports the protocol from here,
so both ends read one definition of the wire format."""
