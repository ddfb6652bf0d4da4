"""hilctl: hardware-in-the-loop deployment daemon for robot manipulators."""

__version__ = "0.1.0"
