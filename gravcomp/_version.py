"""The version of gravcomp (one place; ``pyproject.toml`` reads it)."""

__version__ = "0.2.0"
