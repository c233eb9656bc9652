"""``assistron serve``: a :class:`~assistron.core.interfaces.ChunkPolicy` behind openpi's websocket
protocol (``openpi/serving/websocket_policy_server.py``), so openpi's own client works unchanged.

On connect the server sends its metadata; then each binary frame is one msgpack observation
dict and the reply is ``{"actions": (H, 8) float32, "server_timing": {"infer_ms": ...}}``.
Assistron's extra keys (:mod:`assistron.policies.remote.protocol`) carry the user's command as
guidance; without them a request is plain unguided inference.

Errors: a malformed request gets a text frame naming the problem and the connection is closed
with 1008 (policy violation); an unexpected exception gets the traceback as a text frame and a
1011 close, as openpi does. Either way only that connection ends: the other clients keep being
served. Inference runs on one worker thread, behind a lock (policies are not thread-safe), so
the event loop keeps accepting, decoding and answering health checks meanwhile.
"""

from __future__ import annotations

import asyncio
import hmac
import http
import logging
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from websockets.asyncio.server import Request, Response, ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.frames import CloseCode

from assistron.core.interfaces import ChunkPolicy, ChunkRequest
from assistron.errors import ConfigError
from assistron.policies.remote import protocol

logger = logging.getLogger(__name__)

DEFAULT_PORT = 8000
DEFAULT_MAX_MESSAGE_MB = 4.0
"""Two 224 x 224 images are 0.3 MB; 4 MB leaves room for larger noise or state."""


@dataclass(frozen=True)
class ServeConfig:
    """Where and how to serve. ``api_key``: None = no authentication (loopback use)."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    api_key: str | None = None
    max_message_mb: float = DEFAULT_MAX_MESSAGE_MB
    image_size: int = 224

    def __post_init__(self) -> None:
        if not 0 <= self.port < 65536:
            raise ConfigError(f"--port must be 0..65535 (0 = any free port); got {self.port}")
        if not 0.01 <= self.max_message_mb <= 1024:
            raise ConfigError(f"--max-message-mb must be 0.01..1024; got {self.max_message_mb}")
        if self.api_key is not None and not self.api_key.strip():
            raise ConfigError("the API key is empty; pass --api-key KEY or unset it")
        if not 16 <= self.image_size <= 2048:
            raise ConfigError(f"--image-size must be 16..2048 pixels; got {self.image_size}")

    @property
    def max_message_bytes(self) -> int:
        return int(self.max_message_mb * 2**20)


class PolicyServer:
    """Serves one policy to any number of websocket clients (see the module docstring)."""

    def __init__(self, policy: ChunkPolicy, config: ServeConfig, spec: str = "") -> None:
        self.policy, self.config, self.spec = policy, config, spec
        self.layout = policy.layout
        self.port: int | None = None
        self._lock = threading.Lock()
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="assistron-infer")
        self._noise_like = _noise_reference(policy)

    def metadata(self) -> dict[str, Any]:
        """Sent to every client on connect (msgpack), before any request."""
        from assistron.control.blenders import blender_names

        return {
            "server": "assistron",
            "protocol_version": protocol.PROTOCOL_VERSION,
            "policy": self.spec,
            "layout": self.layout.to_dict(),
            "image_size": self.config.image_size,
            "max_message_bytes": self.config.max_message_bytes,
            "max_num_steps": protocol.MAX_NUM_STEPS,
            "blenders": list(blender_names()),
            "request_keys": [
                *protocol.DROID_TO_ASSISTRON,
                protocol.PROMPT,
                *protocol.ASSISTRON_KEYS,
            ],
        }

    # ------------------------------------------------------------------ inference
    def infer(self, request: protocol.ServeRequest) -> dict[str, Any]:
        """The reply to a validated request (thread-safe: one inference at a time)."""
        chunk_request = self._chunk_request(request)
        with self._lock:
            t0 = time.perf_counter()
            actions = self.policy.plan(chunk_request)
            infer_ms = 1e3 * (time.perf_counter() - t0)
        return {
            "actions": np.asarray(actions, dtype=np.float32),
            "server_timing": {"infer_ms": infer_ms},
        }

    def _chunk_request(self, request: protocol.ServeRequest) -> ChunkRequest:
        noise = generator = None
        if request.noise is not None:
            ref = self._noise_like
            noise = torch.from_numpy(request.noise).to(dtype=ref.dtype, device=ref.device)
        elif request.seed is not None:
            generator = torch.Generator().manual_seed(request.seed)
        return ChunkRequest(
            request.observation,
            request.prompt,
            request.guidance,
            request.num_steps,
            noise=noise,
            generator=generator,
            prefix=request.prefix,
            inference_delay=request.inference_delay,
            execution_horizon=request.execution_horizon,
        )

    def warmup(self) -> float:
        """One unguided chunk on a blank observation (loads lazy parts such as the text
        encoder, so the first client does not time out); returns the seconds it took."""
        n = self.config.image_size
        blank = np.zeros((n, n, 3), np.uint8)
        obs = {
            "exterior_image": blank,
            "wrist_image": blank.copy(),
            "joint_position": np.zeros(7),
            "gripper_position": np.zeros(1),
        }
        t0 = time.perf_counter()
        self.infer(protocol.ServeRequest(obs, "warm up"))
        return time.perf_counter() - t0

    # ------------------------------------------------------------------ websocket
    def process_request(self, connection: ServerConnection, request: Request) -> Response | None:
        """``/healthz`` -> 200; without the right ``Authorization: Api-Key`` -> 401."""
        if request.path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        key = self.config.api_key
        if key is None:
            return None
        given = request.headers.get("Authorization", "")
        if hmac.compare_digest(given.encode(), f"Api-Key {key}".encode()):
            return None
        logger.warning("refused %s: missing or wrong API key", connection.remote_address)
        return connection.respond(
            http.HTTPStatus.UNAUTHORIZED,
            "missing or wrong API key: send the header 'Authorization: Api-Key <key>' "
            "(openpi_client: WebsocketClientPolicy(host, port, api_key=KEY))\n",
        )

    async def handler(self, ws: ServerConnection) -> None:
        """One client: metadata, then request -> reply until it leaves or errs."""
        peer = ws.remote_address
        logger.info("connection from %s opened", peer)
        try:
            await ws.send(protocol.packb(self.metadata()))
            await self._serve_client(ws)
        except ConnectionClosed as exc:
            logger.info("connection from %s closed (%s)", peer, exc)

    async def _serve_client(self, ws: ServerConnection) -> None:
        loop = asyncio.get_running_loop()
        prev_total_ms: float | None = None
        while True:
            message = await ws.recv()
            start = time.perf_counter()
            try:  # decoding too runs off the event loop (a hostile 4 MB message takes a second)
                reply = await loop.run_in_executor(self._executor, self._reply, message)
            except protocol.RequestError as exc:
                return await self._refuse(ws, exc)
            except Exception:
                logger.exception("inference failed for %s", ws.remote_address)
                return await self._internal_error(ws, traceback.format_exc())
            if prev_total_ms is not None:
                reply["server_timing"]["prev_total_ms"] = prev_total_ms
            await ws.send(protocol.packb(reply))
            prev_total_ms = 1e3 * (time.perf_counter() - start)

    def _reply(self, message: Any) -> dict[str, Any]:
        """Validate and answer one message (on the inference thread: one hop per request)."""
        return self.infer(protocol.parse_request(message, self.layout, self.config.image_size))

    async def _refuse(self, ws: ServerConnection, exc: protocol.RequestError) -> None:
        logger.warning("bad request from %s: %s", ws.remote_address, exc)
        await ws.send(f"bad request: {exc}")
        await ws.close(CloseCode.POLICY_VIOLATION, "bad request (see the previous text frame)")

    async def _internal_error(self, ws: ServerConnection, trace: str) -> None:
        await ws.send(trace)
        await ws.close(
            CloseCode.INTERNAL_ERROR,
            "Internal server error. Traceback included in previous frame.",
        )

    async def serve(
        self, ready: Callable[[int], None] | None = None, stop: asyncio.Event | None = None
    ) -> None:
        """Listen until ``stop`` is set (forever if None); ``ready(port)`` once bound."""
        cfg = self.config
        try:
            server_cm = serve(
                self.handler,
                cfg.host,
                cfg.port,
                compression=None,
                max_size=cfg.max_message_bytes,
                process_request=self.process_request,
            )
            async with server_cm as server:
                self.port = int(next(iter(server.sockets)).getsockname()[1])
                logger.info(
                    "serving %s on ws://%s:%d (%s)",
                    self.spec or "a policy",
                    cfg.host,
                    self.port,
                    "API key required" if cfg.api_key else "no API key",
                )
                if ready is not None:
                    ready(self.port)
                await (stop.wait() if stop is not None else server.serve_forever())
        finally:
            self._executor.shutdown(wait=False, cancel_futures=True)


def _noise_reference(policy: ChunkPolicy) -> torch.Tensor:
    """A tensor of the dtype and device the policy's own noise has (client noise is cast)."""
    sample_noise = getattr(policy, "sample_noise", None)
    if sample_noise is None:
        return torch.empty(0)
    with torch.random.fork_rng(devices=[]):  # leave the caller's random stream alone
        return sample_noise()[:0]


def bind_error(exc: OSError, config: ServeConfig) -> ConfigError:
    """A clear message for a port that cannot be bound."""
    return ConfigError(
        f"cannot listen on {config.host}:{config.port} ({exc.strerror or exc}); another "
        "server may hold the port: stop it or pass --port N"
    )


class ServerThread:
    """A :class:`PolicyServer` on its own event loop in a daemon thread (tests, benchmarks).

    ``with ServerThread(server) as st: ... st.port`` -- port 0 in the config picks a free one.
    """

    def __init__(self, server: PolicyServer) -> None:
        self.server = server
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread = threading.Thread(target=self._run, name="assistron-serve", daemon=True)

    @property
    def port(self) -> int:
        assert self.server.port is not None, "the server is not started"
        return self.server.port

    @property
    def url(self) -> str:
        return f"ws://{self.server.config.host}:{self.port}"

    def start(self, timeout_s: float = 30.0) -> ServerThread:
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise RuntimeError(f"the policy server did not start within {timeout_s} s")
        if self._error is not None:
            raise self._error
        return self

    def _run(self) -> None:
        async def main() -> None:
            self._loop, self._stop = asyncio.get_running_loop(), asyncio.Event()
            await self.server.serve(ready=lambda _: self._ready.set(), stop=self._stop)

        try:
            asyncio.run(main())
        except BaseException as exc:  # reported by start()
            self._error = exc
            self._ready.set()

    def stop(self, timeout_s: float = 10.0) -> None:
        """Close every connection (1001 going away) and the listening socket."""
        if self._thread.ident is None:  # never started
            return
        if self._loop is not None and self._stop is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout_s)

    def __enter__(self) -> ServerThread:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
