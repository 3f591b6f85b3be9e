"""Dataset readers: KITTI odometry, KITTI raw, our simulator, NCLT and Oxford Radar RobotCar.

Every reader yields the same :class:`Sequence` (see ``docs/data.md``)::

    from bevfg.data import open_sequence, list_sequences

    seq = open_sequence("/data/kitti/sequences/06")   # layout detected
    img = seq.image(0)              # (H, W, 3) uint8 RGB, matching seq.camera
    T_Wb = seq.gt_poses             # (N, 4, 4) body poses, first = identity
    for d in list_sequences("OUT"): # every sequence under a dataset root
        ...
"""

from bevfg.data.base import (
    Preprocess,
    Sequence,
    associate_nearest,
    crop_camera,
    read_image_rgb,
    rotate_camera_90,
)
from bevfg.data.detect import LAYOUTS, detect_layout, list_sequences, open_sequence
from bevfg.data.kitti import open_kitti, read_oxts
from bevfg.data.kitti_raw import open_kitti_raw

__all__ = [
    "LAYOUTS",
    "Preprocess",
    "Sequence",
    "associate_nearest",
    "crop_camera",
    "detect_layout",
    "list_sequences",
    "open_kitti",
    "open_kitti_raw",
    "open_sequence",
    "read_image_rgb",
    "read_oxts",
    "rotate_camera_90",
]
