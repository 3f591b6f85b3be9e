"""Simulate one sequence end to end and write it in the KITTI odometry layout; presets.

Layout written under ``out_root`` (see ``docs/sim.md``)::

    sequences/NN/image_2/000000.png ...  RGB, or one grey channel (camera.grey)
    sequences/NN/depth_2/000000.png ...  uint16 mm along camera z (when cfg.depth)
    sequences/NN/calib.txt  times.txt  wheel.csv  imu.csv  gt_motion.csv  meta.yaml
    poses/NN.txt                         T_w_cam(k), world = camera frame 0

A sequence is rendered into ``out_root/.partial/NN`` and moved to ``sequences/NN``
only when complete (after ``poses/NN.txt`` is written), so an interrupted run leaves
nothing that looks finished and is simply rendered again.
"""

from __future__ import annotations

import contextlib
import shutil
import signal
import threading
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
import yaml

from bevfg.attitude import body_rates
from bevfg.config import apply_overrides, from_dict, load_yaml, to_dict
from bevfg.errors import ConfigError, InputFileError
from bevfg.geometry import se3_inverse, zyx_angles
from bevfg.io import (
    KittiCalib,
    atomic_write_text,
    write_imu_csv,
    write_kitti_calib,
    write_kitti_poses,
    write_times,
    write_wheel_csv,
)
from bevfg.io.atomic import atomic_write_bytes
from bevfg.progress import progress_bar
from bevfg.sim.camera import make_camera, shutter_pose
from bevfg.sim.config import (
    PRESETS,
    SIM_VERSION,
    PresetConfig,
    RenderConfig,
    SimConfig,
    resolve_camera_preset,
)
from bevfg.sim.effects import make_effects
from bevfg.sim.look import make_look
from bevfg.sim.scene import build_scene
from bevfg.sim.scene import rng as _rng
from bevfg.sim.sensors import simulate_gyro, simulate_sensors
from bevfg.sim.workers import start_helpers
from bevfg.sim.world import World
from bevfg.types import Camera, ImuLog

if TYPE_CHECKING:
    from bevfg.sim.render import Renderer

CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs" / "sim"
GT_COLUMNS = ("t", "x", "y", "z", "roll", "pitch", "yaw", "v", "omega")


@dataclass(frozen=True)
class SimResult:
    """Everything simulated for one sequence, before writing (also used by tests and the benchmark)."""

    world: World
    camera: Camera
    renderer: Renderer
    t_log: np.ndarray  # (M,) seconds at the sensor rate
    T_Wb: np.ndarray  # (M, 4, 4) body poses in the city frame
    roll: np.ndarray
    pitch: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    gyro_true: np.ndarray
    frame_log_idx: np.ndarray  # (frames,) index into the log of each camera frame
    T_Wc: np.ndarray  # (frames, 4, 4) camera poses in the city frame


def prepare(cfg: SimConfig, seed: int, nthreads: int = 0) -> SimResult:
    """Build the world, drive the route and set up the renderer (no images yet).

    The renderer's albedo helper processes start first and the first of them builds the scene
    (:func:`bevfg.sim.scene.build_scene`) while this process imports Open3D for the renderer:
    the two single-threaded parts of the start-up run side by side. Without helpers (one core,
    a tiny image) or when that helper fails, the scene is built here (the same bytes).
    """
    helpers = start_helpers(cfg.camera.width, cfg.camera.height, nthreads)
    try:
        if helpers is not None:
            helpers.request_scene(cfg, seed)
        with _sigint_deferred():
            from bevfg.sim.render import Renderer  # Open3D, imported while the helper builds the scene

        scene = helpers.scene() if helpers is not None else None
        if scene is None:
            if helpers is not None:  # it failed: the renderer starts helpers again at its first frame
                helpers.close()
                helpers = None
            scene = build_scene(cfg, seed)
        return _prepare(cfg, seed, nthreads, helpers, scene, Renderer)
    except BaseException:
        if helpers is not None:
            helpers.close()
        raise


@contextlib.contextmanager
def _sigint_deferred():
    """Hold a Ctrl-C back until the block ends, then raise KeyboardInterrupt.

    Interrupted inside its C initialisation, ``import open3d`` fails with ``ImportError:
    initialization failed``, which would end a run with a traceback instead of "interrupted".
    Only the main thread can install a handler; elsewhere the block runs as it is.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    old = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
    if caught:
        raise KeyboardInterrupt


def _prepare(cfg: SimConfig, seed: int, nthreads: int, helpers, scene, renderer_cls) -> SimResult:
    """:func:`prepare` with the helper processes started (or None) and the scene built."""
    motion, body, world = scene.motion, scene.body, scene.world
    camera = make_camera(cfg, _rng(seed, 12))
    T_Wc = body.T_Wb[scene.frame_idx] @ camera.T_body_cam
    look = make_look(cfg.render, _rng(seed, 6))
    effects = make_effects(cfg.effects, cfg.render, _rng(seed, 11))
    renderer = renderer_cls(
        world, camera, cfg.render, look, nthreads=nthreads, helpers=helpers, effects=effects, grey=cfg.camera.grey
    )
    return SimResult(
        world,
        camera,
        renderer,
        motion.t,
        body.T_Wb,
        body.roll,
        body.pitch,
        motion.v,
        motion.omega,
        body.gyro_z,
        scene.frame_idx,
        T_Wc,
    )


_WRITE_AHEAD = 3  # rendered frames that may wait for the writer thread


def write_frames(
    sim: SimResult,
    cfg: SimConfig,
    seed: int,
    seq_dir: Path,
    frames: range | None = None,
    *,
    progress: bool = False,
    desc: str = "sim",
) -> None:
    """Render camera frames (default: all of ``cfg.frames``) and write them into ``seq_dir``.

    Writes ``image_2/NNNNNN.png`` (and ``depth_2/`` when ``cfg.depth``); the directories must
    exist. Frame f's sensor noise comes from ``(seed, 7, f)``. PNG encoding and the (fsynced)
    writes run in a writer thread, overlapped with rendering the next frames; at most
    ``_WRITE_AHEAD`` rendered frames wait, and a failed write is raised here.
    """
    frames = range(cfg.frames) if frames is None else frames
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="bevfg-sim-write") as writer:
        pending: deque[Future] = deque()
        for f in progress_bar(frames, desc=desc, unit="frame", disable=not progress, leave=False):
            shutter = sim.renderer.effects.shutter_s
            T_open = shutter_pose(sim, f, shutter, cfg.sensors.rate_hz) if shutter > 0 else None
            rgb, depth = sim.renderer.render(sim.T_Wc[f], f / cfg.camera_rate_hz, _rng(seed, 7, f), T_open)
            pending.append(writer.submit(_write_frame, seq_dir, f, rgb, depth if cfg.depth else None, cfg.render))
            while len(pending) > _WRITE_AHEAD or (pending and pending[0].done()):
                pending.popleft().result()
        while pending:
            pending.popleft().result()


def _write_frame(seq_dir: Path, f: int, rgb: np.ndarray, depth: np.ndarray | None, cfg: RenderConfig) -> None:
    """Write frame f: image_2/ PNG of rgb (H, W, 3) RGB or (H, W) grey and, when depth (H, W) metres is
    given, depth_2/ uint16 mm PNG."""
    img = rgb if rgb.ndim == 2 else cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    atomic_write_bytes(seq_dir / "image_2" / f"{f:06d}.png", _png(img))
    if depth is not None:
        mm = np.where(depth <= cfg.max_depth_m, np.round(depth * 1000.0), 0.0).astype(np.uint16)
        atomic_write_bytes(seq_dir / "depth_2" / f"{f:06d}.png", _png(mm))


def _png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def gyro_xy(sim: SimResult, cfg: SimConfig, seed: int, imu: ImuLog) -> ImuLog:
    """``imu`` with the x and y axes added: the true body rates read by the same gyro model.

    They have their own random stream (so the z axis and every other output stay as they were
    before the simulator logged three axes).
    """
    w = simulate_gyro(sim.t_log, body_rates(sim.t_log, sim.T_Wb[:, :3, :3]), cfg.sensors, _rng(seed, 10))
    return replace(imu, gyro_x=w[:, 0], gyro_y=w[:, 1])


def _meta(cfg: SimConfig, seed: int, name: str, sim: SimResult, draw) -> dict:
    K = sim.camera.K
    dist = float(np.sum(np.linalg.norm(np.diff(sim.T_Wb[:, :2, 3], axis=0), axis=1)))
    return {
        "version": SIM_VERSION,
        "name": name,
        "seed": int(seed),
        "frames": int(cfg.frames),
        "camera_rate_hz": float(cfg.camera_rate_hz),
        "sensor_rate_hz": float(cfg.sensors.rate_hz),
        "camera": {"width": sim.camera.width, "height": sim.camera.height, "K": K.tolist()},
        "T_body_cam": sim.camera.T_body_cam.tolist(),
        "sensor_noise": {**to_dict(cfg.sensors), "drawn": draw.to_dict()},
        "gt_motion_columns": list(GT_COLUMNS),
        "look": sim.renderer.look.to_dict(),
        "effects": sim.renderer.effects.to_dict(),
        "grey": bool(sim.renderer.grey),
        "stats": {
            "path_length_m": dist,
            "mean_speed_mps": float(np.mean(sim.v)),
            "max_speed_mps": float(np.max(sim.v)),
            "stopped_fraction": float(np.mean(sim.v < 0.1)),
            "max_yaw_rate_rps": float(np.max(np.abs(sim.omega))),
            "triangles": len(sim.world.triangles),
            "moving_cars": len(sim.world.moving),
        },
        "config": to_dict(cfg),
    }


def is_complete(out_root: str | Path, name: str, seed: int, cfg: SimConfig) -> bool:
    """Whether ``sequences/<name>`` holds a finished sequence of this seed and config."""
    out_root = Path(out_root)
    seq = out_root / "sequences" / name
    meta_path = seq / "meta.yaml"
    if not meta_path.is_file() or not (out_root / "poses" / f"{name}.txt").is_file():
        return False
    try:
        meta = yaml.safe_load(meta_path.read_text(encoding="utf-8"))
    except yaml.YAMLError:
        return False
    if not isinstance(meta, dict):
        return False
    if meta.get("version") != SIM_VERSION or meta.get("seed") != seed or meta.get("config") != to_dict(cfg):
        return False
    return len(list((seq / "image_2").glob("*.png"))) == cfg.frames


def simulate(
    cfg: SimConfig, out_root: str | Path, name: str, seed: int, *, nthreads: int = 0, progress: bool = True
) -> Path:
    """Render one sequence into ``out_root/sequences/<name>`` (+ ``poses/<name>.txt``); returns the sequence dir.

    Output bytes depend only on ``cfg`` and ``seed``.
    """
    out_root = Path(out_root)
    final = out_root / "sequences" / name
    tmp = out_root / ".partial" / name
    if tmp.exists():
        shutil.rmtree(tmp)
    (tmp / "image_2").mkdir(parents=True)
    if cfg.depth:
        (tmp / "depth_2").mkdir()
    sim = prepare(cfg, seed, nthreads=nthreads)
    try:
        write_frames(sim, cfg, seed, tmp, progress=progress, desc=f"sim {name}")
    finally:
        sim.renderer.close()  # its helper processes
    P = np.hstack([sim.camera.K, np.zeros((3, 1))])
    write_kitti_calib(tmp / "calib.txt", KittiCalib({f"P{i}": P for i in range(4)}, np.eye(4)))
    write_times(tmp / "times.txt", np.arange(cfg.frames) / cfg.camera_rate_hz)
    wheel, imu, draw = simulate_sensors(
        sim.t_log, sim.v, sim.omega, sim.gyro_true, cfg.sensors, cfg.vehicle.track_m, _rng(seed, 9)
    )
    write_wheel_csv(tmp / "wheel.csv", wheel)
    write_imu_csv(tmp / "imu.csv", gyro_xy(sim, cfg, seed, imu))
    T_0b = se3_inverse(sim.T_Wb[0]) @ sim.T_Wb
    roll, pitch, yaw = zyx_angles(T_0b[:, :3, :3])
    gt = np.column_stack(
        [sim.t_log, T_0b[:, 0, 3], T_0b[:, 1, 3], T_0b[:, 2, 3], roll, pitch, np.unwrap(yaw), sim.v, sim.omega]
    )
    lines = [",".join(GT_COLUMNS)] + [",".join(repr(float(v)) for v in row) for row in gt]
    atomic_write_text(tmp / "gt_motion.csv", "\n".join(lines) + "\n")
    meta = _meta(cfg, seed, name, sim, draw)
    atomic_write_text(tmp / "meta.yaml", yaml.safe_dump(meta, sort_keys=False, default_flow_style=None))
    # KITTI camera poses: world = camera frame 0
    T_wc = se3_inverse(sim.T_Wc[0]) @ sim.T_Wc
    T_wc[0] = np.eye(4)  # exactly, not up to round-off
    write_kitti_poses(out_root / "poses" / f"{name}.txt", T_wc)
    if final.exists():
        shutil.rmtree(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp.rename(final)
    try:
        (out_root / ".partial").rmdir()
    except OSError:
        pass
    return final


def load_sim_config(path: str | Path | None = None, overrides=()) -> SimConfig:
    """SimConfig from a YAML file (default ``configs/sim/default.yaml``) plus ``key=value`` overrides."""
    path = Path(path) if path is not None else CONFIG_DIR / "default.yaml"
    data = resolve_camera_preset(apply_overrides(load_yaml(path), overrides))
    try:
        return from_dict(SimConfig, data, str(path))
    except ConfigError as e:
        if str(e).startswith(str(path)):
            raise
        raise ConfigError(f"{path}: {e}") from None


def load_preset(name: str, overrides=()) -> PresetConfig:
    """PresetConfig ``configs/sim/presets/<name>.yaml``; overrides address the sim section
    (``camera.width=320``) unless prefixed with ``preset.`` (``preset.count=2``)."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r} (choose from {', '.join(PRESETS)})")
    path = CONFIG_DIR / "presets" / f"{name}.yaml"
    data = load_yaml(path)
    top = [o[len("preset.") :] for o in overrides if o.startswith("preset.")]
    sim = [o for o in overrides if not o.startswith("preset.")]
    data = apply_overrides(data, top)
    data["sim"] = resolve_camera_preset(apply_overrides(data.get("sim") or {}, sim))
    try:
        return from_dict(PresetConfig, data, str(path))
    except ConfigError as e:
        raise InputFileError(path, str(e)) from None


def preset_sequences(preset: PresetConfig) -> list[tuple[str, int]]:
    """(name, seed) of each sequence of a preset."""
    return [(f"{preset.name0 + k:02d}", preset.seed0 + k) for k in range(preset.count)]


def render_preset(
    name: str, out_root: str | Path, overrides=(), *, force: bool = False, nthreads: int = 0
) -> list[Path]:
    """Render every sequence of a preset, skipping those already complete (resumable).

    Also writes ``out_root/splits/<name>.txt`` listing the preset's sequence names.
    """
    preset = load_preset(name, overrides)
    out_root = Path(out_root)
    seqs = preset_sequences(preset)
    paths = []
    for seq_name, seed in progress_bar(seqs, desc=f"preset {name}", unit="seq"):
        if not force and is_complete(out_root, seq_name, seed, preset.sim):
            paths.append(out_root / "sequences" / seq_name)
            continue
        paths.append(simulate(preset.sim, out_root, seq_name, seed, nthreads=nthreads))
    atomic_write_text(out_root / "splits" / f"{name}.txt", "".join(f"{s}\n" for s, _ in seqs))
    return paths
