"""Shared fixtures: paths to the real KITTI data in ../shared/data (never copied here)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session", autouse=True)
def onnx_cache_root(tmp_path_factory) -> Iterator[Path]:
    """ONNX pairs exported for a test's camera go to a temporary cache, not the user's (``BEVFG_CACHE``)."""
    import os

    root = tmp_path_factory.mktemp("bevfg_cache")
    old = os.environ.get("BEVFG_CACHE")
    os.environ["BEVFG_CACHE"] = str(root)
    yield root
    if old is None:
        os.environ.pop("BEVFG_CACHE", None)
    else:
        os.environ["BEVFG_CACHE"] = old


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared test data not found at {SHARED_DATA}")
    return SHARED_DATA


@pytest.fixture(scope="session")
def kitti00_gt(shared_data) -> Path:
    return shared_data / "kitti_gt" / "00.txt"


@pytest.fixture(scope="session")
def kitti06_snippet(shared_data) -> Path:
    return shared_data / "kitti06_snippet"


#: A tiny simulated sequence (160x48, 40 frames) shared by training and pipeline tests.
def project_body_point(cam, p_body) -> np.ndarray:
    """Pixel (u, v) where a camera (``bevfg.types.Camera``) sees a body-frame point (3,) or (4,)."""
    T = np.linalg.inv(cam.T_body_cam)
    p = T[:3, :3] @ np.asarray(p_body, dtype=np.float64)[:3] + T[:3, 3]
    return (cam.K @ (p / p[2]))[:2]


TINY_SIM = ["frames=40", "camera.width=160", "camera.height=48"]
TINY_SIM_SEED = 4343

#: A tiny network (128x48 input, 32x32 BEV at 0.8 m, 16 keypoints) for fast tests.
TINY_NET = [
    "name=tiny",
    "image_width=128",
    "image_height=48",
    "backbone_widths=[8, 8, 16, 16]",
    "fpn_channels=16",
    "lift_stride=4",
    "depth_min=2.0",
    "depth_max=24.0",
    "depth_bins=23",
    "c_pv=8",
    "cell=0.8",
    "unet_widths=[4, 4, 8, 8, 8]",
    "desc_dim=32",
    "block=8",
    "window_m=6.4",
]


def _tiny_sim(tmp_path_factory, name: str, extra=()) -> Path:
    from bevfg.sim import load_sim_config, simulate

    root = tmp_path_factory.mktemp(name)
    simulate(load_sim_config(None, [*TINY_SIM, *extra]), root, "00", TINY_SIM_SEED, progress=False)
    return root


@pytest.fixture(scope="session")
def tiny_sim_root(tmp_path_factory) -> Path:
    """Dataset root with one tiny simulated sequence ``sequences/00``."""
    return _tiny_sim(tmp_path_factory, "tiny_sim")


@pytest.fixture(scope="session")
def tiny_sim_depth_root(tmp_path_factory) -> Path:
    """As ``tiny_sim_root``, rendered with depth maps (``depth_2/``)."""
    return _tiny_sim(tmp_path_factory, "tiny_sim_depth", ["depth=true"])
