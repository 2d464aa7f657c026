"""Live sources and sinks: hgcli speaking to a headset and to a robot controller.

Sources: :mod:`hgcli.live.web` (the headset page and its WebSocket) and
:mod:`hgcli.live.hl2ss` (HoloLens 2 spatial input). Sinks: ``live.rsi``, KUKA's Robot
Sensor Interface (the protocol, the PC-side endpoint, a simulated controller).
:mod:`hgcli.live.monitors` holds the checks every command passes before it leaves for a
robot, whatever the sink.
"""
