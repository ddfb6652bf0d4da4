"""Shipped deployment profiles (YAML), installed as ``hilctl.configs``."""
