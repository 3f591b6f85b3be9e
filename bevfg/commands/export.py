"""Export a training checkpoint as a model directory: ONNX encoder + matcher and a model card.

OUT gets model.pt (weights and configs, no optimiser state), encoder.onnx and
matcher.onnx (run by ONNX Runtime; the camera's voxel indices are baked in) and
model_card.json. --camera SEQUENCE_DIR exports for another sequence's camera.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="training checkpoint (runs/NAME/final.ckpt) or model.pt")
    parser.add_argument("--out", required=True, help="model directory to write (e.g. models/NAME)")
    parser.add_argument("--camera", default=None, help="export for the camera of this sequence directory")
    parser.add_argument(
        "--stride",
        type=int,
        default=None,
        help="frame stride the model is meant to run at (the card's recommended_stride, what `bevfg run` "
        "uses without --stride); default: that of the model a fine-tuning run started from, else 1",
    )
    parser.add_argument(
        "--force", action="store_true", help="write into a non-empty OUT (an earlier export's files are replaced)"
    )


def run(args: argparse.Namespace) -> int:
    from bevfg.commands.outdir import check_out_dir
    from bevfg.errors import BevfgError
    from network.package import package_model

    check_out_dir(args.out, "export", args.force)
    camera = None
    if args.camera:
        from bevfg.data import open_sequence

        camera = open_sequence(args.camera).camera
    if args.stride is not None and args.stride < 1:
        raise BevfgError(f"--stride must be >= 1, got {args.stride}")
    extra = None if args.stride is None else {"recommended_stride": int(args.stride)}
    out = package_model(args.checkpoint, args.out, camera=camera, extra_card=extra)
    print(f"model written to {out} (model.pt, encoder.onnx, matcher.onnx, model_card.json)")
    return 0
