"""Idle-motion manager: spontaneous blinking and breathing by state (the paper's
"liveliness manager"; here liveliness means Zenoh's liveliness tokens)."""

from .logic import IdleMotion, IdleMotionSettings, breathing_rate
from .service import IdleMotionManager

__all__ = ["IdleMotion", "IdleMotionManager", "IdleMotionSettings", "breathing_rate"]
