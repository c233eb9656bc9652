"""``ws://HOST:PORT``: a :class:`~assistron.core.interfaces.ChunkPolicy` on a remote policy server.

:class:`RemotePolicy` speaks openpi's websocket protocol to ``assistron serve`` (guidance,
initial noise and Euler steps ride in the ``assistron/...`` request keys) or to a plain openpi
server (unguided only). It connects on first use; the layout comes from the server's metadata.
A slow server (no reply within ``timeout_s``), a dead one or a dropped connection raises
:class:`~assistron.errors.PolicyUnavailableError` (the loop holds the arm); the next call
reconnects after a backoff (0.2 s doubling to 2 s, reset by a good reply). Spec:
``ws://HOST:PORT[?timeout=SECONDS][&action_space=NAME][&speed=F]``; the API key comes from the
``api_key`` option or ``ASSISTRON_API_KEY`` (never the URL). Units: an Assistron server's chunks
are robot units already (a contradicting ``?action_space=`` is refused); a plain openpi server's
need ``?action_space=droid`` or ``joint_velocity`` (and ``?speed=``), else they are refused.
Why: ``docs/decisions.md``.
"""

from __future__ import annotations

import http.client
import logging
import math
import os
import subprocess
import time
from dataclasses import dataclass, fields
from typing import Any
from urllib.parse import parse_qsl, urlsplit, urlunsplit

import numpy as np
import torch
from websockets.exceptions import ConnectionClosed, InvalidStatus, WebSocketException
from websockets.protocol import State
from websockets.sync.client import ClientConnection, connect

from assistron.core.action_space import check_speed, check_unit, get_action_space, to_robot_units
from assistron.core.interfaces import ActionLayout, ChunkRequest
from assistron.errors import ConfigError, PolicyOutputError, PolicyUnavailableError
from assistron.policies.base import check_actions
from assistron.policies.registry import register_backend
from assistron.policies.remote import protocol
from assistron.util.options import parse_options

logger = logging.getLogger(__name__)

DEFAULT_TIMEOUT_S = 1.0
MIN_BACKOFF_S = 0.2
MAX_BACKOFF_S = 2.0
API_KEY_ENV = "ASSISTRON_API_KEY"


class RemoteRequestError(PolicyOutputError):
    """The server refused a request (bad request) or failed on it (its traceback's last line)."""


class RemotePolicy:
    """A policy served over openpi's websocket protocol (see the module docstring).

    Not thread-safe: one control loop per instance.
    """

    def __init__(
        self,
        url: str,
        timeout_s: float | None = None,
        api_key: str | None = None,
        max_message_mb: float = 16.0,
        action_space: str | None = None,
        speed: float | None = None,
    ) -> None:
        spec = parse_spec(url)
        self.url = spec.url
        timeout = timeout_s if timeout_s is not None else spec.timeout
        self.timeout_s = DEFAULT_TIMEOUT_S if timeout is None else float(timeout)
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ConfigError(f"the remote policy timeout must be > 0 seconds; got {timeout}")
        self.action_space = _one("action_space", action_space, spec.action_space)
        self.speed = _one("speed", speed, spec.speed)
        if self.action_space is not None:
            get_action_space(self.action_space)
        if self.speed is not None:
            self.speed = check_speed(self.speed)
        self.api_key = api_key if api_key is not None else os.environ.get(API_KEY_ENV) or None
        self.max_message_bytes = int(max_message_mb * 2**20)
        self._ws: ClientConnection | None = None
        self._metadata: dict[str, Any] | None = None
        self._layout: ActionLayout | None = None
        self._retry_at = 0.0
        self._backoff = MIN_BACKOFF_S
        self._last_error = ""
        self.last_server_timing: dict[str, Any] | None = None
        """The last reply's ``server_timing`` (``infer_ms``: inference time on the server)."""

    def __repr__(self) -> str:
        return f"RemotePolicy({self.url!r}, timeout_s={self.timeout_s})"

    # ------------------------------------------------------------------ metadata
    @property
    def layout(self) -> ActionLayout:
        """The served policy's layout (connects on first access)."""
        if self._layout is None:
            self._connection(time.monotonic() + self.timeout_s)
        assert self._layout is not None
        return self._layout

    @property
    def metadata(self) -> dict[str, Any]:
        """What the server sent on connect (connects on first access)."""
        if self._metadata is None:
            self._connection(time.monotonic() + self.timeout_s)
        assert self._metadata is not None
        return self._metadata

    @property
    def is_assistron(self) -> bool:
        """True for ``assistron serve`` (guidance, noise); False for a plain openpi server."""
        return self.metadata.get("server") == "assistron"

    # ------------------------------------------------------------------ inference
    def plan(self, request: ChunkRequest) -> np.ndarray:
        """``(horizon, executed_dims)`` float64 actions from the server, within ``timeout_s``."""
        deadline = time.monotonic() + self.timeout_s
        ws = self._connection(deadline)
        message = protocol.packb(self._encode(request))
        reply = self._round_trip(ws, message, deadline)
        actions = self._decode(reply)
        self._backoff = MIN_BACKOFF_S
        return actions

    def _encode(self, request: ChunkRequest) -> dict[str, Any]:
        msg = protocol.encode_observation(request.observation, request.prompt)
        if not self.is_assistron:
            if request.guidance is not None:
                raise RemoteRequestError(
                    f"{self.url} is a plain openpi server and cannot apply the user's command; "
                    "serve the policy with `assistron serve` for shared autonomy"
                )
            return msg
        msg[protocol.NUM_STEPS] = int(request.num_steps)
        noise = request.noise
        if noise is None and request.generator is not None:
            lay = self.layout
            noise = torch.randn((lay.horizon, lay.action_dim), generator=request.generator)
        if noise is not None:
            msg[protocol.NOISE] = np.asarray(
                torch.as_tensor(noise).detach().cpu(), dtype=np.float32
            )
        if request.guidance is not None:
            msg.update(protocol.encode_guidance(request.guidance))
        msg.update(protocol.encode_prefix(request))  # real-time chunking (asynchronous execution)
        return msg

    def _round_trip(self, ws: ClientConnection, message: bytes, deadline: float) -> Any:
        try:
            ws.send(message)
            reply = ws.recv(timeout=deadline - time.monotonic())
        except TimeoutError:
            self._fail(f"no reply within {self.timeout_s:g} s (server slow or hung)")
        except (ConnectionClosed, OSError) as exc:
            self._fail(f"connection lost ({exc})")
        if isinstance(reply, str):
            self._drop()
            raise RemoteRequestError(f"policy server {self.url}: {_error_summary(reply)}")
        return reply

    def _decode(self, reply: bytes) -> np.ndarray:
        actions = check_actions(self._reply_actions(reply), self.layout)
        if self.is_assistron:
            return actions  # robot units already: the server converted them
        lay = self.layout
        return check_actions(to_robot_units(actions, lay.action_space, lay.speed), lay)

    def _reply_actions(self, reply: bytes) -> np.ndarray:
        try:
            obj = protocol.unpackb(reply)
        except protocol.RequestError as exc:
            raise PolicyOutputError(f"policy server {self.url} sent an unreadable reply") from exc
        actions = obj.get("actions") if isinstance(obj, dict) else None
        timing = obj.get("server_timing") if isinstance(obj, dict) else None
        self.last_server_timing = timing if isinstance(timing, dict) else None
        if not isinstance(actions, np.ndarray) or actions.dtype.kind not in "fiu":
            raise PolicyOutputError(
                f"policy server {self.url} replied without a numeric 'actions' array"
            )
        return actions.astype(np.float64)

    # ------------------------------------------------------------------ connection
    def _connection(self, deadline: float) -> ClientConnection:
        if self._ws is not None and self._ws.state is State.OPEN:
            return self._ws
        self._drop()  # closed by the server since the last call: reconnect at once
        now = time.monotonic()
        if now < self._retry_at:
            raise PolicyUnavailableError(
                f"policy server {self.url} unavailable ({self._last_error}); holding still, "
                f"next try in {self._retry_at - now:.1f} s"
            )
        self._ws = self._open(deadline)
        return self._ws

    def _open(self, deadline: float) -> ClientConnection:
        key = self.api_key
        headers = {"Authorization": f"Api-Key {key}"} if key else None
        try:
            ws = connect(
                self.url,
                compression=None,
                max_size=self.max_message_bytes,
                proxy=None,
                additional_headers=headers,
                open_timeout=max(deadline - time.monotonic(), 0.01),
                close_timeout=0.2,
                legacy=True,
            )
        except InvalidStatus as exc:
            self._fail(_status_message(exc))
        except (TimeoutError, OSError, WebSocketException) as exc:
            self._fail(f"cannot connect: {exc or type(exc).__name__}")
        try:
            self._accept_metadata(protocol.unpackb(ws.recv(timeout=deadline - time.monotonic())))
        except (TimeoutError, ConnectionClosed, OSError, protocol.RequestError) as exc:
            ws.close()
            self._fail(f"no metadata after connecting ({exc or type(exc).__name__})")
        except BaseException:
            ws.close()
            raise
        logger.info("connected to policy server %s (%s)", self.url, self._metadata.get("policy"))
        return ws

    def _accept_metadata(self, metadata: Any) -> None:
        if not isinstance(metadata, dict):
            raise protocol.RequestError("the server's metadata is not a dict")
        layout = _layout_from(metadata)
        if metadata.get("server") == "assistron":
            self._check_units(layout)
        else:
            layout = self._plain_openpi_layout(layout)
        if self._layout is not None and layout != self._layout:
            raise PolicyOutputError(
                f"policy server {self.url} now serves layout {layout}, not {self._layout} as "
                "when this run started; restart the run"
            )
        self._metadata, self._layout = metadata, layout

    def _check_units(self, layout: ActionLayout) -> None:
        """An Assistron server converts its model's actions itself: an ``?action_space=`` or
        ``?speed=`` here can only agree with its layout (else ConfigError, nothing converted)."""
        for name, mine, theirs in (
            ("action_space", self.action_space, layout.action_space),
            ("speed", self.speed, layout.speed),
        ):
            if mine is not None and mine != theirs:
                raise ConfigError(
                    f"{self.url} is an Assistron server whose model speaks {name}="
                    f"{theirs!r} and which sends robot units (rad/s) already; drop "
                    f"?{name}={mine} from the URL (set it where the policy is served: "
                    "assistron serve --policy 'lerobot:DIR?action_space=...&speed=...')"
                )

    def _plain_openpi_layout(self, layout: ActionLayout) -> ActionLayout:
        """A plain openpi server does not say its actions' unit: the URL must."""
        if self.action_space is None:
            raise ConfigError(
                f"{self.url} is a plain openpi server (its metadata names no action space), so "
                "the unit of its actions is unknown: pass ws://HOST:PORT?action_space=droid for "
                "openpi's pi05_droid (serve_policy --env DROID; 1.0 = 3 rad/s), or "
                "?action_space=joint_velocity if it sends rad/s"
            )
        speed = 1.0 if self.speed is None else self.speed
        return ActionLayout(
            layout.horizon,
            layout.action_dim,
            layout.executed_dims,
            layout.fps,
            action_space=self.action_space,
            speed=speed,
        )

    def _fail(self, reason: str) -> None:
        """Drop the connection, back off, and raise PolicyUnavailableError."""
        self._drop()
        self._last_error = reason
        self._retry_at = time.monotonic() + self._backoff
        self._backoff = min(2 * self._backoff, MAX_BACKOFF_S)
        logger.warning("policy server %s: %s", self.url, reason)
        raise PolicyUnavailableError(f"policy server {self.url}: {reason}; holding still")

    def _drop(self) -> None:
        ws, self._ws = self._ws, None
        if ws is not None:
            ws.close()

    def close(self) -> None:
        """Close the connection (a later call reconnects)."""
        self._drop()

    def __enter__(self) -> RemotePolicy:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def healthy(port: int, host: str = "127.0.0.1", timeout_s: float = 1.0) -> bool:
    """Whether an ``assistron serve`` answers ``GET /healthz`` with 200 (no API key needed)."""
    try:
        conn = http.client.HTTPConnection(host, port, timeout=timeout_s)
        conn.request("GET", "/healthz")
        return conn.getresponse().status == 200
    except OSError:
        return False


def wait_healthy(
    port: int,
    host: str = "127.0.0.1",
    timeout_s: float = 60.0,
    proc: subprocess.Popen | None = None,
    poll_s: float = 0.2,
) -> None:
    """Poll ``/healthz`` until the server answers; raise if ``proc`` (the server process, when
    known) exits first or nothing answers within ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"assistron serve exited with {proc.returncode}")
        if healthy(port, host):
            return
        time.sleep(poll_s)
    raise TimeoutError(f"no server answered /healthz on {host}:{port} within {timeout_s} s")


@dataclass(frozen=True)
class RemoteOptions:
    """What ``ws://HOST:PORT?...`` accepts: ``timeout`` (seconds a plan may take),
    ``action_space`` (a plain openpi server's unit: droid | joint_velocity) and ``speed``."""

    timeout: float | None = None
    action_space: str | None = None
    speed: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "speed", check_unit(self.action_space, self.speed))


URL_OPTIONS = tuple(f.name for f in fields(RemoteOptions))


@dataclass(frozen=True)
class RemoteSpec:
    """A parsed ``ws://`` spec: the URL without its query, and the options it gave."""

    url: str
    timeout: float | None = None
    action_space: str | None = None
    speed: float | None = None


def parse_spec(url: str) -> RemoteSpec:
    """``ws://HOST:PORT[/PATH][?timeout=S&action_space=NAME&speed=F]`` -> :class:`RemoteSpec`
    (unknown options and bad values are ConfigErrors naming the known ones)."""
    parts = urlsplit(str(url))
    if parts.scheme not in ("ws", "wss") or not parts.hostname:
        raise ConfigError(f"a remote policy spec is ws://HOST:PORT or wss://HOST:PORT; got {url!r}")
    try:
        parts.port  # noqa: B018  (raises on a bad port)
        query = dict(parse_qsl(parts.query, strict_parsing=bool(parts.query)))
    except ValueError as exc:
        raise ConfigError(f"bad remote policy URL {url!r}: {exc}") from exc
    opts = parse_options(RemoteOptions, query, f"option of {url!r}")
    bare = urlunsplit((parts.scheme, parts.netloc, parts.path, "", ""))
    return RemoteSpec(bare, opts.timeout, opts.action_space, opts.speed)


def parse_url(url: str) -> tuple[str, float | None]:
    """``ws://HOST:PORT[/PATH][?options]`` -> (URL without the query, timeout or None)."""
    spec = parse_spec(url)
    return spec.url, spec.timeout


def _one(name: str, given: Any, in_url: Any) -> Any:
    if given is not None and in_url is not None and given != in_url:
        raise ConfigError(f"{name} is given both in the URL and as an option; give it once")
    return given if given is not None else in_url


def _layout_from(metadata: dict[str, Any]) -> ActionLayout:
    """The metadata's layout; a plain openpi server (no layout) serves DROID's 15 x 8 chunks."""
    if metadata.get("server") != "assistron":
        return ActionLayout()
    try:
        return ActionLayout(**metadata["layout"])
    except (KeyError, TypeError, ValueError) as exc:
        raise protocol.RequestError(f"bad layout in the server's metadata ({exc})") from exc


def _status_message(exc: InvalidStatus) -> str:
    code = exc.response.status_code
    if code == 401:
        return (
            f"refused the API key (HTTP 401); pass the server's key with {API_KEY_ENV}=KEY "
            "or api_key="
        )
    return f"refused the connection (HTTP {code})"


def _error_summary(text: str) -> str:
    """A server's error frame in one line: a bad request as is, a traceback's last line."""
    lines = [line for line in text.strip().splitlines() if line.strip()]
    if not lines:
        return "error frame without text"
    if text.startswith("bad request"):
        return lines[0]
    logger.warning("policy server error:\n%s", text)
    return f"server error: {lines[-1]}"


@register_backend("remote")
def load_backend(target: str | None = None, **options: Any) -> RemotePolicy:
    """``ws://HOST:PORT[?timeout=S&action_space=NAME&speed=F]``: options ``timeout_s``,
    ``api_key``, ``max_message_mb``, ``action_space``, ``speed``."""
    if target is None:
        raise ConfigError("a remote policy needs a URL: --policy ws://HOST:PORT")
    known = {"timeout_s", "api_key", "max_message_mb", "action_space", "speed"}
    unknown = sorted(set(options) - known)
    if unknown:
        raise ConfigError(
            f"unknown remote policy option {unknown[0]!r}; use {', '.join(sorted(known))}"
        )
    return RemotePolicy(target, **options)
