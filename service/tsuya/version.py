"""The package version (read by setuptools, the manifest, the CLI and the service)."""

__version__ = "0.1.0"
