"""Off-screen rendering of stereo sequences with exact ground truth in the KITTI odometry layout."""

from vo import __version__  # one version for the whole project (it is written into manifest.json)

__all__ = ["__version__"]
