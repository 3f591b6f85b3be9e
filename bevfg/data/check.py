"""``bevfg data check``: what a sequence directory (or a dataset root) holds and what it lacks."""

from __future__ import annotations

import enum
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from bevfg.data.base import Sequence
from bevfg.data.detect import list_sequences, open_sequence
from bevfg.errors import BevfgError, InputFileError
from bevfg.geometry import path_length

__all__ = [
    "SAMPLE_DECODES",
    "ImageCheck",
    "SequenceReport",
    "check_path",
    "check_sequence",
    "format_image_counts",
    "format_report",
    "read_image_header",
]


class ImageCheck(enum.Enum):
    """Which images ``check`` looks at."""

    NONE = "none"
    ENDS = "ends"  # decode the first and the last
    SAMPLE = "sample"  # read every image's header (format, size, PNG checksums); decode SAMPLE_DECODES spread out
    ALL = "all"  # decode every image


#: Images ``ImageCheck.SAMPLE`` decodes, evenly spread from the first to the last.
SAMPLE_DECODES = 10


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
    image_check: str = ImageCheck.SAMPLE.value
    headers_checked: int = 0  # images whose header was read (ImageCheck.SAMPLE: all of them)
    images_checked: int = 0  # images decoded
    images_looked_at: int = 0  # distinct images examined either way; the rest were not checked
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


def _decode_ids(n: int, images: ImageCheck) -> list[int]:
    """The frames ``images`` decodes out of ``n``."""
    if n == 0 or images is ImageCheck.NONE:
        return []
    if images is ImageCheck.ALL:
        return list(range(n))
    if images is ImageCheck.ENDS:
        return sorted({0, n - 1})
    return sorted({int(k) for k in np.linspace(0, n - 1, min(n, SAMPLE_DECODES)).round()})


def read_image_header(path: Path) -> tuple[int, int]:
    """``(width, height)`` of an image file from its header, without decoding the pixels.

    PNG chunk checksums are verified too, so a truncated or damaged PNG is caught. Raises
    InputFileError naming the file when it is missing or not a readable image.
    """
    from PIL import Image  # Pillow: a dependency of matplotlib

    if not path.is_file():
        raise InputFileError(path, "image file is missing")
    try:
        with Image.open(path) as im:
            size = im.size
            im.verify()
    except Exception:  # Pillow raises OSError, SyntaxError, ValueError... for damaged files
        raise InputFileError(path, "image header unreadable (corrupt, truncated or not an image)") from None
    return size


def _progress(ids, what: str):
    from bevfg.progress import progress_bar

    return progress_bar(ids, desc=what, leave=False, disable=len(ids) < 200)


def _check_images(seq: Sequence, images: ImageCheck, rep: SequenceReport) -> None:
    """Read the headers and decode the frames ``images`` asks for, recording the unreadable ones in ``rep``."""
    n = len(seq)
    rep.image_check = images.value
    bad: dict[int, str] = {}
    header_ids = list(range(n)) if images is ImageCheck.SAMPLE else []
    first_size = None
    for k in _progress(header_ids, f"headers {seq.name}"):
        path = seq.image_path(k)
        try:
            size = read_image_header(path)
        except BevfgError as e:
            bad[k] = str(e)
            continue
        first_size = first_size or size
        if size != first_size:
            bad[k] = (
                f"{path}: image is {size[0]}x{size[1]}, the sequence's other images are {first_size[0]}x{first_size[1]}"
            )
    decode_ids = [k for k in _decode_ids(n, images) if k not in bad]
    for k in _progress(decode_ids, f"images {seq.name}"):
        try:
            seq.image(k)
        except BevfgError as e:
            bad[k] = str(e)
    rep.headers_checked = len(header_ids)
    rep.images_checked = len(decode_ids)
    rep.images_looked_at = len(set(header_ids) | set(decode_ids))
    rep.bad_images = [bad[k] for k in sorted(bad)]


def check_sequence(seq: Sequence, images: ImageCheck = ImageCheck.SAMPLE) -> SequenceReport:
    """Summarise an opened sequence; reads and decodes the images ``images`` asks for."""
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
    _check_images(seq, images, rep)
    if rep.bad_images:
        rep.ok = False
    rep.notes = list(seq.notes)
    return rep


def check_path(path: str | Path, images: ImageCheck = ImageCheck.SAMPLE, **kw) -> list[SequenceReport]:
    """Check a sequence directory, or every sequence under a dataset root.

    A directory holding no recognisable sequence gives one failed report saying so.
    """
    path = Path(path)
    dirs = list_sequences(path)
    if not dirs:
        error = "no sequence found (KITTI/sim, KITTI raw, NCLT or Oxford layout)"
        return [SequenceReport(path=str(path), ok=False, error=error)]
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
    lines.append(f"  images        {format_image_counts(rep)}")
    lines += [f"    BAD: {b}" for b in rep.bad_images]
    if rep.missing:
        lines.append(f"  missing       {', '.join(rep.missing)}")
    lines += [f"  note: {n}" for n in rep.notes]
    return "\n".join(lines)


def format_image_counts(rep: SequenceReport) -> str:
    """How many of a sequence's images were looked at, and how, and what was found."""
    if rep.image_check == ImageCheck.NONE.value:
        return "not checked (--images none)"
    how = [f"headers of {rep.headers_checked}"] if rep.headers_checked else []
    how.append(f"{rep.images_checked} decoded")
    bad = len(rep.bad_images)
    return (
        f"{rep.images_looked_at} of {rep.frames} looked at ({', '.join(how)}): "
        f"{rep.images_looked_at - bad} OK, {bad} unreadable"
    )


def report_dict(rep: SequenceReport) -> dict:
    """JSON-ready dict of a report."""
    return asdict(rep)
