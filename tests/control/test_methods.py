"""assistron.control.methods: one name per method accepted everywhere, labels kept apart."""

import pytest

from assistron.control.methods import METHODS, SCENE_METHODS, get_method, method_names


def test_names_and_labels_are_both_accepted_in_any_case():
    assert get_method("vla") is get_method("VLA") is get_method(" Vla ")
    assert get_method("Direct joystick").name == "direct"
    assert method_names(("Assistron", "vla")) == ("assistron", "vla")
    assert SCENE_METHODS == ("direct", "vla", "assistron")
    with pytest.raises(ValueError, match="unknown method 'teleport'; use one of direct"):
        get_method("teleport")


def test_descriptors_say_what_each_method_needs():
    d, v, a, o = (METHODS.get(k) for k in ("direct", "vla", "assistron", "assist_only"))
    assert not d.needs_policy() and not d.arbitrated and d.user_drives == "always"
    assert v.needs_policy() and v.vla_gripper and not v.joystick and v.user_drives == "never"
    assert a.needs_policy() and a.detector and a.voice and a.user_drives == "when_needed"
    assert o.assist_only and o.needs_policy(True) and not o.needs_policy(False)
