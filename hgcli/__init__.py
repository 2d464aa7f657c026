"""hgcli: sensorless hand guidance for industrial robots from AR-headset recordings."""

__version__ = "0.1.0"
