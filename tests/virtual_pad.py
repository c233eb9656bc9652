"""An SDL2 virtual joystick in the SDL2 library pygame loaded (via ctypes), for tests.

pygame sees it exactly like a plugged-in pad (``SDL_JoystickAttachVirtualEx``);
``detach`` produces a genuine ``JOYDEVICEREMOVED`` event, and a rumble request from
``pygame.joystick.Joystick.rumble`` reaches :attr:`VirtualPad.rumbles` through SDL's own
virtual-joystick ``Rumble`` callback: the real rumble path, with the motors replaced by a list.
Call ``assistron.teleop.devices.init_pygame()`` first (SDL's joystick subsystem must be up).
"""

from __future__ import annotations

import ctypes
import glob
import os
import time

import numpy as np

from assistron.teleop.mapping import neutral_frame

_RUMBLE = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_uint16, ctypes.c_uint16)


class _Desc(ctypes.Structure):
    """``SDL_VirtualJoystickDesc`` of SDL 2.28 (``SDL_VIRTUAL_JOYSTICK_DESC_VERSION`` 1)."""

    _fields_ = [
        ("version", ctypes.c_uint16),
        ("type", ctypes.c_uint16),
        ("naxes", ctypes.c_uint16),
        ("nbuttons", ctypes.c_uint16),
        ("nhats", ctypes.c_uint16),
        ("vendor_id", ctypes.c_uint16),
        ("product_id", ctypes.c_uint16),
        ("padding", ctypes.c_uint16),
        ("button_mask", ctypes.c_uint32),
        ("axis_mask", ctypes.c_uint32),
        ("name", ctypes.c_char_p),
        ("userdata", ctypes.c_void_p),
        ("Update", ctypes.c_void_p),
        ("SetPlayerIndex", ctypes.c_void_p),
        ("Rumble", _RUMBLE),
        ("RumbleTriggers", ctypes.c_void_p),
        ("SetLED", ctypes.c_void_p),
        ("SendEffect", ctypes.c_void_p),
    ]


def sdl_library() -> ctypes.CDLL:
    """pygame's bundled SDL2 (the one its ``pygame.joystick`` talks to)."""
    import pygame

    libs = glob.glob(
        os.path.join(os.path.dirname(pygame.__file__), os.pardir, "pygame.libs", "libSDL2-*")
    )
    assert libs, "pygame's bundled SDL2 library not found (pinned pygame wheels ship it)"
    return ctypes.CDLL(libs[0])


class VirtualPad:
    """A virtual pad with 6 axes and 11 buttons (SDL joystick order, the default Xbox map).
    ``name``: what SDL reports (an Xbox-like name gets the default map without a warning)."""

    def __init__(self, name: str = "Virtual Controller") -> None:
        sdl = self.sdl = sdl_library()
        sdl.SDL_JoystickOpen.restype = ctypes.c_void_p
        sdl.SDL_JoystickClose.argtypes = [ctypes.c_void_p]
        sdl.SDL_JoystickSetVirtualAxis.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int16]
        sdl.SDL_JoystickSetVirtualButton.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
        sdl.SDL_JoystickAttachVirtualEx.argtypes = [ctypes.POINTER(_Desc)]
        self.rumbles: list[tuple[float, int, int]] = []  # (monotonic time, low, high)
        self._rumble_cb = _RUMBLE(self._on_rumble)  # kept alive as long as the pad
        self._desc = _Desc(
            version=1, type=1, naxes=6, nbuttons=11, name=name.encode(), Rumble=self._rumble_cb
        )
        self.index = sdl.SDL_JoystickAttachVirtualEx(ctypes.byref(self._desc))
        assert self.index >= 0, "SDL virtual joysticks unavailable in pygame's SDL2"
        self.handle = sdl.SDL_JoystickOpen(self.index)
        self.attached = True
        self.set(axes=neutral_frame()[0])

    def _on_rumble(self, userdata: int, low: int, high: int) -> int:
        self.rumbles.append((time.monotonic(), int(low), int(high)))
        return 0

    def set(self, axes: list[float] | None = None, buttons: list[int] | None = None) -> None:
        for i, v in enumerate(axes or []):
            self.sdl.SDL_JoystickSetVirtualAxis(
                self.handle, i, int(np.clip(v * 32767, -32768, 32767))
            )
        for i, b in enumerate(buttons or []):
            self.sdl.SDL_JoystickSetVirtualButton(self.handle, i, int(b))

    def detach(self) -> None:
        if self.attached:
            self.attached = False
            self.sdl.SDL_JoystickClose(self.handle)
            self.sdl.SDL_JoystickDetachVirtual(self.index)
