"""Deployment profiles: the pydantic model tree, YAML loading with ``--set`` overrides, validation."""

from hilctl.config.loader import LoadedProfile, list_profiles, load_profile, profile_yaml
from hilctl.config.profile import LOCKSTEP_OVERRIDES, Profile
from hilctl.config.validate import ValidationReport, check_profile, validate

__all__ = [
    "LOCKSTEP_OVERRIDES",
    "LoadedProfile",
    "Profile",
    "ValidationReport",
    "check_profile",
    "list_profiles",
    "load_profile",
    "profile_yaml",
    "validate",
]
