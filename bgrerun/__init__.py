"""bgrerun: which moving part of a scene is the static background, and why."""

__version__ = "0.1.0"
