"""assistron.ui: the key map a person sees at start and the live status line."""

import io

from assistron import ui
from assistron.interfaces import Mode
from assistron.sim.env import EnvConfig, SceneRecoveryEnv
from assistron.teleop.devices import KEY_BINDINGS, ScriptedTeleop
from assistron.teleop.mapping import DEFAULT_MAP
from loop_helpers import ConstantDetector, GaussianChunkPolicy, frame, make_loop


def test_key_maps_name_every_control():
    from assistron.teleop.devices import KeyboardTeleop

    pad = ui.key_map(ScriptedTeleop([], gmap=DEFAULT_MAP))
    for word in ("grasp", "release", "talk", "e-stop", "reset", "LB", "RT"):
        assert word in pad
    kb = object.__new__(KeyboardTeleop)  # a keyboard without opening a terminal
    kb.backend, kb.gain = "terminal", 0.5
    text = ui.key_map(kb)
    assert all(key in text for key in KEY_BINDINGS) and "e-stop" in text


def test_status_says_what_the_system_waits_for():
    env = SceneRecoveryEnv(EnvConfig(render_exterior=False, render_wrist=False))
    try:
        frames = [frame()] * 6
        loop = make_loop(env, frames, GaussianChunkPolicy(grip=1.0), ConstantDetector(0.9))
        recs = [loop.step() for _ in frames]
        handover = next(r for r in recs if r.mode is Mode.ASSIST)
        line = ui.status(handover, loop)
        assert "ASSIST" in line and "p_it 0.90 (tau 0.5)" in line
        assert "grasp (A)" in line and "'open the drawer'" in line
        out = io.StringIO()
        status = ui.StatusLine(out)
        status.show(line)
        assert not status.tty and out.getvalue() == ""  # not a terminal: logged, not drawn
    finally:
        env.close()


def test_status_line_redraws_in_place_on_a_terminal():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    out = Tty()
    status = ui.StatusLine(out)
    status.show("  1.0s | AUTO | ...")
    status.show("  1.1s | AUTO | ...")
    status.close()
    assert out.getvalue().count("\r") == 2 and out.getvalue().endswith("\n")


def test_a_repeating_message_is_shown_once_per_window_with_a_count():
    f = ui.RepeatFilter(window_s=5.0)
    shown = [f("policy failed", t / 15) for t in range(0, 150)]  # every tick for 10 s
    texts = [s for s in shown if s is not None]
    assert texts[0] == "policy failed" and len(texts) == 2
    assert texts[1] == "policy failed (repeated 74x in 5 s)"
    assert f("detector failed", 10.0) == "detector failed"  # another text is not held back
