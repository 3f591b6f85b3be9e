"""ONNX pairs for any camera: exported on first use and cached on disk.

The encoder graph bakes in the camera's voxel indices and ground prior
(:mod:`network.export`), so a model directory's ``encoder.onnx`` only serves the camera it
was exported for. :func:`cached_onnx_pair` exports the pair for another camera from the
model's weights and keeps it under the cache root, keyed by everything the graphs bake in:

- the model (``model_id``: the SHA-256 of its ``model.pt``) and its network config
  (input size, crop, lifting and attitude settings) and ``use_valid``;
- the camera at the network input (intrinsics and ``T_body_cam`` rounded to 1e-9,
  width and height);
- the export code (a hash of the ``network`` package's sources), the torch version and
  the opset, so a code or exporter change exports afresh.

Cache root: ``$BEVFG_CACHE`` if set, else ``$XDG_CACHE_HOME/bevfg`` (``~/.cache/bevfg``);
pairs live in ``ROOT/onnx/KEY/`` (``encoder.onnx``, ``matcher.onnx``, ``network.json``,
``key.json``: what the key was made of). Each pair is exported into a temporary directory
beside its target and renamed into place in one step, so a reader sees a complete pair or
none; when two processes export the same key at once, the first rename wins and the other
process discards its copy and uses the winner's.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from bevfg.config import to_dict
from bevfg.errors import BevfgError
from bevfg.types import Camera
from network.export import ENCODER_FILE, MATCHER_FILE, OPSET, export_onnx
from network.inference import file_sha256
from network.model import BEVOdometryNet

__all__ = ["CachedPair", "cache_key", "cache_root", "cached_onnx_pair", "file_sha256"]

#: Bumped when the cache layout or the key's meaning changes.
CACHE_FORMAT = 1
PAIR_FILES = (ENCODER_FILE, MATCHER_FILE, "network.json")
_announced: set[Path] = set()  # pairs whose location this process has printed


class CachedPair(NamedTuple):
    """A cached ONNX pair: its directory and whether this call exported it."""

    directory: Path
    exported: bool


def cache_root() -> Path:
    """``$BEVFG_CACHE``, else ``$XDG_CACHE_HOME/bevfg``, else ``~/.cache/bevfg``."""
    if os.environ.get("BEVFG_CACHE"):
        return Path(os.environ["BEVFG_CACHE"]).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "bevfg"


def _code_hash() -> str:
    """SHA-256 of the ``network`` package's Python sources (what defines the exported graphs)."""
    h = hashlib.sha256()
    for p in sorted(Path(__file__).resolve().parent.glob("*.py")):
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def _rounded(a) -> list:
    return (np.round(np.asarray(a, dtype=np.float64), 9) + 0.0).tolist()  # + 0.0: no -0.0 in the key


def cache_key(net: BEVOdometryNet, camera: Camera, model_id: str) -> tuple[str, dict]:
    """(key, the document it hashes) of ``net``'s pair for ``camera`` (the camera at the network input)."""
    doc = {
        "format": CACHE_FORMAT,
        "model": model_id,
        "network_config": to_dict(net.cfg),
        "use_valid": bool(net.use_valid),
        "camera": {
            "K": _rounded(camera.K),
            "T_body_cam": _rounded(camera.T_body_cam),
            "width": int(camera.width),
            "height": int(camera.height),
        },
        "code": _code_hash(),
        "torch": torch.__version__,
        "opset": OPSET,
    }
    key = hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:24]
    return key, doc


def _complete(d: Path) -> bool:
    return all((d / f).is_file() for f in PAIR_FILES)


def _export_into(tmp: Path, net: BEVOdometryNet, camera: Camera, doc: dict) -> None:
    """Export ``net`` lifted for ``camera`` into ``tmp`` (plus key.json)."""
    net = copy.deepcopy(net)
    net.set_camera(camera)
    export_onnx(net, tmp)
    (tmp / "key.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")


def _publish(tmp: Path, target: Path) -> bool:
    """Rename ``tmp`` to ``target`` (one step); False if another process's complete pair is there first."""
    try:
        os.rename(tmp, target)  # fails on POSIX and Windows alike when target exists and is not empty
        return True
    except OSError:
        if not _complete(target):
            raise
        shutil.rmtree(tmp, ignore_errors=True)
        return False


def _discard_incomplete(target: Path) -> None:
    """Move a damaged pair (files missing) out of the way; another process may have done it."""
    trash = target.with_name(f".{target.name}.{os.getpid()}.stale")
    try:
        os.rename(target, trash)
    except OSError:
        return
    shutil.rmtree(trash, ignore_errors=True)


def cached_onnx_pair(
    net: BEVOdometryNet, camera: Camera, model_id: str, root: str | Path | None = None, announce: bool = True
) -> CachedPair:
    """The directory of ``net``'s ONNX pair for ``camera``, exported now if the cache lacks it.

    Args:
        net: the model (its own camera is ignored; ``net`` is not changed).
        camera: the camera at the network input (``network.dataset.input_camera``).
        model_id: identifies the weights (:func:`file_sha256` of the model.pt).
        root: cache root (default :func:`cache_root`).
        announce: print the pair's location to stderr (once per pair and process).
    """
    key, doc = cache_key(net, camera, model_id)
    base = Path(root) if root is not None else cache_root()
    target = base / "onnx" / key
    exported, seconds = False, 0.0
    if not _complete(target):
        if target.exists():
            _discard_incomplete(target)
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{key}.", suffix=".tmp", dir=target.parent))
        except OSError as e:
            raise BevfgError(
                f"{target.parent}: cannot write the ONNX cache ({e.strerror}); set BEVFG_CACHE to a writable "
                "directory, or export a pair for this camera with 'bevfg export CHECKPOINT --camera SEQUENCE_DIR'"
            ) from None
        t0 = time.perf_counter()
        try:
            _export_into(tmp, net, camera, doc)
            exported = _publish(tmp, target)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        seconds = time.perf_counter() - t0
    if announce and target not in _announced:
        _announced.add(target)
        how = f"exported for this camera in {seconds:.1f} s to" if exported else "for this camera from the cache"
        print(f"ONNX pair {how} {target} (BEVFG_CACHE sets the cache root)", file=sys.stderr)
    return CachedPair(target, exported)
