"""Simulated people: profiles (expert .. impaired) and the seeded population of the study.

A :class:`UserProfile` is a point in the space of how a person drives a gamepad and talks to a
robot; the paper had 17 participants, :func:`population` draws 17 (or any number) spread
between the expert and impaired profiles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from assistron.errors import ConfigError


@dataclass(frozen=True)
class UserProfile:
    """Parameters of one simulated person (expert .. impaired are points in this space)."""

    name: str = "novice"
    reaction_delay_s: float = 0.4
    lag_tau_s: float = 0.25
    heading_noise_deg: float = 15.0
    speed_fraction: float = 0.8  # of the gamepad's max speed the user dares to use
    both_sticks: bool = False  # can translate and rotate at the same time
    patience_s: float = 2.0  # how long a wrong or stalled robot is tolerated (Assistron)
    correct_s: float = 1.5  # how long an intervention lasts at least
    speak_s: float = 2.0  # push-to-talk hold per prompt
    prompt_style: int = 0  # which paraphrase the user tends to say
    gain: float = 1.0  # proportional gain on the intent (1 = follow the expert's twist)
    give_up_s: float = 120.0  # time spent on one sub-task before moving on to the next
    reprompt_s: float = 40.0  # voice-only: repeat the instruction after this long
    plan_s: float = 0.0  # at each new sub-task: look at the goal and plan, hands off

    def __post_init__(self) -> None:
        for name in (
            "reaction_delay_s",
            "lag_tau_s",
            "heading_noise_deg",
            "patience_s",
            "correct_s",
            "speak_s",
            "plan_s",
        ):
            if getattr(self, name) < 0 or not math.isfinite(getattr(self, name)):
                raise ConfigError(f"UserProfile.{name} must be finite and >= 0")
        if not 0.05 <= self.speed_fraction <= 1.0:
            raise ConfigError("UserProfile.speed_fraction must lie in [0.05, 1]")


#: The population's end points and a midpoint, calibrated on the Direct joystick alone to the
#: paper's 17 novice participants (Direct: 96.3% partial success, 305.9 s): the first end points
#: whose 17-user population (seed 100) reached >= 90% partial success (docs/calibration.md
#: has what it reached and the steps before it).
#: Frozen before any other method ran with them; never tuned on Assistron's results.
PROFILES: dict[str, UserProfile] = {
    "expert": UserProfile(
        name="expert",
        reaction_delay_s=0.25,
        lag_tau_s=0.12,
        heading_noise_deg=5.0,
        speed_fraction=0.6,
        both_sticks=True,
        patience_s=1.0,
        correct_s=1.0,
        speak_s=1.5,
        prompt_style=0,
        gain=1.0,
    ),
    "novice": UserProfile(
        name="novice",
        reaction_delay_s=0.42,
        lag_tau_s=0.26,
        heading_noise_deg=10.0,
        speed_fraction=0.42,
        both_sticks=False,
        patience_s=2.0,
        correct_s=1.5,
        speak_s=2.0,
        prompt_style=1,
        gain=0.95,
    ),
    "impaired": UserProfile(
        name="impaired",
        reaction_delay_s=0.6,
        lag_tau_s=0.4,
        heading_noise_deg=15.0,
        speed_fraction=0.25,
        both_sticks=False,
        patience_s=3.0,
        correct_s=2.5,
        speak_s=3.0,
        prompt_style=2,
        gain=0.9,
    ),
}


def profile(name: str) -> UserProfile:
    """A named profile; unknown names raise ValueError listing the known ones."""
    if name not in PROFILES:
        raise ConfigError(f"unknown user profile {name!r}; choose from {', '.join(PROFILES)}")
    return PROFILES[name]


def population(n: int = 17, seed: int = 0) -> list[UserProfile]:
    """``n`` seeded users spread between the expert and impaired profiles (the paper had 17).

    Each user is an interpolation ``expert + s (impaired - expert)`` with skill ``s`` drawn
    uniformly, plus per-user jitter; ``both_sticks`` for the most skilled third.
    """
    if n < 1:
        raise ConfigError("population size must be >= 1")
    rng = np.random.default_rng(seed)
    lo, hi = PROFILES["expert"], PROFILES["impaired"]
    users = []
    for i, s in enumerate(rng.uniform(0.0, 1.0, size=n)):

        def mix(a: float, b: float, s: float = s) -> float:
            return float((a + s * (b - a)) * rng.uniform(0.85, 1.15))

        users.append(
            UserProfile(
                name=f"user{i:02d}",
                reaction_delay_s=mix(lo.reaction_delay_s, hi.reaction_delay_s),
                lag_tau_s=mix(lo.lag_tau_s, hi.lag_tau_s),
                heading_noise_deg=mix(lo.heading_noise_deg, hi.heading_noise_deg),
                speed_fraction=min(1.0, mix(lo.speed_fraction, hi.speed_fraction)),
                both_sticks=bool(s < 1 / 3),
                patience_s=mix(lo.patience_s, hi.patience_s),
                correct_s=mix(lo.correct_s, hi.correct_s),
                speak_s=mix(lo.speak_s, hi.speak_s),
                prompt_style=int(rng.integers(0, 4)),
                gain=mix(lo.gain, hi.gain),
                # no random draw (it would shift every later user's): skill alone sets it
                plan_s=float(lo.plan_s + s * (hi.plan_s - lo.plan_s)),
            )
        )
    return users
