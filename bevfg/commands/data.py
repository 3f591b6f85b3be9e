"""Inspect datasets on disk: KITTI odometry and raw, the simulator's output, NCLT, Oxford RobotCar.

  bevfg data check DIR    DIR is one sequence or a dataset root (every sequence under it,
                          e.g. OUT/sequences/*, an NCLT root, an Oxford root). Reports frames,
                          time span and rate, camera (size, K, height, optical axis), ground-truth
                          coverage and path length, wheel/IMU logs, depth maps, unreadable
                          images, and what is missing. By default every image's header is read
                          and 10 images spread over the sequence are decoded (--images all
                          decodes every one); the report says how many were looked at. Exit
                          status 1 if a sequence cannot be opened or has unreadable images.
  bevfg data list DIR     the sequence directories under DIR and their layout (an error if none).

Reader options (crop/resize, NCLT camera/rotation, Oxford camera, tolerances) are passed as
key=value pairs, e.g. `bevfg data check /data/nclt/images/2012-01-08 camera=Cam4 gt_tolerance=0.02`.
"""

from __future__ import annotations

import argparse
import json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True)
    check = sub.add_parser("check", help="report what a sequence or dataset root holds and lacks")
    check.add_argument("dir", help="sequence directory or dataset root")
    check.add_argument(
        "--images",
        choices=("none", "ends", "sample", "all"),
        default="sample",
        help="which images to check: none; decode the first and last; read every header and decode "
        "10 spread over the sequence (default); or decode all",
    )
    check.add_argument("--json", action="store_true", help="print the reports as JSON")
    check.add_argument("options", nargs="*", help="reader options as key=value (YAML values)")
    lst = sub.add_parser("list", help="list the sequences under a dataset root")
    lst.add_argument("dir", help="dataset root")


def _reader_options(pairs: list[str]) -> dict:
    import yaml

    from bevfg.errors import ConfigError

    out = {}
    for p in pairs:
        key, sep, value = p.partition("=")
        if not sep or not key:
            raise ConfigError(f"reader option {p!r} is not key=value")
        v = yaml.safe_load(value)
        out[key] = tuple(v) if isinstance(v, list) else v
    return out


def _images_summary(reports) -> str:
    """What the "OK" covers: how many of the images were looked at, and how many decoded."""
    frames = sum(r.frames for r in reports)
    looked = sum(r.images_looked_at for r in reports)
    decoded = sum(r.images_checked for r in reports)
    text = f"{looked} of {frames} images looked at, {decoded} decoded"
    return text if looked == frames else f"{text}; {frames - looked} images not checked"


def run(args: argparse.Namespace) -> int:
    from bevfg.data.check import ImageCheck, check_path, format_report, report_dict
    from bevfg.data.detect import detect_layout, list_sequences
    from bevfg.errors import BevfgError

    if args.action == "list":
        dirs = list_sequences(args.dir)
        if not dirs:
            raise BevfgError(f"{args.dir}: no sequence found (KITTI/sim, KITTI raw, NCLT or Oxford layout)")
        for d in dirs:
            print(f"{detect_layout(d):<7} {d}")
        return 0
    reports = check_path(args.dir, ImageCheck(args.images), **_reader_options(args.options))
    if args.json:
        print(json.dumps([report_dict(r) for r in reports], indent=2))
    else:
        print("\n\n".join(format_report(r) for r in reports))
        n_ok = sum(r.ok for r in reports)
        print(f"\n{n_ok}/{len(reports)} sequences OK ({_images_summary(reports)})")
    return 0 if all(r.ok for r in reports) else 1
