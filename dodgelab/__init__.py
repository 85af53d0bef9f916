"""dodgelab: the lab bench for threat-aware UAV dodging of human-thrown projectiles."""

__version__ = "0.1.0"
