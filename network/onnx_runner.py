"""Run the exported encoder/matcher pair with onnxruntime (CPU), torch-free at run time.

:class:`OnnxOdometry` mirrors :class:`network.model.BEVOdometryNet`: ``encode(images)``
returns a :class:`OnnxMaps` of numpy arrays, ``match(maps_i, maps_j)`` an
:class:`OnnxPose` with the same fields as ``PoseEstimate`` (numpy).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

from bevfg.errors import InputFileError, require_file

__all__ = ["OnnxMaps", "OnnxOdometry", "OnnxPose"]

_ENC_OUT = ("w_pos", "w_valid", "desc")
_MATCH_IN = ("w_pos_i", "w_valid_i", "desc_i", "w_pos_j", "w_valid_j", "desc_j")


class OnnxMaps(NamedTuple):
    """BEV maps (numpy float32): w_pos, w_valid (B, 1, rows, cols), desc (B, 248, rows, cols)."""

    w_pos: np.ndarray
    w_valid: np.ndarray
    desc: np.ndarray


class OnnxPose(NamedTuple):
    """``match`` output (numpy); see :class:`network.model.PoseEstimate` for meanings and shapes."""

    T_ij: np.ndarray
    cov: np.ndarray
    ok: np.ndarray
    kpts_i: np.ndarray
    kpts_j: np.ndarray
    weights: np.ndarray
    score: np.ndarray


#: The shared CPU arena's first region (address space; only the pages used become resident).
ARENA_INITIAL_BYTES = 256 << 20
_shared_arena = False  # whether this process has registered the shared arena


def _register_shared_arena(ort) -> bool:
    """Register one CPU arena for the sessions of this process that ask for it (once; idempotent).

    By default each session has an arena of its own that starts at 1 MiB and grows by regions of
    doubling size: the encoder's activation sizes follow the points its lift keeps, so a later
    frame may fit none of the freed blocks, and the arena adds another region (~60 MiB at a
    time over a run), never returned. One region large enough for the encoder's and matcher's
    activations together, growing by what is asked beyond it, is reused instead (freed blocks
    coalesce within a region, not across regions). Returns False where onnxruntime cannot
    register one (the sessions then keep their own arenas; results are the same either way).
    """
    global _shared_arena
    if not _shared_arena:
        try:
            info = ort.OrtMemoryInfo("Cpu", ort.OrtAllocatorType.ORT_ARENA_ALLOCATOR, 0, ort.OrtMemType.DEFAULT)
            same_as_requested = 1  # the arena's extend strategy (0: next power of two)
            ort.create_and_register_allocator(info, ort.OrtArenaCfg(0, same_as_requested, ARENA_INITIAL_BYTES, -1))
        except Exception:  # onnxruntime raises its own types (e.g. an arena already registered by other code)
            return False
        _shared_arena = True
    return True


def _session_options(ort, threads: int, spin: bool):
    """onnxruntime session options: ``threads`` intra-op threads (0 = its default), spinning or not,
    the process's shared CPU arena (:func:`_register_shared_arena`)."""
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL  # (the default, stated)
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL  # one node at a time, each on the intra-op threads
    if threads:
        opts.intra_op_num_threads = threads
    opts.add_session_config_entry("session.intra_op.allow_spinning", "1" if spin else "0")
    # No memory pattern: with it the arena keeps a planned block per run shape beside its
    # chunks (+130 MB resident for the shipped encoder, no measured speed gain; docs/pipeline.md).
    opts.enable_mem_pattern = False
    if _register_shared_arena(ort):
        opts.add_session_config_entry("session.use_env_allocators", "1")
    opts.log_severity_level = 3
    return opts


class OnnxOdometry:
    """The exported network under onnxruntime.

    Args:
        encoder_path, matcher_path: the files written by :func:`network.export.export_onnx`.
        threads: intra-op threads (0 = onnxruntime's default, one per physical core).
        spin: let idle worker threads busy-wait for the next op (onnxruntime's default). Off
            here: the front end runs between image decoding and the graph, and on a shared
            or loaded CPU the spinning threads take time from everything else (measured in
            docs/pipeline.md, "Throughput").
        deterministic: run the encoder on one intra-op thread (``threads`` then sets the
            matcher's only). With several, its ScatterND adds the splat's points in an order that
            varies between runs (BEV features differ by up to ~1e-2, steps in the 6th digit, the
            graph's results in the second decimal); with one, the same input gives the same
            bits (docs/pipeline.md, "Determinism"). The matcher is deterministic at any count.
    """

    def __init__(
        self,
        encoder_path: str | Path,
        matcher_path: str | Path,
        threads: int = 0,
        spin: bool = False,
        deterministic: bool = True,
    ):
        import onnxruntime as ort

        enc, mat = require_file(encoder_path, "ONNX encoder"), require_file(matcher_path, "ONNX matcher")
        providers = ["CPUExecutionProvider"]
        enc_threads = 1 if deterministic else threads
        try:
            self.encoder = ort.InferenceSession(str(enc), _session_options(ort, enc_threads, spin), providers=providers)
            self.matcher = ort.InferenceSession(str(mat), _session_options(ort, threads, spin), providers=providers)
        except Exception as e:  # onnxruntime raises its own exception types
            raise InputFileError(enc if "encoder" in str(e) else mat, f"cannot load ONNX model: {e}") from None
        self._match_inputs = [i.name for i in self.matcher.get_inputs()]
        #: Whether the encoder takes a per-frame attitude (a network lifted at a given pitch and roll).
        self.needs_attitude = "attitude" in [i.name for i in self.encoder.get_inputs()]
        shape = self.encoder.get_inputs()[0].shape  # [batch, 3, H, W]
        self.image_size = (int(shape[3]), int(shape[2]))  # (width, height)
        meta = Path(enc).with_name("network.json")
        self.meta = json.loads(meta.read_text(encoding="utf-8")) if meta.is_file() else {}
        self._maps_shapes: tuple[tuple[int, ...], ...] | None = None  # of the last encode (release_memory)

    @classmethod
    def from_dir(cls, directory: str | Path, threads: int = 0, spin: bool = False) -> OnnxOdometry:
        """Load ``encoder.onnx`` and ``matcher.onnx`` from one directory."""
        d = Path(directory)
        return cls(d / "encoder.onnx", d / "matcher.onnx", threads, spin)

    def encode(self, images: np.ndarray, attitude: np.ndarray | None = None) -> OnnxMaps:
        """Images (B, 3, H, W) float in [0, 1] (and attitude (B, 2): pitch, roll, radians) -> :class:`OnnxMaps`.

        ``attitude`` is needed by an encoder exported with one and refused by others.
        """
        images = np.ascontiguousarray(images, dtype=np.float32)
        w, h = self.image_size
        if images.ndim != 4 or images.shape[1:] != (3, h, w):
            raise ValueError(f"images must be (B, 3, {h}, {w}), got {images.shape}")
        feeds = {"images": images}
        if self.needs_attitude:
            if attitude is None:
                raise ValueError("this encoder lifts each frame at its attitude: pass encode(images, attitude=(B, 2))")
            attitude = np.ascontiguousarray(attitude, dtype=np.float32)
            if attitude.shape != (len(images), 2):
                raise ValueError(f"attitude must be ({len(images)}, 2), got {attitude.shape}")
            feeds["attitude"] = attitude
        elif attitude is not None:
            raise ValueError("this encoder takes images only (it was exported without an attitude input)")
        # Copied out of the arena: onnxruntime's outputs are views of its buffers, and a window of
        # codes held between runs splits the arena's free space, which a later run's activations
        # then do not fit (+55 MiB at one frame of the demo world; docs/pipeline.md, "Memory").
        maps = OnnxMaps(*(np.array(a, copy=True) for a in self.encoder.run(list(_ENC_OUT), feeds)))
        self._maps_shapes = tuple(a.shape for a in maps)
        return maps

    def match(self, maps_i: OnnxMaps, maps_j: OnnxMaps) -> OnnxPose:
        """Relative pose T_ij (pose of j seen from i) of two batches of maps."""
        feeds = dict(zip(_MATCH_IN, (*maps_i, *maps_j), strict=True))
        # (w_pos_j is unused by the matcher, and the exporter drops unused inputs.)
        feeds = {k: np.ascontiguousarray(feeds[k], dtype=np.float32) for k in self._match_inputs}
        return OnnxPose(*self.matcher.run(list(OnnxPose._fields), feeds))

    def release_memory(self) -> None:
        """Give the free part of the shared CPU arena back to the system; encode and match go on working.

        ONNX Runtime shrinks an arena only at the end of a run that asks for it (the run option
        ``memory.enable_memory_arena_shrinkage``), freeing each region no tensor occupies: here one
        matcher run, the smaller graph, on zero maps of the last encode's shapes (its result
        unused). After the last frame of a run this returns the encoder's activations (~130 MiB
        resident with the shipped model) to the system before the run's plots. The arena grows
        again on the next encode. Nothing to do before the first encode.
        """
        import onnxruntime as ort

        if self._maps_shapes is None:
            return
        zeros = OnnxMaps(*(np.zeros(shape, np.float32) for shape in self._maps_shapes))
        feeds = dict(zip(_MATCH_IN, (*zeros, *zeros), strict=True))
        feeds = {k: feeds[k] for k in self._match_inputs}
        opts = ort.RunOptions()
        opts.add_run_config_entry("memory.enable_memory_arena_shrinkage", "cpu:0")
        self.matcher.run(None, feeds, opts)

    def __call__(self, img_i: np.ndarray, img_j: np.ndarray) -> OnnxPose:
        return self.match(self.encode(img_i), self.encode(img_j))
