"""assistron.app.ui: the key map a person sees at start and the live status line."""

import io

from assistron.app import ui
from assistron.core.interfaces import Mode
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
        status.show(line, handover.t)
        assert not status.tty and out.getvalue() == ""  # not a terminal: logged, not drawn
    finally:
        env.close()


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_status_line_redraws_in_place_on_a_terminal():
    out = _Tty()
    status = ui.StatusLine(out)
    status.show("  1.0s | AUTO | ...", 1.0)
    status.show("  1.5s | AUTO | ...", 1.5)
    status.close()
    assert out.getvalue().count("\r") == 2 and out.getvalue().endswith("\n")


def _line(t, mode="ASSIST", p=0.6, wait="your turn: line up and grasp (A)"):
    return f"{t:6.1f}s | {mode:6s} | p_it {p:.2f} (tau 0.5) | prompt 'open the drawer' | {wait}"


def test_status_key_ignores_only_the_clock_and_p_it():
    assert ui.status_key(_line(1.0, p=0.6)) == ui.status_key(_line(9.0, p=0.9))
    assert ui.status_key(_line(1.0)) != ui.status_key(_line(1.0, mode="AUTO"))
    assert ui.status_key(_line(1.0)) != ui.status_key(_line(1.0, wait="your turn: release (B)"))


def test_status_line_shows_a_mode_change_at_once_and_p_it_at_most_twice_a_second(caplog):
    """In ASSIST p_it changes every tick (15 Hz); the line shows it at most every 0.5 s, while
    a new mode or message shows on the tick it happens (terminal and log alike)."""
    for stream in (_Tty(), io.StringIO()):
        status = ui.StatusLine(stream)
        ticks = [i / 15 for i in range(30)]  # 2 s of ticks, p_it moving each tick
        shown = [status.show(_line(t, p=0.55 + 0.01 * i), t) for i, t in enumerate(ticks)]
        assert sum(shown) == 4 and shown[0]  # t = 0, 0.53, 1.07, 1.6 s
        assert status.show(_line(2.01, mode="AUTO", wait="-"), 2.01)  # new mode: at once
        assert not status.show(_line(2.08, mode="AUTO", wait="-", p=0.1), 2.08)


def test_a_handover_by_the_detector_is_the_only_thing_that_rumbles():
    from types import SimpleNamespace as Rec

    by_detector = Rec(mode=Mode.ASSIST, i_ia=True, i_user=False)
    assert ui.handover_to_person(Mode.AUTO, by_detector)
    assert not ui.handover_to_person(Mode.ASSIST, by_detector)  # already the person's
    assert not ui.handover_to_person(None, by_detector)  # first tick: nothing was handed over
    assert not ui.handover_to_person(Mode.AUTO, Rec(mode=Mode.ASSIST, i_ia=True, i_user=True))
    assert not ui.handover_to_person(Mode.AUTO, Rec(mode=Mode.ASSIST, i_ia=False, i_user=True))
    assert not ui.handover_to_person(Mode.AUTO, Rec(mode=Mode.STOP, i_ia=True, i_user=False))


def test_a_repeating_message_is_shown_once_per_window_with_a_count():
    f = ui.RepeatFilter(window_s=5.0)
    shown = [f("policy failed", t / 15) for t in range(0, 150)]  # every tick for 10 s
    texts = [s for s in shown if s is not None]
    assert texts[0] == "policy failed" and len(texts) == 2
    assert texts[1] == "policy failed (repeated 74x in 5 s)"
    assert f("detector failed", 10.0) == "detector failed"  # another text is not held back
