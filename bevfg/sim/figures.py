"""Pictures of the simulator for the docs: rendered frames and a top view of the route over the map.

    .venv/bin/python -m bevfg.sim.figures --out docs/img [--real KITTI_FRAME.png]

writes ``sim_frames.png`` (frames of several seeds, also a sloped world and the rear
camera), ``sim_topview.png`` (roads, buildings, trees, parked cars, the driven path
coloured by speed, and the speed profile) and, given a real KITTI grey frame, ``sim_vs_real.png``
(renders of the ``train_kitti`` look beside it).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from bevfg.sim.camera import shutter_pose
from bevfg.sim.mesh import Mat
from bevfg.sim.sequence import load_preset, load_sim_config, prepare


def frames_figure(path: Path, tile=(320, 96)) -> Path:
    """A grid of rendered frames: 4 seeds, a 6 % slope world and a rear-facing camera."""
    cases = [
        (9001, [], "seed 9001"),
        (9002, [], "seed 9002"),
        (9003, [], "seed 9003"),
        (9004, [], "seed 9004"),
        (9005, ["world.slope=0.06"], "slope 6 %"),
        (9006, ["camera.facing=rear"], "rear camera"),
    ]
    tiles = []
    for seed, ov, label in cases:
        cfg = load_sim_config(None, ["frames=120", *ov])
        sim = prepare(cfg, seed)
        f = 100
        rgb, _ = sim.renderer.render(sim.T_Wc[f], f / cfg.camera_rate_hz, np.random.default_rng(0))
        img = cv2.resize(rgb, tile, interpolation=cv2.INTER_AREA)
        cv2.putText(img, label, (4, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(img)
    rows = [np.concatenate(tiles[k : k + 3], 1) for k in range(0, len(tiles), 3)]
    grid = np.concatenate(rows, 0)
    grid = (grid // 4) * 4 + 2  # fewer levels: a smaller PNG, invisible at this size
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return path


def _label(img: np.ndarray, text: str) -> np.ndarray:
    """``img`` with ``text`` in white on a black strip at its top left."""
    img = np.ascontiguousarray(img)
    (w, h), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.33, 1)
    img[: h + 6, : w + 6] = 0
    cv2.putText(img, text, (3, h + 2), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def sim_vs_real_figure(path: Path, real: Path, tile=(320, 97)) -> Path:
    """One real KITTI grey frame beside renders of the ``train_kitti`` preset (KITTI's grey camera,
    shadows, camera effects) of several seeds, and the same camera in the plain colour look."""
    kitti = cv2.imread(str(real), cv2.IMREAD_GRAYSCALE)
    if kitti is None:
        raise FileNotFoundError(f"{real}: not a readable image")
    tiles = [
        _label(
            cv2.cvtColor(cv2.resize(kitti, tile, interpolation=cv2.INTER_AREA), cv2.COLOR_GRAY2RGB),
            "real: KITTI (CC BY-NC-SA 3.0)",
        )
    ]
    cases = [
        (4300, 100, [], "sim, train_kitti look"),
        (4301, 100, [], "sim, train_kitti look"),
        (4302, 100, [], "sim, train_kitti look"),
        (4304, 100, [], "sim, train_kitti look"),
        (4300, 100, ["render.shadows=false", "effects.enabled=false", "camera.grey=false"], "sim, plain look (before)"),
    ]
    for seed, f, ov, label in cases:
        sim = prepare(load_preset("train_kitti", ["frames=120", *ov]).sim, seed)
        r = sim.renderer
        T_open = shutter_pose(sim, f, r.effects.shutter_s, 100.0) if r.effects.shutter_s > 0 else None
        img, _ = r.render(sim.T_Wc[f], f / 10, np.random.default_rng(f), T_open)
        r.close()
        img = img if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
        tiles.append(_label(cv2.resize(img, tile, interpolation=cv2.INTER_AREA), f"{label}, seed {seed}"))
    grid = np.concatenate([np.concatenate(tiles[k : k + 2], 1) for k in range(0, len(tiles), 2)], 0)
    grid = (grid // 4) * 4 + 2  # fewer levels: a smaller PNG, invisible at this size
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return path


def topview_figure(path: Path, seed: int = 9000, frames: int = 300) -> Path:
    """Top view of one world with the driven path coloured by speed, and the speed profile."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    cfg = load_sim_config(None, [f"frames={frames}"])
    sim = prepare(cfg, seed)
    W = sim.world
    V, F = W.vertices, W.triangles
    xy = sim.T_Wb[:, :2, 3]
    lo, hi = xy.min(0) - 40, xy.max(0) + 40
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(9, 4.2), gridspec_kw={"width_ratios": [1.25, 1]})
    ax.set_facecolor("#4a4a4e")  # terrain = roads
    for mat, colour in ((Mat.SLAB, "#b9b4a8"), (Mat.ROOF, "#7d5a50"), (Mat.FOLIAGE, "#2f6b2a"), (Mat.CAR, "#3050a0")):
        tri = F[W.tri_mat == mat]
        cen = V[tri].mean(1)
        keep = np.all((cen[:, :2] > lo) & (cen[:, :2] < hi), axis=1)
        if mat == Mat.FOLIAGE:
            c = cen[keep]
            ax.scatter(c[:, 0], c[:, 1], s=1, c=colour, linewidths=0)
            continue
        tri = tri[keep]
        up = np.cross(V[tri[:, 1]] - V[tri[:, 0]], V[tri[:, 2]] - V[tri[:, 0]])[:, 2] > 0
        polys = V[tri[up]][:, :, :2]
        ax.add_collection(PolyCollection(polys, facecolors=colour, edgecolors="none"))
    sc = ax.scatter(xy[:, 0], xy[:, 1], c=sim.v, s=2, cmap="plasma", vmin=0, vmax=15)
    ax.plot(*xy[0], "wo", ms=5)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_title(f"seed {seed}: roads (dark), blocks (light), roofs, trees, parked cars", fontsize=8)
    ax.tick_params(labelsize=7)
    fig.colorbar(sc, ax=ax, fraction=0.04, label="speed (m/s)")
    ax2.plot(sim.t_log, sim.v, lw=1, label="speed (m/s)")
    ax2.plot(sim.t_log, np.degrees(sim.omega), lw=1, label="yaw rate (deg/s)")
    ax2.set_xlabel("t (s)", fontsize=8)
    ax2.legend(fontsize=7)
    ax2.tick_params(labelsize=7)
    ax2.grid(alpha=0.3)
    ax2.set_title("speed and yaw rate (stops, turns)", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description="write the simulator pictures of docs/")
    ap.add_argument("--out", type=Path, default=Path("docs/img"))
    ap.add_argument("--real", type=Path, help="a real KITTI grey frame: also write sim_vs_real.png")
    ap.add_argument("--only-real", action="store_true", help="write sim_vs_real.png only")
    args = ap.parse_args()
    figs = (
        []
        if args.only_real
        else [frames_figure(args.out / "sim_frames.png"), topview_figure(args.out / "sim_topview.png")]
    )
    if args.real is not None:
        figs.append(sim_vs_real_figure(args.out / "sim_vs_real.png", args.real))
    for p in figs:
        print(f"wrote {p} ({p.stat().st_size / 1024:.0f} KiB)")


if __name__ == "__main__":
    main()
