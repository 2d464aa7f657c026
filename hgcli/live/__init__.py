"""Live sinks: hgcli speaking to a robot controller in the controller's own cycle.

``live.rsi`` is KUKA's Robot Sensor Interface (the protocol, the PC-side endpoint, a
simulated controller); :mod:`hgcli.live.monitors` holds the checks every command passes
before it leaves for a robot, whatever the sink.
"""
