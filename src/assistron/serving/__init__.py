"""``assistron serve``: a policy behind openpi's websocket protocol (``docs/serving.md``).

* :mod:`assistron.serving.server` -- the server;
* its wire format and the ``ws://HOST:PORT`` client backend live with the policy backends, in
  :mod:`assistron.policies.remote` (``protocol``, ``client``), so the registry imports the
  client within its own layer and both ends read one protocol.

Nothing is imported here, so ``import assistron.serving`` stays cheap.
"""
