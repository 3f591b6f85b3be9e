"""bevfg: monocular BEV visual odometry (BEV-DWPVO front end) + GTSAM Pose2 back end."""

__version__ = "0.1.0"
