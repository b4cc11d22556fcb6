"""Arbiter service (decision-making, docs/model.md §7): chooses, starts, pauses, resumes, stops."""

from services.arbiter.service import ArbiterService

__all__ = ["ArbiterService"]
