"""Auto-Robotist: robot-morphology search that remembers what it learns."""

__version__ = "0.1.0"
