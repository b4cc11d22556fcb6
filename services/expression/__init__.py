"""Expression manager: expression definitions, priority arbitration, actuator commands."""

from .arbitration import Arbiter, Command, ExpressionTable
from .service import ExpressionManager

__all__ = ["Arbiter", "Command", "ExpressionManager", "ExpressionTable"]
