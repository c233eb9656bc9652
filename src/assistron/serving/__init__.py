"""Remote inference over openpi's websocket protocol (``docs/serving.md``).

* :mod:`assistron.serving.protocol` -- the msgpack codec and request validation;
* :mod:`assistron.serving.server` -- ``assistron serve``: a policy behind a websocket;
* :mod:`assistron.serving.client` -- :class:`~assistron.serving.client.RemotePolicy`, the
  ``ws://HOST:PORT`` policy backend.

Nothing is imported here, so ``import assistron.serving`` stays cheap.
"""
