"""Settings of the simulator: frozen dataclasses mirrored by ``configs/sim/*.yaml``.

Every field has a default with its unit. Random quantities are given as ranges
``(low, high)`` that each sequence draws from with its own seed, so one config yields
many different worlds; the drawn values are recorded in ``meta.yaml``.
"""

from __future__ import annotations

import copy
import enum
import math
from dataclasses import dataclass, field

#: Bumped whenever the bytes written for a given seed and config change
#: (1.2: imu.csv gains gyro_x, gyro_y; every other file as in 1.1. 1.3: sun cast shadows, camera
#: effects, grey output and camera presets; with ``render.shadows: false``, ``effects.enabled: false``
#: and a colour camera the images are those of 1.2. 1.4: the motion-blur flow computed channel by
#: channel, which may round differently; shadows and effects off by default, on in the *_kitti presets).
SIM_VERSION = "1.4"


@dataclass(frozen=True)
class CameraPreset:
    """A real camera: its native image size and intrinsics (pixels), mount and output."""

    width: int  # native image width, pixels
    height: int  # native image height, pixels
    fx: float  # focal lengths and principal point at the native size, pixels
    fy: float
    cx: float
    cy: float
    pitch_deg: float  # downward pitch of the optical axis, degrees
    height_m: float  # height above the ground, metres
    grey: bool  # one grey channel


#: ``camera.preset`` names. kitti_gray: KITTI odometry's left grey camera (sequences 04-10, 1226x370),
#: level, 1.65 m above the ground.
# the named sets of sequences of configs/sim/presets/
PRESETS = (
    "train",
    "val",
    "test",
    "demo",
    "train_kitti",
    "val_kitti",
    "abl_kitti_full",
    "abl_kitti_noshadow",
    "abl_kitti_noeffects",
    "abl_kitti_colour",
    "abl_kitti_plain",
)
CAMERA_PRESETS = {"kitti_gray": CameraPreset(1226, 370, 707.0912, 707.0912, 601.8873, 183.1104, 0.0, 1.65, True)}


class Facing(enum.Enum):
    """Which way the camera looks along the vehicle."""

    FORWARD = "forward"
    REAR = "rear"


@dataclass(frozen=True)
class CameraConfig:
    width: int = 640  # image width, pixels (KITTI-like option: 1216)
    height: int = 192  # image height, pixels (KITTI-like option: 384)
    hfov_deg: float = 82.0  # horizontal field of view, degrees (KITTI: ~81)
    height_m: float = 1.65  # camera height above the ground (body origin), metres
    pitch_deg: float = 3.0  # downward pitch of the optical axis, degrees
    facing: Facing = Facing.FORWARD  # forward- or rear-facing
    grey: bool = False  # write one grey channel (luminance of a mono sensor) instead of RGB
    # "none", or a CAMERA_PRESETS name: K is the preset's native K scaled to width x height (hfov_deg
    # unused); the preset also gives the defaults of width (640), height (aspect kept), hfov_deg,
    # pitch_deg, height_m and grey (keys set explicitly win; see resolve_camera_preset)
    preset: str = "none"
    random: bool = False  # draw pitch, height (and hfov, without a preset) per sequence from the ranges below
    pitch_range_deg: tuple[float, float] = (-1.5, 4.0)  # random camera: downward pitch range, degrees
    height_range_m: tuple[float, float] = (1.3, 1.9)  # random camera: height range, metres
    hfov_range_deg: tuple[float, float] = (65.0, 95.0)  # random camera without a preset: horizontal FOV, degrees

    def __post_init__(self):
        if self.preset != "none" and self.preset not in CAMERA_PRESETS:
            raise ValueError(f"camera preset {self.preset!r} unknown (choose from none, {', '.join(CAMERA_PRESETS)})")
        if self.width < 8 or self.height < 8:
            raise ValueError(f"camera size {self.width}x{self.height} is too small (>= 8x8)")
        if not 10.0 <= self.hfov_deg <= 150.0:
            raise ValueError(f"hfov_deg {self.hfov_deg} outside [10, 150]")


@dataclass(frozen=True)
class WorldConfig:
    extent_m: float = 700.0  # side of the square city, metres
    block_m: tuple[float, float] = (40.0, 90.0)  # block side length range, metres
    lane_width_m: tuple[float, float] = (3.0, 3.7)  # lane width range, metres
    two_lane_prob: float = 0.4  # chance a road has two lanes per direction
    parking_prob: float = 0.5  # chance a road side has a parking strip
    pavement_m: tuple[float, float] = (2.0, 4.5)  # pavement (sidewalk) width range, metres
    kerb_m: tuple[float, float] = (0.10, 0.16)  # kerb height range, metres
    building_prob: float = 0.8  # chance a lot along a block edge carries a building
    building_height_m: tuple[float, float] = (5.0, 35.0)  # building heights, metres
    tree_spacing_m: tuple[float, float] = (7.0, 25.0)  # gap between trees along pavements, metres
    pole_spacing_m: tuple[float, float] = (20.0, 45.0)  # gap between street lamps, metres
    parked_car_prob: float = 0.55  # chance a parking slot is taken
    moving_cars: int = 24  # cars driving on the road network
    slope: float = 0.0  # max road grade of the rolling terrain (0 = flat ground, 0.06 = 6 %)
    slope_wavelength_m: float = 220.0  # wavelength of the terrain undulation, metres


@dataclass(frozen=True)
class VehicleConfig:
    wheelbase_m: float = 2.7  # bicycle-model wheelbase, metres
    track_m: float = 1.6  # distance between the left and right wheels, metres
    cruise_mps: tuple[float, float] = (5.0, 12.0)  # cruise speed range per block, m/s
    fast_prob: float = 0.2  # chance a block is driven fast (up to max_mps)
    slow_prob: float = 0.04  # chance a block is driven slowly (2.5-4.5 m/s, traffic)
    max_mps: float = 15.0  # top speed, m/s
    accel_mps2: float = 1.8  # max acceleration, m/s^2
    decel_mps2: float = 3.0  # max braking, m/s^2
    lateral_acc_mps2: float = 2.2  # curvature speed limit, m/s^2
    stop_prob: float = 0.35  # chance of a full stop before a crossing
    stop_s: tuple[float, float] = (0.8, 4.0)  # dwell time of a stop, seconds
    turn_prob: float = 0.6  # chance of turning at a crossing
    lane_change_prob: float = 0.5  # chance of a lane change on a two-lane block
    start_mps: tuple[float, float] = (0.0, 8.0)  # initial speed range, m/s
    jitter: bool = True  # pitch/roll/height vibration of the body
    pitch_jitter_deg: float = 0.25  # vibration pitch std, degrees
    roll_jitter_deg: float = 0.15  # vibration roll std, degrees
    z_jitter_m: float = 0.01  # vibration height std, metres
    jitter_hz: float = 1.5  # vibration bandwidth, Hz


@dataclass(frozen=True)
class SensorConfig:
    rate_hz: float = 100.0  # wheel / IMU / ground-truth log rate, Hz
    wheel_scale_error: tuple[float, float] = (-0.02, 0.02)  # common wheel-speed scale error range (fraction)
    wheel_scale_asym: float = 0.003  # std of the left/right scale difference (fraction)
    wheel_noise_mps: float = 0.05  # white noise per wheel-speed sample, m/s
    slip: bool = True  # occasional wheel slip episodes
    slip_rate_hz: float = 0.03  # slip episodes per second
    slip_frac: tuple[float, float] = (0.03, 0.12)  # extra wheel speed during a slip, fraction of v
    slip_s: tuple[float, float] = (0.3, 1.5)  # slip episode duration, seconds
    gyro_noise_rps: float = 0.002  # white noise per gyro sample, rad/s
    gyro_bias_rps: float = 0.003  # std of the initial gyro bias, rad/s
    gyro_bias_rw: float = 0.0002  # gyro bias random walk, rad/s/sqrt(s)


@dataclass(frozen=True)
class RenderConfig:
    sun_elevation_deg: tuple[float, float] = (12.0, 65.0)  # sun elevation range, degrees
    exposure: tuple[float, float] = (0.8, 1.25)  # exposure multiplier range
    contrast: tuple[float, float] = (0.75, 1.25)  # contrast (gamma-like) range
    haze_m: tuple[float, float] = (120.0, 600.0)  # haze distance range (1/e), metres
    overcast_prob: float = 0.3  # chance of a flat, overcast light
    dusk_prob: float = 0.15  # chance of a low, warm sun
    sensor_noise: float = 0.012  # image noise std (fraction of full scale)
    vignetting: float = 0.25  # brightness loss at the image corners (fraction)
    max_depth_m: float = 65.0  # depth PNG saturates here (uint16 millimetres)
    shadows: bool = False  # sun cast shadows (one shadow ray per lit hit point; on in the *_kitti presets)


@dataclass(frozen=True)
class EffectsConfig:
    """Camera effects, drawn per sequence from the seed. Each switch false: that effect as without
    effects (the fixed ``render.vignetting`` / ``render.sensor_noise``, no blur, no JPEG ...)."""

    enabled: bool = False  # master switch (on in the *_kitti presets); false: none of the effects below
    exposure: bool = True  # draw an exposure offset and a gamma
    exposure_ev: tuple[float, float] = (-0.3, 0.7)  # exposure offset range, stops (EV; +1 = twice the light)
    gamma: tuple[float, float] = (0.85, 1.2)  # factor on the display exponent 1/2.2 (> 1: darker mid-tones)
    white_balance: bool = True  # draw red and blue channel gains
    wb_gain: tuple[float, float] = (0.9, 1.1)  # red and blue gain range, each relative to green (factor)
    vignetting: bool = True  # draw the vignetting strength
    vignetting_range: tuple[float, float] = (0.1, 0.45)  # brightness loss at the image corners (fraction)
    motion_blur: bool = True  # blur along the image motion of the camera over the shutter time
    shutter_ms: tuple[float, float] = (1.0, 8.0)  # shutter (exposure) time range, milliseconds
    blur_max_px: float = 24.0  # longest blur streak, pixels
    noise: bool = True  # draw the sensor noise level
    noise_range: tuple[float, float] = (0.006, 0.02)  # sensor noise std range (fraction of full scale)
    jpeg: bool = True  # JPEG-compress each frame (written as PNG of the decoded JPEG)
    jpeg_quality: tuple[int, int] = (75, 95)  # JPEG quality range (OpenCV's 0..100)

    def __post_init__(self):
        if not 1 <= self.jpeg_quality[0] <= self.jpeg_quality[1] <= 100:
            raise ValueError(f"jpeg_quality {self.jpeg_quality} must be a range within [1, 100]")
        if not 0.0 <= self.shutter_ms[0] <= self.shutter_ms[1]:
            raise ValueError(f"shutter_ms {self.shutter_ms} must be a range of times >= 0")


@dataclass(frozen=True)
class SimConfig:
    frames: int = 300  # camera frames per sequence
    camera_rate_hz: float = 10.0  # camera frame rate, Hz
    depth: bool = False  # also write depth_2/ (uint16 PNG, millimetres along camera z)
    camera: CameraConfig = field(default_factory=CameraConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    effects: EffectsConfig = field(default_factory=EffectsConfig)

    def __post_init__(self):
        if self.frames < 1:
            raise ValueError(f"frames must be >= 1, got {self.frames}")
        if self.sensors.rate_hz % self.camera_rate_hz > 1e-9 and self.sensors.rate_hz % self.camera_rate_hz < (
            self.camera_rate_hz - 1e-9
        ):
            raise ValueError(
                f"sensor rate {self.sensors.rate_hz} Hz must be a multiple of the camera rate {self.camera_rate_hz} Hz"
            )


@dataclass(frozen=True)
class PresetConfig:
    """A named set of sequences: names ``name0, name0+1, ...`` with seeds ``seed0, seed0+1, ...``."""

    count: int = 1  # number of sequences
    seed0: int = 0  # seed of the first sequence (presets use disjoint seed ranges)
    name0: int = 0  # number of the first sequence directory (sequences/NN)
    sim: SimConfig = field(default_factory=SimConfig)


def resolve_camera_preset(data: dict) -> dict:
    """A copy of a SimConfig mapping with its ``camera.preset``'s values filled in where not set.

    The preset gives width 640, height = its native height scaled by width / native width
    (rounded), hfov_deg (of its K), pitch_deg, height_m and grey; keys given in ``data`` win.
    """
    camera = (data or {}).get("camera")
    if not isinstance(camera, dict) or camera.get("preset", "none") in ("none", None):
        return data
    p = CAMERA_PRESETS.get(camera["preset"])
    if p is None:
        return data  # CameraConfig rejects the name
    data = copy.deepcopy(data)
    camera = data["camera"]
    width = int(camera.setdefault("width", 640))
    camera.setdefault("height", round(p.height * width / p.width))
    camera.setdefault("hfov_deg", math.degrees(2 * math.atan2(p.width / 2, p.fx)))
    camera.setdefault("pitch_deg", p.pitch_deg)
    camera.setdefault("height_m", p.height_m)
    camera.setdefault("grey", p.grey)
    return data
