"""The package version, in one place (read by pyproject.toml and every file's ``meta``)."""

__version__ = "0.1.0"
