"""The package's version, in one place: ``pyproject.toml`` reads it at build time
(setuptools' dynamic ``version``) and :mod:`nlpsec` exports it as ``__version__``."""

__version__ = "0.1.0"
