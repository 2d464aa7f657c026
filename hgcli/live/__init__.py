"""Live sources and sinks: the headset page, hl2ss, RSI."""
