"""User profiles: per-user preferences β loaded from files, published on a user change."""

from .logic import Profile, ProfileBook, load_profiles
from .service import UserProfiles

__all__ = ["Profile", "ProfileBook", "UserProfiles", "load_profiles"]
