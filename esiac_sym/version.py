"""The package version, in one place (``pyproject.toml`` reads it from here)."""

__all__ = ["__version__"]

__version__ = "0.1.0"
"""The version of esiac_sym, a string (``esiac_sym.__version__``); the design record's ``tool.esiac_sym``."""
