"""``bevfg data check``: what a sequence directory (or a dataset root) holds and what it lacks."""

from __future__ import annotations

import enum
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from bevfg.data.base import Sequence
from bevfg.data.detect import list_sequences, open_sequence
from bevfg.errors import BevfgError
from bevfg.geometry import path_length

__all__ = ["ImageCheck", "SequenceReport", "check_path", "check_sequence", "format_report"]


class ImageCheck(enum.Enum):
    """How many images ``check`` decodes."""

    NONE = "none"
    ENDS = "ends"  # the first and the last
    ALL = "all"


@dataclass
class SequenceReport:
    """Findings for one sequence directory (plain data; ``asdict`` gives JSON)."""

    path: str
    ok: bool
    kind: str | None = None
    name: str | None = None
    error: str | None = None
    frames: int = 0
    t_start: float | None = None
    t_end: float | None = None
    span_s: float | None = None
    rate_hz: float | None = None
    camera: dict = field(default_factory=dict)
    gt_frames: int = 0
    gt_coverage: float = 0.0
    gt_path_length_m: float | None = None
    wheel: dict | None = None
    imu: dict | None = None
    depth: bool = False
    images_checked: int = 0
    bad_images: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _log_summary(t: np.ndarray, stamps: np.ndarray) -> dict:
    inside = (t >= stamps[0]) & (t <= stamps[-1]) if len(stamps) else np.zeros(len(t), bool)
    return {
        "samples": len(t),
        "t_start": float(t[0]),
        "t_end": float(t[-1]),
        "rate_hz": float(1.0 / np.median(np.diff(t))) if len(t) > 1 else None,
        "samples_within_frames": int(inside.sum()),
    }


def check_sequence(seq: Sequence, images: ImageCheck = ImageCheck.ENDS) -> SequenceReport:
    """Summarise an opened sequence; decodes the images ``images`` asks for."""
    n = len(seq)
    rep = SequenceReport(path=str(seq.root), ok=True, kind=seq.kind, name=seq.name, frames=n)
    if n:
        rep.t_start, rep.t_end = float(seq.stamps[0]), float(seq.stamps[-1])
        rep.span_s = rep.t_end - rep.t_start
        rep.rate_hz = float(1.0 / np.median(np.diff(seq.stamps))) if n > 1 else None
    c = seq.camera
    rep.camera = {
        "width": c.width,
        "height": c.height,
        "fx": float(c.K[0, 0]),
        "fy": float(c.K[1, 1]),
        "cx": float(c.K[0, 2]),
        "cy": float(c.K[1, 2]),
        "height_above_ground_m": float(c.T_body_cam[2, 3]),
        "optical_axis_in_body": [round(float(v), 4) for v in c.T_body_cam[:3, 2]],
    }
    if seq.gt_poses is not None:
        rep.gt_frames = int(seq.gt_valid.sum())
        rep.gt_coverage = rep.gt_frames / n if n else 0.0
        se2 = seq.gt_se2[seq.gt_valid]
        rep.gt_path_length_m = float(path_length(se2)[-1]) if len(se2) else 0.0
    else:
        rep.missing.append("ground truth")
    if seq.wheel is not None:
        rep.wheel = _log_summary(seq.wheel.t, seq.stamps)
    else:
        rep.missing.append("wheel odometry")
    if seq.imu is not None:
        rep.imu = {**_log_summary(seq.imu.t, seq.stamps), "gyro_axes": "xyz" if seq.imu.three_axis else "z"}
    else:
        rep.missing.append("IMU")
    rep.depth = seq.depth_paths is not None
    if seq.kind == "sim" and not rep.depth:
        rep.missing.append("depth maps (depth_2/)")
    if images is ImageCheck.ALL:
        ids = range(n)
    elif images is ImageCheck.ENDS:
        ids = sorted({0, n - 1}) if n else []
    else:
        ids = []
    try:
        from tqdm import tqdm

        it = tqdm(ids, desc=f"images {seq.name}", leave=False, disable=len(ids) < 200)
    except ImportError:  # pragma: no cover - tqdm is a dependency
        it = ids
    for k in it:
        try:
            seq.image(k)
        except BevfgError as e:
            rep.bad_images.append(str(e))
        rep.images_checked += 1
    if rep.bad_images:
        rep.ok = False
    rep.notes = list(seq.notes)
    return rep


def check_path(path: str | Path, images: ImageCheck = ImageCheck.ENDS, **kw) -> list[SequenceReport]:
    """Check a sequence directory, or every sequence under a dataset root.

    A directory holding no recognisable sequence gives one failed report saying so.
    """
    path = Path(path)
    dirs = list_sequences(path)
    if not dirs:
        return [SequenceReport(path=str(path), ok=False, error="no sequence found (KITTI/sim, NCLT or Oxford layout)")]
    reports = []
    for d in dirs:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the reader's remarks are in seq.notes
            try:
                seq = open_sequence(d, **kw)
            except (BevfgError, ValueError) as e:
                reports.append(SequenceReport(path=str(d), ok=False, error=str(e)))
                continue
        reports.append(check_sequence(seq, images))
    return reports


def _fmt_log(name: str, log: dict | None) -> str:
    if log is None:
        return f"  {name:<13} missing"
    rate = f"{log['rate_hz']:.1f} Hz" if log["rate_hz"] else "-"
    axes = f", gyro {log['gyro_axes']}" if "gyro_axes" in log else ""
    return (
        f"  {name:<13} {log['samples']} samples, {log['t_start']:.3f} .. {log['t_end']:.3f} s ({rate}), "
        f"{log['samples_within_frames']} within the frames' span{axes}"
    )


def format_report(rep: SequenceReport) -> str:
    """Human-readable report of one sequence."""
    if rep.error is not None:
        return f"{rep.path}\n  ERROR: {rep.error}"
    c = rep.camera
    lines = [
        f"{rep.path}  [{rep.kind} {rep.name}]",
        f"  frames        {rep.frames}, {rep.t_start:.3f} .. {rep.t_end:.3f} s "
        f"(span {rep.span_s:.2f} s, {rep.rate_hz or 0:.2f} Hz)",
        f"  camera        {c['width']}x{c['height']}, fx {c['fx']:.2f} fy {c['fy']:.2f} cx {c['cx']:.2f} "
        f"cy {c['cy']:.2f}, {c['height_above_ground_m']:.2f} m above ground, optical axis (body) "
        f"{c['optical_axis_in_body']}",
    ]
    if rep.gt_path_length_m is not None:
        lines.append(
            f"  ground truth  {rep.gt_frames}/{rep.frames} frames ({100 * rep.gt_coverage:.1f} %), "
            f"path length {rep.gt_path_length_m:.2f} m (SE(2))"
        )
    else:
        lines.append("  ground truth  missing")
    lines.append(_fmt_log("wheel", rep.wheel))
    lines.append(_fmt_log("imu", rep.imu))
    lines.append(f"  depth maps    {'yes' if rep.depth else 'no'}")
    lines.append(f"  images        {rep.images_checked} decoded, {len(rep.bad_images)} unreadable")
    lines += [f"    BAD: {b}" for b in rep.bad_images]
    if rep.missing:
        lines.append(f"  missing       {', '.join(rep.missing)}")
    lines += [f"  note: {n}" for n in rep.notes]
    return "\n".join(lines)


def report_dict(rep: SequenceReport) -> dict:
    """JSON-ready dict of a report."""
    return asdict(rep)
