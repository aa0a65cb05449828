"""hdril: deep imitation learning for bimanual robotic manipulation."""

__version__ = "0.1.0"
