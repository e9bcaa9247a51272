"""gravcomp: ground testing of space manipulators under a multi-point suspension rig."""

from gravcomp._version import __version__

__all__ = ["__version__"]
