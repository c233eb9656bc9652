"""``assistron run``: a person works the simulated table through the shared-autonomy loop.

Gamepad (or keyboard) + microphone -> :class:`~assistron.loop.SharedAutonomyLoop` with the
embedded policy and the interaction detector on the MuJoCo scene, a live MuJoCo viewer when a
display exists (headless otherwise), real-time 15 Hz pacing, a per-step JSON-lines log written
as it happens (nothing is lost if the run is killed), and at the end the episode in the
LeRobotDataset layout plus the mode-timeline figure.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``run`` command."""
    p = sub.add_parser("run", help="drive the simulated table yourself (gamepad / keyboard)")
    p.add_argument(
        "--device",
        choices=("gamepad", "keyboard", "terminal"),
        default="gamepad",
        help="gamepad (Xbox map), keyboard (pygame window) or terminal keys",
    )
    p.add_argument("--gamepad-map", type=Path, default=None, help="TOML remap file")
    p.add_argument("--method", choices=("assistron", "direct", "vla"), default="assistron")
    p.add_argument("--policy", type=Path, default=None, help="embedded-policy checkpoint")
    p.add_argument("--detector", type=Path, default=None, help="interaction-detector weights")
    p.add_argument(
        "--asr-model",
        type=Path,
        default=None,
        help="CTranslate2 Whisper folder (default: the model a PyPI package ships)",
    )
    p.add_argument("--no-voice", action="store_true", help="no microphone; use --prompt")
    p.add_argument("--prompt", default="open the drawer", help="instruction at the start")
    p.add_argument("--seed", type=int, default=0, help="scene seed")
    p.add_argument("--seconds", type=float, default=420.0, help="episode cut (paper: 420 s)")
    p.add_argument("--open-loop-steps", type=int, default=8, help="chunk steps before re-plan")
    p.add_argument("--viewer", choices=("auto", "on", "off"), default="auto")
    p.add_argument("--fast", action="store_true", help="do not pace to real time")
    p.add_argument("--out", type=Path, default=Path("outputs/run"), help="output folder")
    p.set_defaults(func=_run)


class PersonInput:
    """A person at a teleop device (+ push-to-talk microphone): the loop's ``UserInterface``."""

    def __init__(self, device: Any, voice: Any = None, recorder: Any = None) -> None:
        self.device, self.voice, self.recorder = device, voice, recorder

    def read(self, observation: Mapping[str, Any], now: float, mode: str | None = None):
        from assistron.loop import UserInput
        from assistron.teleop.devices import DeviceDisconnected, read_command

        try:
            cmd = read_command(self.device)
        except DeviceDisconnected as exc:
            return UserInput(estop=True, message=f"{exc}: arm stopped (e-stop latched)")
        transcript, message = None, None
        if self.recorder is not None:
            audio = self.recorder.update(cmd.talk)
            if audio is not None:
                heard = self.voice.hear(audio)
                if heard.prompt is None:
                    message = heard.message
                else:
                    transcript = heard.prompt
                    message = f"heard: {heard.transcript.text!r} -> prompt {heard.prompt!r}"
        return UserInput(cmd.twist, cmd.gripper, cmd.talk, transcript, False, message)


def _device(args: argparse.Namespace):
    from assistron.teleop import devices
    from assistron.teleop.mapping import DEFAULT_MAP, load_gamepad_map

    gmap = load_gamepad_map(args.gamepad_map) if args.gamepad_map else None
    if args.device == "gamepad":
        try:
            return devices.Gamepad(gmap=gmap)
        except devices.GamepadNotFound as exc:
            raise ValueError(f"{exc} (or run with --device keyboard / terminal)") from exc
    backend = "pygame" if args.device == "keyboard" else "terminal"
    return devices.KeyboardTeleop(gmap=gmap or DEFAULT_MAP, backend=backend)


def _voice(args: argparse.Namespace):
    if args.no_voice or args.method == "direct":
        return None, None
    from assistron.voice.asr import Transcriber
    from assistron.voice.capture import PushToTalkRecorder, find_input_device
    from assistron.voice.errors import VoiceError
    from assistron.voice.models import resolve_asr_model
    from assistron.voice.pipeline import VoicePipeline

    try:
        find_input_device()
        model = resolve_asr_model(args.asr_model)
    except VoiceError as exc:
        print(f"assistron: voice disabled: {exc} (the prompt stays {args.prompt!r})")
        return None, None
    return VoicePipeline(Transcriber(model)), PushToTalkRecorder()


def _run(args: argparse.Namespace) -> int:
    from assistron.experiments import figures
    from assistron.experiments.harness import Models, _load_detector, _load_policy
    from assistron.loop import LoopConfig, SharedAutonomyLoop
    from assistron.sim import scene as S
    from assistron.sim.env import EnvConfig, SceneRecoveryEnv
    from assistron.teleop.ik import IKConfig, TwistIK

    models = Models.resolve(args.policy, args.detector)
    needs_policy = args.method in ("assistron", "vla")
    if needs_policy and models.policy is None:
        raise ValueError("no policy checkpoint: pass --policy PATH (`assistron policy train`)")
    if args.method == "assistron" and models.detector is None:
        raise ValueError("no detector weights: pass --detector PATH (`assistron detector train`)")
    policy = _load_policy(models.policy) if needs_policy else None
    detector = _load_detector(models.detector) if args.method == "assistron" else None
    env = SceneRecoveryEnv(EnvConfig(max_episode_seconds=args.seconds))
    ik = TwistIK(env.model, S.ARM_JOINTS, IKConfig(site=S.TCP_SITE))
    voice, recorder = _voice(args)
    user = PersonInput(_device(args), voice, recorder)
    cfg = LoopConfig(method=args.method, open_loop_steps=args.open_loop_steps, seed=args.seed)
    loop = SharedAutonomyLoop(
        env, policy, detector, user, ik,
        normalizer=policy.processor.action_stats if policy else None, config=cfg,
        prompt=args.prompt,
    )  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    log_path = args.out / f"episode_seed{args.seed}.jsonl"
    viewer = _viewer(env, args.viewer)
    loop.reset(seed=args.seed)
    print(f"assistron: {args.method} on seed {args.seed}; prompt {args.prompt!r}; "
          f"log {log_path}; Ctrl-C to stop")  # fmt: skip
    last_mode = None
    writer = _episode_writer(args.out / "dataset")
    try:
        with log_path.open("w") as log:
            for _ in range(round(args.seconds * cfg.control_hz)):
                t0 = time.perf_counter()
                obs = loop.obs
                rec = loop.step()
                log.write(json.dumps(rec.to_dict()) + "\n")
                log.flush()
                writer.add_frame(_frame(obs, rec))
                for e in rec.events:
                    print(f"[{rec.t:6.1f}s] {e}")
                if rec.mode != last_mode:
                    print(f"[{rec.t:6.1f}s] mode {rec.mode.upper()}: {rec.reason}")
                    last_mode = rec.mode
                if viewer is not None:
                    viewer.sync()
                if loop.done:
                    break
                if not args.fast:
                    time.sleep(max(0.0, loop.dt - (time.perf_counter() - t0)))
    except KeyboardInterrupt:
        print("assistron: stopped by the user; the arm is held and the log is saved")
    finally:
        if viewer is not None:
            viewer.close()
        env.close()  # release the offscreen GL renderers deterministically
        if writer.num_buffered_frames:
            index = writer.save_episode(
                task=args.prompt, extras={"seed": args.seed, "method": args.method,
                                          "final_prompt": loop.prompt,
                                          "success": loop.info.get("success", {})},
            )  # fmt: skip
            print(f"assistron: episode {index} saved to {args.out / 'dataset'}")
        writer.close()
    recs = loop.records
    if recs:
        p_it = [r.p_it for r in recs]
        fig = figures.plot_mode_timeline(
            [r.t for r in recs], [r.mode for r in recs], [r.prompt for r in recs],
            p_it=p_it if all(math.isfinite(p) for p in p_it) else None,
            path=args.out / f"mode_timeline_seed{args.seed}.png",
        )  # fmt: skip
        print(f"success: {loop.info.get('success')}; wrote {log_path} and {fig}")
    return 0


def _episode_writer(root: Path):
    """LeRobotDataset-layout writer for the run, with the loop's p_it and prompt per frame."""
    from assistron.sim import recording as R

    extras = {
        "p_it": R.Feature("float32", (1,)),  # -1: the detector was not evaluated this tick
        "prompt": R.Feature("string", (1,), default=""),
    }
    return R.EpisodeWriter(root, fps=15, features=R.default_features(extras=extras))


def _frame(obs: Mapping[str, Any], rec: Any) -> dict[str, Any]:
    import numpy as np

    from assistron.sim import recording as R

    state = np.concatenate([obs["joint_position"], obs["gripper_position"]]).astype(np.float32)
    p_it = rec.p_it if np.isfinite(rec.p_it) else -1.0
    return {
        R.EXTERIOR_KEY: obs["exterior_image"],
        R.WRIST_KEY: obs["wrist_image"],
        "observation.state": state,
        "action": np.asarray(rec.executed, dtype=np.float32),
        "gripper_state": np.asarray(obs["gripper_position"], dtype=np.float32),
        "control_mode": rec.mode.upper() if rec.mode.upper() in R.CONTROL_MODES else "EXPERT",
        "p_it": np.float32(p_it),
        "prompt": rec.prompt,
    }


def _viewer(env: Any, mode: str):
    if mode == "off" or (mode == "auto" and not os.environ.get("DISPLAY")):
        return None
    try:
        import mujoco.viewer

        return mujoco.viewer.launch_passive(env.model, env.data)
    except Exception as exc:  # no GL context, no display: fall back to headless
        print(f"assistron: no viewer ({exc}); running headless", file=sys.stderr)
        return None
