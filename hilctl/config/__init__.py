"""Deployment profiles: the pydantic model tree, YAML loading with ``--set`` overrides, validation."""
