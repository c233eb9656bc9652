"""Plumbing with no robotics in it: atomic crash-safe writes (``files``), safe weight loading
that never unpickles (``weights``), the one registry of named plug-ins (``registry``), OpenGL
set-up (``gl``) and the machine's name for benchmark records (``machine``). Imports only
:mod:`assistron.errors`.
"""
