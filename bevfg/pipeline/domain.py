"""Whether a learned model's training domain covers a sequence (``--frontend auto``).

A shipped model's ``model_card.json`` (or a checkpoint directory's ``network.json``) records
the camera it was trained for and the sequences it was trained on. :func:`check_domain`
compares that with the run's sequence on what the card and the sequence both say:

- field of view: the angles of the image's left, right, top and bottom edges from the optical
  axis, of the sequence's camera as the network sees it (cropped by its ``crop_top``, as the
  card's camera is), each within ``fov_rel_tol`` of the trained field of view (the network
  resizes images, so pixel counts do not matter, the angles do);
- mounting: camera height over the ground within ``height_rel_tol``, pitch and roll within
  ``angle_tol_deg`` (the simulator's vibration is 0.25° rms: a trained model has seen ±1°);
- scene: a model trained only on simulator worlds is out of its domain on real footage, one
  trained only on real footage on a simulator world (one trained on both covers both);
- image colour: grey images for a model trained on colour ones, or colour for one trained on
  grey renders (the worlds' ``meta.yaml`` says which, where they exist here; the simulator's
  default look is colour): an input it never saw.

Each check gives a :class:`DomainCheck`; the model is in its domain when every check passes.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bevfg.errors import BevfgError, InputFileError
from bevfg.types import Camera

__all__ = [
    "DomainCheck",
    "ModelDomain",
    "check_domain",
    "edges_deg",
    "image_is_grey",
    "model_domain",
    "mounting",
    "network_view",
    "summary",
]


@dataclass(frozen=True)
class ModelDomain:
    """What a model was trained on: its camera and its scene source ("sim", "real" or "unknown")."""

    camera: Camera | None  # the network's input camera (after its crop and resize)
    crop_top: float  # fraction of the source image's rows the network cuts from the top
    scene: str
    sources: tuple[str, ...]  # the training data entries as the card lists them
    colour: bool | None  # whether its training images were colour (None: unknown)


@dataclass(frozen=True)
class DomainCheck:
    """One comparison of the model's training domain with the sequence."""

    name: str
    ok: bool
    detail: str


def _camera(d: dict | None) -> Camera | None:
    if not d:
        return None
    K, T = np.asarray(d["K"], dtype=np.float64), np.asarray(d["T_body_cam"], dtype=np.float64)
    return Camera(K, T, int(d["width"]), int(d["height"]))


def _is_sim(entry: str) -> bool:
    """Whether a training data entry (a sequence, a dataset root or a glob of either) is the simulator's.

    A ``sim`` path segment says so; so does a ``meta.yaml`` (the simulator's record) in the
    sequence, or in the sequences of a root, where the entry exists here.
    """
    return "sim" in Path(entry).parts or next(_meta_files(entry), None) is not None


def _meta_files(entry: str) -> Iterator[Path]:
    """The simulator's ``meta.yaml`` records of a training data entry, where it exists here (lazily)."""
    import glob

    dirs = [Path(d) for d in (glob.glob(entry) if glob.has_magic(entry) else [entry])]
    marks = ("meta.yaml", "*/meta.yaml", "sequences/*/meta.yaml")
    return (f for d in dirs if d.is_dir() for m in marks for f in d.glob(m))


def _sim_colour(sources: tuple[str, ...]) -> bool | None:
    """Whether a simulator model's training images were colour: from the worlds' ``meta.yaml``
    (``grey``) where they exist here; True (the simulator's default look) when none can be read;
    None when the worlds mix grey and colour."""
    import yaml

    greys = set()
    for f in (f for s in sources for f in _meta_files(s)):
        try:
            greys.add(bool((yaml.safe_load(f.read_text()) or {}).get("grey", False)))
        except (OSError, yaml.YAMLError):
            continue
    if not greys:
        return True
    return None if len(greys) == 2 else not greys.pop()


def _scene_of(sources: tuple[str, ...]) -> str:
    """ "sim" when every training entry is the simulator's, "real" when none is, else "mixed" ("unknown": none)."""
    if not sources:
        return "unknown"
    sim = [_is_sim(s) for s in sources]
    return "sim" if all(sim) else "real" if not any(sim) else "mixed"


def _from_record(card: dict, where) -> ModelDomain:
    """The domain in a model card, ``network.json`` or checkpoint dict (keys ``camera``, ``network_config``
    or ``config``, ``training.config.data.train`` or ``train_config.data.train``); ``where`` names it in errors."""
    try:
        camera = _camera(card.get("camera"))
    except (KeyError, TypeError, ValueError) as e:
        raise InputFileError(where, f"camera entry malformed: {e}") from None
    train_cfg = (card.get("training") or {}).get("config") or card.get("train_config") or {}
    sources = tuple(str(s) for s in (train_cfg.get("data") or {}).get("train", []))
    scene = _scene_of(sources)
    net = card.get("network_config") or card.get("config") or {}
    crop = float(net.get("crop_top", 0.0))
    return ModelDomain(camera, crop, scene, sources, _sim_colour(sources) if scene == "sim" else None)


def model_domain(model: str | Path) -> ModelDomain:
    """The training domain recorded with ``model`` (a model directory or a checkpoint file).

    A directory: its ``model_card.json`` (camera and training data) or, lacking it,
    ``network.json`` (camera only; scene unknown). A checkpoint file: its own record (loaded
    with torch). Raises InputFileError naming a file that cannot be read.
    """
    model = Path(model)
    if model.is_file():
        from network.checkpoint import load_checkpoint

        try:  # torch's safe unpickler: a checkpoint carrying code is refused before any of it runs
            ckpt = load_checkpoint(model)
        except BevfgError:
            raise
        except Exception as e:  # any unreadable checkpoint is the same input error
            raise InputFileError(model, f"not a readable checkpoint: {e}") from None
        return _from_record(ckpt, model)
    for name in ("model_card.json", "network.json"):
        path = model / name
        if not path.is_file():
            continue
        try:
            card = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise InputFileError(path, f"not readable JSON: {e}") from None
        return _from_record(card, path)
    return ModelDomain(None, 0.0, "unknown", (), None)


def edges_deg(c: Camera) -> tuple[float, float, float, float]:
    """Angles (left, right, top, bottom), degrees, of the image's outer pixel edges from the optical axis."""
    K = np.asarray(c.K, dtype=np.float64)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    a = np.arctan([(-0.5 - cx) / fx, (c.width - 0.5 - cx) / fx, (-0.5 - cy) / fy, (c.height - 0.5 - cy) / fy])
    return tuple(float(v) for v in np.degrees(a))


def network_view(camera: Camera, crop_top: float) -> Camera:
    """``camera`` cropped as a network with ``crop_top`` crops its images (rows ``round(crop_top * height)``)."""
    from bevfg.data.base import crop_camera

    top = round(float(crop_top) * camera.height)
    return crop_camera(camera, 0, top, camera.width, camera.height - top) if top else camera


def mounting(c: Camera) -> tuple[float, float, float]:
    """(height m, pitch down deg, roll deg) of the camera over the body's ground plane."""
    T = np.asarray(c.T_body_cam, dtype=np.float64)
    axis, right = T[:3, 2], T[:3, 0]  # optical axis and image x axis in the body frame
    return float(T[2, 3]), float(np.degrees(-np.arcsin(axis[2]))), float(np.degrees(np.arcsin(right[2])))


def image_is_grey(image: np.ndarray) -> bool:
    """Whether an (H, W, 3) image has equal channels (a grey camera replicated to RGB)."""
    im = np.asarray(image)
    return im.ndim == 2 or bool(np.array_equal(im[..., 0], im[..., 1]) and np.array_equal(im[..., 1], im[..., 2]))


def _camera_checks(train: Camera, cam: Camera, fov_rel_tol, height_rel_tol, angle_tol_deg) -> list[DomainCheck]:
    out = []
    et, es = edges_deg(train), edges_deg(cam)
    for axis, sl in (("horizontal", slice(0, 2)), ("vertical", slice(2, 4))):
        (t0, t1), (s0, s1) = et[sl], es[sl]
        ok = max(abs(s0 - t0), abs(s1 - t1)) <= fov_rel_tol * (t1 - t0)
        detail = f"{s0:.1f}°..{s1:.1f}° vs trained {t0:.1f}°..{t1:.1f}°"
        out.append(DomainCheck(f"{axis} field of view", ok, detail))
    (ht, pt, rt), (hs, ps, rs) = mounting(train), mounting(cam)
    out.append(DomainCheck("camera height", abs(hs - ht) <= height_rel_tol * ht, f"{hs:.2f} m vs trained {ht:.2f} m"))
    out.append(DomainCheck("camera pitch", abs(ps - pt) <= angle_tol_deg, f"{ps:.1f}° down vs trained {pt:.1f}°"))
    out.append(DomainCheck("camera roll", abs(rs - rt) <= angle_tol_deg, f"{rs:.1f}° vs trained {rt:.1f}°"))
    return out


def check_domain(
    domain: ModelDomain,
    camera: Camera,
    kind: str,
    grey: bool,
    fov_rel_tol: float = 0.1,
    height_rel_tol: float = 0.1,
    angle_tol_deg: float = 2.0,
) -> list[DomainCheck]:
    """Compare a model's training domain with a sequence -> one :class:`DomainCheck` per property.

    Args:
        domain: from :func:`model_domain`.
        camera: the sequence's camera (native images).
        kind: the sequence reader's kind ("sim" for a simulator world; anything else is real footage).
        grey: whether its images are grey (:func:`image_is_grey` of its first frame).
    An unknown training camera or scene is a failed check: the model is then not known to cover it.
    """
    checks = []
    if domain.camera is None:
        checks.append(DomainCheck("camera", False, "the model records no training camera"))
    else:
        view = network_view(camera, domain.crop_top)
        checks += _camera_checks(domain.camera, view, fov_rel_tol, height_rel_tol, angle_tol_deg)
    scene = "sim" if kind == "sim" else "real"
    if domain.scene == "unknown":
        checks.append(DomainCheck("scene", False, f"{scene} sequence; the model records no training data"))
    else:
        ok = domain.scene in (scene, "mixed")
        checks.append(DomainCheck("scene", ok, f"{scene} sequence vs trained on {domain.scene} ({kind} reader)"))
    if domain.colour is not None:
        seen, trained = ("grey" if grey else "colour"), ("colour" if domain.colour else "grey")
        checks.append(DomainCheck("image colour", seen == trained, f"{seen} images vs trained on {trained}"))
    return checks


def summary(checks: list[DomainCheck]) -> str:
    """One line: the failed checks with their figures, or the names of the checks when all passed."""
    failed = [c for c in checks if not c.ok]
    if not failed:
        return f"{len(checks)} checks pass: " + ", ".join(c.name for c in checks)
    return "; ".join(f"{c.name} {c.detail}" for c in failed)
