"""Expression manager: expression definitions, priority arbitration, actuator commands."""

from .logic import Command, ExpressionTable, ResourceArbiter
from .service import ExpressionManager

__all__ = ["Command", "ExpressionManager", "ExpressionTable", "ResourceArbiter"]
