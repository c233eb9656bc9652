"""``assistron serve``: serve a policy over openpi's websocket protocol (``docs/serving.md``).

Heavy imports (torch, websockets, the policy) stay inside the handler so that
``assistron --help`` stays fast.
"""

from __future__ import annotations

import argparse
import logging
import os

from assistron.policies.registry import policy_help

API_KEY_ENV = "ASSISTRON_API_KEY"
_LOOPBACK = ("127.0.0.1", "localhost", "::1")
_log = logging.getLogger("assistron.serving")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``serve`` command."""
    p = subparsers.add_parser(
        "serve",
        help="serve a policy over openpi's websocket protocol (for `run --policy ws://...`)",
        description="Serve a policy to remote robot loops (assistron run --policy "
        "ws://HOST:PORT) and to openpi's unmodified DROID client.",
    )
    p.add_argument(
        "--policy",
        default="embedded",
        help=policy_help("embedded; a ws:// spec would serve a server"),
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to bind (default 127.0.0.1; 0.0.0.0 = every interface, use with --api-key)",
    )
    p.add_argument("--port", type=int, default=8000, help="port (default 8000, as openpi)")
    p.add_argument(
        "--api-key",
        default=None,
        help=f"require 'Authorization: Api-Key KEY' (default: ${API_KEY_ENV})",
    )
    p.add_argument(
        "--max-message-mb",
        type=float,
        default=4.0,
        help="largest request accepted, MB (default 4; two 224x224 images are 0.3)",
    )
    p.add_argument(
        "--image-size",
        type=int,
        default=224,
        help="camera images must be SIZE x SIZE x 3 uint8 (default 224, DROID)",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch CPU threads for inference (default: torch's choice)",
    )
    p.add_argument(
        "--no-warmup",
        action="store_true",
        help="skip the warm-up chunk at start (the first request is then slower)",
    )
    p.set_defaults(func=_serve)


def _serve(args: argparse.Namespace) -> int:
    import asyncio

    from assistron.assembly.system import load_policy
    from assistron.serving.server import PolicyServer, ServeConfig, bind_error

    api_key = args.api_key if args.api_key is not None else os.environ.get(API_KEY_ENV) or None
    config = ServeConfig(args.host, args.port, api_key, args.max_message_mb, args.image_size)
    if config.host not in _LOOPBACK and api_key is None:
        _log.warning(
            "serving on %s without an API key: anyone who can reach this port can "
            "drive the policy; pass --api-key KEY",
            config.host,
        )
    if args.threads is not None:
        import torch

        torch.set_num_threads(max(1, args.threads))
    policy = load_policy(args.policy)
    server = PolicyServer(policy, config, spec=args.policy)
    if not args.no_warmup:
        _log.info("warm-up chunk took %.2f s", server.warmup())
    try:
        asyncio.run(server.serve())
    except OSError as exc:
        raise bind_error(exc, config) from exc
    return 0
