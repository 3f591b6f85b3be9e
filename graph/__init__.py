"""GTSAM Pose2 sliding-window back end (GTSAM and numpy only, no torch)."""
