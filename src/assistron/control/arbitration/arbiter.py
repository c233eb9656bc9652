"""The arbiter: :class:`Arbiter` applies the rules (:mod:`assistron.control.arbitration.rules`)
once a
step as Algorithm 1's state machine, with its config, inputs and decision (the package
docstring has the semantics)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from assistron.control.arbitration import rules
from assistron.core.interfaces import Mode
from assistron.errors import ConfigError


@dataclass(frozen=True)
class ArbitrationConfig:
    """Thresholds of Eq. auto_trigger and policy switches.

    ``tau_it``: interaction-probability threshold (paper: 0.5). ``eps``: gripper discrepancy
    threshold on the 0..1 scale (see module docstring for why 0.5). ``gripper_hold``: what the
    gripper executes outside ASSIST: ``"last_command"`` (default) or ``"state"`` (literal
    ``ã_grip <- q_grip``). ``voice_timeout_steps``: after the talk button is released, how many
    steps to wait (holding still) for the transcript before resuming with the old prompt.
    """

    tau_it: float = 0.5
    eps: float = 0.5
    gripper_hold: Literal["last_command", "state"] = "last_command"
    voice_timeout_steps: int = 45  # 3 s at 15 Hz
    # Timers of the authors' code (0 and 0 = Algorithm 1 as the paper writes it): stay in ASSIST
    # this many steps after the user's last input before returning to AUTO, and after returning
    # to AUTO allow no automatic handover (I_ia) for this many steps. Default on, at the
    # authors' 1 s / 2 s (15 Hz), chosen from the data (docs/experiments.md, "Arbitration
    # timers"): with them, 17 simulated users reached 70.6% vs 36.5% partial success (paired
    # Wilcoxon p = 0.001) with 2.5 instead of 15.2 mode switches per minute.
    assist_hold_steps: int = round(rules.ASSIST_HOLD_S * 15)
    handover_cooldown_steps: int = round(rules.HANDOVER_COOLDOWN_S * 15)
    # ``agree`` (not the default): the hold also ends early, when the detector sees no
    # interaction and the prior's own chunk goes the way the person last pushed
    # (:func:`hold_released`; the loop then evaluates both on the hold's steps).
    assist_hold_rule: Literal["timer", "agree", "until_agree", "contact", "backoff"] = "timer"
    agree_min_cos: float = 0.5
    # the longest a hold rule other than ``timer`` keeps ASSIST after the person's last input
    assist_hold_max_steps: int = round(10.0 * 15)
    # hysteresis: once in ASSIST, the detector's interaction lasts while p_it > this (None:
    # tau_it, no hysteresis); the handover itself needs p_it > tau_it
    tau_it_release: float | None = None
    # beyond the paper (None: off): hand over also after this many AUTO steps in a row with
    # the VLA's gripper intent unresolved and no detector handover (:func:`intent_unresolved`)
    intent_handover_steps: int | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tau_it) and 0.0 <= self.tau_it < 1.0):
            raise ConfigError(f"tau_it must be in [0, 1), got {self.tau_it}")
        if not (math.isfinite(self.eps) and 0.0 <= self.eps < 1.0):
            raise ConfigError(f"eps must be in [0, 1), got {self.eps}")
        if self.gripper_hold not in ("last_command", "state"):
            raise ConfigError(
                f"gripper_hold must be 'last_command' or 'state', got {self.gripper_hold!r}"
            )
        if self.assist_hold_rule not in rules.HOLD_RULES:
            raise ConfigError(
                f"assist_hold_rule must be one of {', '.join(rules.HOLD_RULES)}, got "
                f"{self.assist_hold_rule!r}"
            )
        if not (math.isfinite(self.agree_min_cos) and -1.0 <= self.agree_min_cos <= 1.0):
            raise ConfigError(f"agree_min_cos must lie in [-1, 1], got {self.agree_min_cos}")
        if self.tau_it_release is not None and not (
            math.isfinite(self.tau_it_release) and 0.0 <= self.tau_it_release <= self.tau_it
        ):
            raise ConfigError(
                f"tau_it_release must lie in [0, tau_it = {self.tau_it}], got {self.tau_it_release}"
            )
        n = self.intent_handover_steps
        if n is not None and int(n) < 1:
            raise ConfigError(f"intent_handover_steps must be >= 1 (or None: off), got {n}")
        names = ("voice_timeout_steps", "assist_hold_steps", "handover_cooldown_steps")
        for name in (*names, "assist_hold_max_steps"):
            if int(getattr(self, name)) < 0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")


def _finite_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ValueError(f"{name} must be a real number, got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


@dataclass(frozen=True)
class ArbitrationInputs:
    """Signals of one control step.

    ``p_it``: detector confidence in [0, 1], or None when it was not evaluated this step (the
    loop skips the detector when it cannot change the mode; ``I_ia = 0`` then). ``q_grip``:
    measured gripper state (0 open .. 1 closed). ``user_command``: the user's continuous
    command ``u`` (twist or joint velocity), or None. ``user_gripper``: a button event this step
    (A -> 1.0, B -> 0.0) or None. ``talk_button``: push-to-talk held. ``estop``: e-stop pressed
    (latches). ``vla_grip_intent``: last-step gripper value of a new ``pi_vla`` chunk produced
    since the previous step, or None. ``transcript``: the
    transcription of the last recording, when it becomes available. ``prior_qd``: the
    prior's unguided joint velocity on this step (only the ``agree`` hold reads it).
    """

    p_it: float | None
    q_grip: float
    user_command: np.ndarray | None = None
    user_gripper: float | None = None
    talk_button: bool = False
    estop: bool = False
    vla_grip_intent: float | None = None
    transcript: str | None = None
    prior_qd: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.p_it is not None:
            p_it = _finite_float("p_it", self.p_it)
            if not 0.0 <= p_it <= 1.0:
                raise ValueError(f"p_it must be in [0, 1] (or None: not evaluated), got {p_it}")
        _finite_float("q_grip", self.q_grip)
        if self.user_command is not None:
            u = np.asarray(self.user_command)
            if u.dtype.kind not in "fiu" or u.ndim != 1:
                raise ValueError(
                    f"user_command must be a 1-D real array, got dtype {u.dtype} shape {u.shape}"
                )
            if not np.all(np.isfinite(u)):
                raise ValueError("user_command must be finite")
        if self.user_gripper is not None and _finite_float(
            "user_gripper", self.user_gripper
        ) not in (0.0, 1.0):
            raise ValueError(f"user_gripper must be None, 0.0 or 1.0, got {self.user_gripper}")
        if self.vla_grip_intent is not None:
            _finite_float("vla_grip_intent", self.vla_grip_intent)
        if self.prior_qd is not None:
            q = np.asarray(self.prior_qd)
            if q.dtype.kind not in "fiu" or q.ndim != 1 or not np.all(np.isfinite(q)):
                raise ValueError("prior_qd must be a finite 1-D real array (or None)")
        if self.transcript is not None and not isinstance(self.transcript, str):
            raise ValueError(f"transcript must be a str or None, got {type(self.transcript)}")


@dataclass(frozen=True)
class ArbitrationDecision:
    """What to execute this step. ``query_vla`` (AUTO), ``use_shared`` (ASSIST) and ``hold``
    (VOICE/STOP: zero velocity) are mutually exclusive; ``gripper_command`` is always set."""

    mode: Mode
    i_ia: bool
    i_user: bool
    i_int: bool
    delta_grip: float
    cached_grip: float
    gripper_command: float
    query_vla: bool
    use_shared: bool
    hold: bool
    record_audio: bool
    prompt: str
    prompt_changed: bool
    reason: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable view for per-step episode logs."""
        return {
            "mode": self.mode.value,
            "i_ia": self.i_ia,
            "i_user": self.i_user,
            "i_int": self.i_int,
            "delta_grip": self.delta_grip,
            "cached_grip": self.cached_grip,
            "gripper_command": self.gripper_command,
            "query_vla": self.query_vla,
            "use_shared": self.use_shared,
            "hold": self.hold,
            "record_audio": self.record_audio,
            "prompt": self.prompt,
            "prompt_changed": self.prompt_changed,
            "reason": self.reason,
        }


class Arbiter:
    """Stateful wrapper around :func:`intervention_indicator` (Algorithm 1, one call per step).

    State: the cached VLA gripper intent (initially 0, as in InitializeSharedState), the held
    gripper command, the prompt in force, the e-stop latch and the voice-recording phase.
    """

    def __init__(self, config: ArbitrationConfig | None = None, prompt: str = "") -> None:
        self.config = config or ArbitrationConfig()
        self.prompt = prompt
        self.cached_grip = 0.0
        self.mode = Mode.AUTO
        self._held_grip: float | None = None
        # Did the previous decision query pi_vla? The loop starts in AUTO, so a chunk produced
        # before the first step is pi_vla's.
        self._queried_vla = True
        self._estop = False
        self._awaiting_transcript = False
        self._voice_wait = 0
        self._since_user = 10**9  # steps since the user's last input
        self._since_exit = 10**9  # steps since the last ASSIST -> AUTO
        self._last_user_qd: np.ndarray | None = None  # the person's last non-zero command
        self._handed_over = False  # the ASSIST in force began with the detector's handover
        self._grip_at_entry = 0.0  # the gripper state when that ASSIST began
        self._retakes = 0  # retakes in a row (the backoff hold)
        self._unresolved = 0  # steps in a row with the VLA's gripper intent unresolved
        self._intent_fired = False  # this step's handover is the intent's (not the detector's)
        self._intent_assist: int | None = None  # steps into the ASSIST the intent began

    @property
    def estopped(self) -> bool:
        return self._estop

    def cache_after(self, vla_grip_intent: float | None) -> float:
        """The cached gripper intent :meth:`step` will use if given ``vla_grip_intent``.

        Lets a caller skip the detector when ``|cache - q_grip| <= eps`` (then ``I_ia = 0``
        whatever ``p_it`` is).
        """
        if vla_grip_intent is not None and self._queried_vla:
            return float(vla_grip_intent)
        return self.cached_grip

    def reset(self) -> None:
        """Clear the e-stop latch (deliberate operator action). The cache and prompt are kept;
        a chunk arriving on the first step after the reset predates the stop and is ignored."""
        self._estop = False
        self._awaiting_transcript = False
        self._voice_wait = 0
        self._queried_vla = False
        self.mode = Mode.AUTO

    def _timers(self, ind: tuple[bool, bool, bool], active: bool) -> tuple[bool, bool, bool]:
        """Apply the handover cooldown to ``I_ia`` (only outside ASSIST) and count the steps
        since the user's last input (for the ASSIST hold)."""
        self._since_user = 0 if active else self._since_user + 1
        self._since_exit += 1
        i_ia, i_user, _ = ind
        self._intent_fired = self._intent_due(i_user) and not i_ia
        i_ia = i_ia or self._intent_fired
        if i_ia and self.mode is not Mode.ASSIST:
            i_ia = self._since_exit > self.config.handover_cooldown_steps
        return i_ia, i_user, i_ia or i_user

    def _intent_due(self, i_user: bool) -> bool:
        """The intent handover (``intent_handover_steps``) is due: AUTO has waited that long
        on an unresolved gripper intent; it lasts, in the ASSIST it started, while the intent
        is unresolved, at most ``assist_hold_max_steps`` after its start or the last input."""
        cfg, n = self.config, self.config.intent_handover_steps
        if n is None or i_user or self._unresolved < n:
            return False
        if self.mode is Mode.AUTO:
            return True
        started = self._intent_assist
        cap = cfg.assist_hold_max_steps
        return (
            self.mode is Mode.ASSIST
            and started is not None
            and min(self._since_user, started) <= cap
        )

    def in_hold(self, user_active: bool) -> bool:
        """Whether this step, with the user active or not, falls in the ASSIST hold (the loop
        evaluates the hold rule's inputs only then)."""
        since = 0 if user_active else self._since_user + 1
        cfg = self.config
        last = cfg.assist_hold_max_steps if self.holds_past_timer() else self.timer_steps()
        return self.mode is Mode.ASSIST and 0 < since <= last

    def timer_steps(self) -> int:
        """The timer hold's length now: ``assist_hold_steps``, or the ``backoff`` rule's."""
        cfg = self.config
        if cfg.assist_hold_rule != "backoff":
            return cfg.assist_hold_steps
        return rules.backoff_hold_steps(
            cfg.assist_hold_steps, self._retakes, cfg.assist_hold_max_steps
        )

    def _count_retakes(self, mode: Mode, i_user: bool, prompt_changed: bool) -> None:
        """The ``backoff`` hold's count: a takeover within ``RETAKE_S`` of an ASSIST exit adds
        one; AUTO driving that long untouched, or a new prompt, clears it."""
        window = round(rules.RETAKE_S * 15)
        auto_drove = self.mode is Mode.AUTO and mode is Mode.AUTO and self._since_exit > window
        if prompt_changed or auto_drove:
            self._retakes = 0
        elif self.mode is Mode.AUTO and mode is Mode.ASSIST and i_user:
            self._retakes += self._since_exit <= window

    def _holds_assist(self, s: ArbitrationInputs | None = None) -> bool:
        """Stay in ASSIST after the user let go, as ``assist_hold_rule`` says (HOLD_RULES)."""
        cfg = self.config
        if self.mode is not Mode.ASSIST:
            return False
        rule, timer = cfg.assist_hold_rule, self._since_user <= self.timer_steps()
        capped = self._since_user <= cfg.assist_hold_max_steps
        if rule in rules.CLOCK_HOLDS or s is None or (rule == "contact" and not self._handed_over):
            return timer
        if rule == "contact":
            return capped and not rules.contact_over(
                self._grip_at_entry, s.q_grip, s.p_it, cfg.tau_it
            )
        agree = rules.hold_released(
            s.p_it, s.prior_qd, self._last_user_qd, cfg.tau_it, cfg.agree_min_cos
        )
        return (timer if rule == "agree" else capped) and not agree

    def holds_past_timer(self) -> bool:
        """Whether the hold rule may keep ASSIST beyond ``assist_hold_steps`` (the loop then
        feeds it the detector and the prior's chunk on every hold step, not only the timer's)."""
        return self.config.assist_hold_rule in ("until_agree", "contact")

    def _decide(
        self,
        mode: Mode,
        ind: tuple[bool, bool, bool],
        delta: float,
        grip: float,
        reason: str,
        record_audio: bool = False,
        prompt_changed: bool = False,
    ) -> ArbitrationDecision:
        self._count_retakes(mode, ind[1], prompt_changed)
        if mode is not Mode.ASSIST:
            self._intent_assist = None
        elif self.mode is not Mode.ASSIST:
            self._intent_assist = 0 if self._intent_fired else None
        elif self._intent_assist is not None:
            self._intent_assist += 1
        if self.mode is Mode.ASSIST and mode is Mode.AUTO:
            self._since_exit = 0
        if self.mode is not Mode.ASSIST and mode is Mode.ASSIST:
            self._handed_over = ind[0] and not ind[1]
            self._grip_at_entry = float(self._held_grip if self._held_grip is not None else 0.0)
        self.mode = mode
        self._held_grip = grip
        self._queried_vla = mode is Mode.AUTO
        return ArbitrationDecision(
            mode=mode,
            i_ia=ind[0],
            i_user=ind[1],
            i_int=ind[2],
            delta_grip=delta,
            cached_grip=self.cached_grip,
            gripper_command=grip,
            query_vla=mode is Mode.AUTO,
            use_shared=mode is Mode.ASSIST,
            hold=mode in (Mode.VOICE, Mode.STOP),
            record_audio=record_audio,
            prompt=self.prompt,
            prompt_changed=prompt_changed,
            reason=reason,
        )

    def step(self, s: ArbitrationInputs) -> ArbitrationDecision:
        """One iteration of Algorithm 1's loop, plus VOICE, STOP and the optional timers."""
        cfg = self.config
        notes: list[str] = []
        if self._held_grip is None:
            self._held_grip = float(s.q_grip)
        hold_grip = self._held_grip if cfg.gripper_hold == "last_command" else float(s.q_grip)

        # Cache refresh: only chunks of pi_vla queried in AUTO (the else-branch of Algorithm 1).
        if s.vla_grip_intent is not None:
            if self._queried_vla:
                self.cached_grip = float(s.vla_grip_intent)
            else:
                notes.append(f"VLA intent ignored (previous mode {self.mode.value})")

        delta = self.cached_grip - float(s.q_grip)
        on = self.mode in (Mode.AUTO, Mode.ASSIST)
        limit = cfg.intent_handover_steps if on else None
        self._unresolved = rules.intent_unresolved(self._unresolved, delta, cfg.eps, limit)
        active = rules.user_is_active(s.user_command, s.user_gripper)
        if s.user_command is not None and np.any(np.asarray(s.user_command) != 0):
            self._last_user_qd = np.asarray(s.user_command, dtype=float).copy()
        tau = cfg.tau_it
        if self.mode is Mode.ASSIST and cfg.tau_it_release is not None:
            tau = cfg.tau_it_release  # hysteresis: the interaction lasts down to the release
        ind = self._timers(
            rules.intervention_indicator(s.p_it, self.cached_grip, s.q_grip, active, tau, cfg.eps),
            active,
        )
        if s.estop:
            self._estop = True
        if self._estop:
            self._awaiting_transcript = False
            return self._decide(Mode.STOP, ind, delta, hold_grip, _why("e-stop latched", notes))
        before = self.prompt
        voice = self._voice(s, notes)
        if voice is not None:
            reason = _why(voice, notes)
            return self._decide(Mode.VOICE, ind, delta, hold_grip, reason, s.talk_button)
        changed = self.prompt != before
        return self._assist_or_auto(s, ind, delta, hold_grip, notes, changed)

    def _voice(self, s: ArbitrationInputs, notes: list[str]) -> str | None:
        """Push-to-talk and the wait for its transcript: the VOICE reason, or None when the
        step goes on (a transcript that arrived sets the prompt, noted in ``notes``)."""
        if s.talk_button:
            self._awaiting_transcript = True
            self._voice_wait = 0
            return "push-to-talk held: recording"
        if not self._awaiting_transcript:
            return None
        if s.transcript is None:
            self._voice_wait += 1
            if self._voice_wait <= self.config.voice_timeout_steps:
                return "awaiting transcript"
            self._awaiting_transcript = False
            notes.append("transcript timed out: prompt unchanged")
            return None
        self._awaiting_transcript = False
        text = s.transcript.strip()
        if text:
            self.prompt = text
            notes.append(f"prompt set to {text!r}")
        else:
            notes.append("empty transcript: prompt unchanged")
        return None

    def _assist_or_auto(
        self,
        s: ArbitrationInputs,
        ind: tuple[bool, bool, bool],
        delta: float,
        hold_grip: float,
        notes: list[str],
        prompt_changed: bool,
    ) -> ArbitrationDecision:
        """``I_int`` decides: ASSIST (the user's buttons act) or AUTO (the hold keeps ASSIST)."""
        cfg = self.config
        i_ia, i_user, i_int = ind
        if i_int:
            grip = hold_grip if s.user_gripper is None else float(s.user_gripper)
            causes = []
            if i_user:
                causes.append("user active")
            if i_ia and (s.p_it is None or s.p_it <= cfg.tau_it):
                causes.append(f"gripper intent unresolved for {self._unresolved} steps")
            elif i_ia:
                causes.append(
                    f"interaction: p_it {s.p_it:.2f} > {cfg.tau_it:g} and "
                    f"|Δgrip| {abs(delta):.2f} > {cfg.eps:g}"
                )
            reason = _why(" and ".join(causes), notes)
            return self._decide(Mode.ASSIST, ind, delta, grip, reason, False, prompt_changed)
        if self._holds_assist(s):
            text = f"assist hold: user idle {self._since_user} of {self.timer_steps()} steps"
            reason = _why(text, notes)
            return self._decide(Mode.ASSIST, ind, delta, hold_grip, reason, False, prompt_changed)
        reason = _why(_auto_reason(s.p_it, delta, cfg), notes)
        return self._decide(Mode.AUTO, ind, delta, hold_grip, reason, False, prompt_changed)


def _why(text: str, notes: list[str]) -> str:
    return "; ".join([text, *notes])


def _auto_reason(p_it: float | None, delta: float, cfg: ArbitrationConfig) -> str:
    """Why the step stays in AUTO, quoting only values that were computed."""
    if p_it is None:
        return f"no intervention: user idle, |Δgrip| {abs(delta):.2f} (p_it not evaluated)"
    if p_it > cfg.tau_it:
        return f"p_it {p_it:.2f} > {cfg.tau_it:g} but |Δgrip| {abs(delta):.2f} <= {cfg.eps:g}"
    return f"no intervention: p_it {p_it:.2f} <= {cfg.tau_it:g}, user idle"
