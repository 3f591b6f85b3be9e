"""Where a trained model's per-step translation error comes from.

Encodes every frame of the held-out test sequences once (steps ``--stride`` frames apart,
as the study does) and reports, in markdown:

1. **Test-time matching variants** on the same encodings: the model's own matching (must
   equal ``model.match``: checked), a sharper / softer temperature, 4x4 keypoint blocks
   (4x the keypoints), a local soft-argmax around each match's peak (sub-cell refinement),
   squared / square-rooted weights, averaging with the backward estimate and with the
   mirrored images' estimate. If none of them moves the error, the matcher is not the floor.
2. **Coherence of the match residuals** (match minus where the true motion puts the
   keypoint): the per-step weighted-mean residual against the per-keypoint residual. When
   the two are close, the residuals of one step share one offset: more keypoints or robust
   weights cannot average it away; the BEV content itself is displaced.
3. The residual by keypoint distance and the error by step length.
4. The forward error against the body's pitch change over the step (least-squares fits),
   and, as a test-time row of section 1, the same model lifting every frame at its true
   pitch and roll.
5. With ``--depth-seq`` (a sequence rendered with ``depth=true``): the predicted depth
   (argmax bin) against the rendered depth, per band of feature rows.

    .venv/bin/python -m experiments.diagnoses.diagnose_step_error models/bevdwpvo-cpu/model.pt \
        --depth-seq data/sim_depth/sequences/00 --out experiments/diagnoses/diagnosis_step_error.md
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from bevfg.data import open_sequence
from bevfg.eval.steps import gt_steps, se2_xyt
from network.checkpoint import model_from_checkpoint
from network.dataset import FrameStore, frame_attitude, input_camera, to_tensor
from network.heldout import encode_frames
from network.keypoints import block_soft_argmax, sample_bilinear
from network.model import BEVMaps
from network.procrustes import weighted_procrustes
from network.se2 import se2_inverse, se2_matrix

VARIANTS = {
    "the model's matching": {},
    "temperature x0.5": {"tau_f": 0.5},
    "temperature x2": {"tau_f": 2.0},
    "4x4 keypoint blocks (4x keypoints)": {"block": 4},
    "local soft-argmax, 3x3 cells around the peak": {"refine": 1},
    "local soft-argmax, 5x5 cells around the peak": {"refine": 2},
    "weights squared": {"wpow": 2.0},
    "weights square-rooted": {"wpow": 0.5},
}


def match_variant(model, mi: BEVMaps, mj: BEVMaps, tau_f=1.0, block=None, refine=0, wpow=1.0):
    """``model.match`` (desc_center, validity weights) with one test-time change -> (T_ij, kp_i, q, w)."""
    cfg, grid, C = model.cfg, model.grid, model.centres
    H, W = cfg.bev_rows, cfg.bev_cols
    di, dj = mi.desc, mj.desc
    if cfg.desc_center:
        di, dj = di - di.mean(dim=(2, 3), keepdim=True), dj - dj.mean(dim=(2, 3), keepdim=True)
    kp = block_soft_argmax(mi.w_pos, C, block or cfg.block)  # (B, N, 2)
    a = F.normalize(sample_bilinear(di, kp, grid), dim=-1)
    B, N = kp.shape[:2]
    sim = torch.bmm(a, F.normalize(dj.reshape(B, -1, H * W), dim=1))  # (B, N, HW)
    inside = ((C.reshape(1, 1, H * W, 2) - kp.unsqueeze(2)).abs() <= cfg.window_m).all(-1)
    logits = torch.where(inside, sim / (float(model.temperature()) * tau_f), torch.full_like(sim, float("-inf")))
    prob = F.softmax(logits, -1)
    xy = torch.bmm(prob, C.reshape(H * W, 2).expand(B, H * W, 2))
    score = sample_bilinear(prob.reshape(B * N, 1, H, W), xy.reshape(B * N, 1, 2), grid).reshape(B, N)
    if refine:
        peak = logits.argmax(-1)
        offs = torch.arange(-refine, refine + 1)
        rr = (peak // W)[..., None] + offs
        cc = (peak % W)[..., None] + offs
        rr, cc = rr.clamp(0, H - 1), cc.clamp(0, W - 1)  # (B, N, k)
        L = logits.reshape(B, N, H, W)
        bi, ni = torch.arange(B)[:, None, None, None], torch.arange(N)[None, :, None, None]
        loc = F.softmax(L[bi, ni, rr[..., :, None], cc[..., None, :]].reshape(B, N, -1), -1)
        loc = loc.reshape(B, N, 2 * refine + 1, 2 * refine + 1)
        xs = grid.x_min + (rr.to(loc.dtype) + 0.5) * grid.cell
        ys = grid.y_min + (cc.to(loc.dtype) + 0.5) * grid.cell
        xy = torch.stack([(loc.sum(-1) * xs).sum(-1), (loc.sum(-2) * ys).sum(-1)], -1)
    w = score
    if model.use_valid:
        w = w * sample_bilinear(mi.w_valid, kp, grid)[..., 0] * sample_bilinear(mj.w_valid, xy, grid)[..., 0]
    w = w**wpow
    sol = weighted_procrustes(kp, xy, w)
    return se2_inverse(se2_matrix(sol.R, sol.t)), kp, xy, w


def encode_all(model, seq, frames, flip=False, true_attitude=False) -> BEVMaps:
    att = frame_attitude(seq, frames) if true_attitude else None
    if att is not None and flip:
        att = att * np.array([1.0, -1.0])  # the mirrored world rolls the other way
    return encode_frames(model, seq, frames, att, flip=flip)


def pair(m: BEVMaps) -> tuple[BEVMaps, BEVMaps]:
    return BEVMaps(m.w_pos[:-1], m.w_valid[:-1], m.desc[:-1]), BEVMaps(m.w_pos[1:], m.w_valid[1:], m.desc[1:])


def errors(g: np.ndarray, e: np.ndarray) -> tuple[float, float, float]:
    """Pooled step translation error %, median error m, mean yaw error deg (the study's definitions)."""
    L = np.linalg.norm(g[:, :2], axis=1)
    d = np.linalg.norm(e[:, :2] - g[:, :2], axis=1)
    mv = L > 0.05
    yaw = np.rad2deg(np.abs(np.angle(np.exp(1j * (e[:, 2] - g[:, 2])))))
    return 100 * d[mv].sum() / L[mv].sum(), float(np.median(d[mv])), float(yaw.mean())


def pitch_table(g: np.ndarray, e: np.ndarray, att: np.ndarray) -> list[str]:
    """Least-squares fit of each step's forward error on the change of body pitch (and on more)."""
    ex = e[:, 0] - g[:, 0]
    dp = att[:, 2] - att[:, 0]
    one = np.ones(len(ex))
    out = [
        f"Body pitch change over a step: std {np.degrees(dp.std()):.3f} deg (pitch itself: "
        f"{np.degrees(att[:, [0, 2]].std()):.3f} deg). The lift assumes the nominal mount, so a pitch change moves",
        "the ground of one frame against the other's. Fits of the forward error x_est - x_true (m):",
        "",
        "| regressors | coefficients | R^2 | mean abs residual m |",
        "|---|---|---|---|",
        f"| none | - | 0 | {np.abs(ex - ex.mean()).mean():.3f} |",
    ]
    fits = {
        "pitch_j - pitch_i (per rad), 1": np.c_[dp, one],
        "pitch_i, pitch_j, 1": np.c_[att[:, 0], att[:, 2], one],
        "pitch_i, pitch_j, roll_i, roll_j, 1": np.c_[att, one][:, [0, 2, 1, 3, 4]],
    }
    for name, X in fits.items():
        c, *_ = np.linalg.lstsq(X, ex, rcond=None)
        r = ex - X @ c
        out.append(
            f"| {name} | {', '.join(f'{v:.2f}' for v in c)} | {1 - r.var() / ex.var():.3f} | {np.abs(r).mean():.3f} |"
        )
    return out


def depth_table(model, seq_dir: Path, frames: int = 10) -> list[str]:
    """Predicted (argmax) vs rendered depth per band of feature rows, over ``frames`` frames."""
    seq = open_sequence(seq_dir)
    cfg = model.cfg
    model.set_camera(input_camera(seq.camera, cfg))
    store = FrameStore([seq], cfg, camera=model.camera)
    store.require_depth()
    dv = cfg.depth_values()
    ks = np.linspace(0, len(seq) - 1, frames).astype(int)
    tgt = np.stack([store.depth_targets(0, int(k)) for k in ks])  # (F, Hf, Wf)
    img = np.stack([store.frame(0, int(k)) for k in ks])
    with torch.no_grad():
        prob = model.encode(to_tensor(img, "cpu"), return_depth=True).depth.numpy()  # (F, D, Hf, Wf)
    pred = prob.argmax(1)
    ce = -np.log(np.take_along_axis(prob, np.maximum(tgt, 0)[:, None], 1)[:, 0] + 1e-12)
    Hf = tgt.shape[1]
    lines = [
        f"Depth on {frames} frames of {seq_dir} (rendered depth -> nearest of the {len(dv)} bins, "
        f"per feature cell; rows top to bottom):",
        "",
        "| feature rows | cells with a target | median rendered m | median predicted m | "
        f"predicted < 3 m | median abs error m | depth CE (uniform: {np.log(len(dv)):.2f}) |",
        "|---|---|---|---|---|---|---|",
    ]
    for lo in range(0, Hf, max(1, Hf // 6)):
        hi = min(Hf, lo + max(1, Hf // 6))
        t, p, c = tgt[:, lo:hi], pred[:, lo:hi], ce[:, lo:hi]
        v = t >= 0
        if not v.any():
            lines.append(f"| {lo}-{hi - 1} | 0 % | - | - | - | - | - |")
            continue
        dt, dp = dv[t[v]], dv[p[v]]
        lines.append(
            f"| {lo}-{hi - 1} | {100 * v.mean():.0f} % | {np.median(dt):.1f} | {np.median(dp):.1f} | "
            f"{100 * (dp < 3).mean():.0f} % | {np.median(np.abs(dp - dt)):.2f} | {c[v].mean():.2f} |"
        )
    return lines


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", help="model.pt or a training checkpoint")
    ap.add_argument("--sequences", nargs="+", default=[f"data/sim/sequences/{s}" for s in (30, 31, 32, 33)])
    ap.add_argument("--stride", type=int, default=3)
    ap.add_argument("--depth-seq", type=Path, help="a sequence with depth_2/ maps for the depth table")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, help="also write the report here")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    model, _ = model_from_checkpoint(args.model)
    extra = ["mean with the backward estimate", "mean with the mirrored images"]
    if model.cfg.attitude == "none":
        extra.append("lifted at the true pitch and roll (oracle)")
    res: dict[str, list] = {k: [] for k in [*VARIANTS, *extra]}
    G, P, Q, QT, Wt, ATT = [], [], [], [], [], []
    with torch.no_grad():
        for s in args.sequences:
            seq = open_sequence(s)
            model.set_camera(input_camera(seq.camera, model.cfg))
            frames = np.arange(0, len(seq), args.stride)
            given = model.cfg.attitude == "given"
            mi, mj = pair(encode_all(model, seq, frames, true_attitude=given))
            T_gt = gt_steps(seq.gt_se2, frames)
            att = frame_attitude(seq, frames)
            ATT.append(np.c_[att[:-1], att[1:]])  # (M-1, 4): pitch_i, roll_i, pitch_j, roll_j
            G.append(se2_xyt(T_gt))
            for name, kw in VARIANTS.items():
                T, kp, q, w = match_variant(model, mi, mj, **kw)
                res[name].append(se2_xyt(T.double().numpy()))
                if not kw:
                    own = model.match(mi, mj)
                    torch.testing.assert_close(T, own.T_ij, rtol=1e-4, atol=1e-5)  # faithful to model.match
                    Tg = torch.as_tensor(T_gt, dtype=kp.dtype)
                    R, t = Tg[:, :2, :2], Tg[:, :2, 2]
                    QT.append(torch.einsum("bji,bnj->bni", R, kp - t[:, None, :]))  # T_ji p: the true match
                    P.append(kp)
                    Q.append(q)
                    Wt.append(w)
            fwd = res["the model's matching"][-1]
            back = se2_xyt(torch.linalg.inv(match_variant(model, mj, mi)[0].double()).numpy())
            res["mean with the backward estimate"].append((fwd + back) / 2)
            # Mirrored images see the mirrored world (exact for a centred principal point, as the
            # simulator's): their (x, y, theta) step is (x, -y, -theta) of the true one.
            fl = encode_all(model, seq, frames, flip=True, true_attitude=given)
            fl = se2_xyt(match_variant(model, *pair(fl))[0].double().numpy())
            res["mean with the mirrored images"].append((fwd + fl * np.array([1.0, -1.0, -1.0])) / 2)
            if model.cfg.attitude == "none":
                lv = pair(encode_all(model, seq, frames, true_attitude=True))
                res["lifted at the true pitch and roll (oracle)"].append(
                    se2_xyt(match_variant(model, *lv)[0].double().numpy())
                )
    g = np.concatenate(G)
    lines = [
        f"# Step-error diagnosis of {args.model}",
        "",
        f"Command: `.venv/bin/python -m experiments.diagnoses.diagnose_step_error {' '.join(sys.argv[1:])}`",
        "",
        f"{len(g)} steps {args.stride} frames apart on {', '.join(args.sequences)} "
        f"(mean step {np.linalg.norm(g[:, :2], axis=1).mean():.2f} m).",
        "",
        "## 1. Test-time matching variants (same encodings)",
        "",
        "| matching | step t err % | median step err m | step yaw err deg |",
        "|---|---|---|---|",
    ]
    for name, parts in res.items():
        t, med, yaw = errors(g, np.concatenate(parts))
        lines.append(f"| {name} | {t:.2f} | {med:.3f} | {yaw:.3f} |")
    p, q, qt, w = (torch.cat(x).numpy() for x in (P, Q, QT, Wt))
    r = q - qt
    wn = w / np.maximum(w.sum(1, keepdims=True), 1e-12)
    coherent = np.abs((wn[..., None] * r).sum(1)).mean(0)
    single = (wn[..., None] * np.abs(r)).sum(1).mean(0)
    lines += [
        "",
        "## 2. Coherence of the match residuals (match - true position of the keypoint)",
        "",
        "| | x (forward) m | y (left) m |",
        "|---|---|---|",
        f"| per-step weighted mean residual, mean abs | {coherent[0]:.3f} | {coherent[1]:.3f} |",
        f"| per-keypoint residual, weighted mean abs | {single[0]:.3f} | {single[1]:.3f} |",
        "",
        "## 3. Residual by keypoint distance, error by step length",
        "",
        "| keypoint x m | weight share | weighted mean abs residual x m | y m |",
        "|---|---|---|---|",
    ]
    px = p[..., 0]
    for lo, hi in ((0, 8), (8, 12), (12, 16), (16, 20), (20, 26)):
        sel = (px >= lo) & (px < hi)
        ws = wn[sel].sum()
        rx = (wn[sel] * np.abs(r[..., 0][sel])).sum() / max(ws, 1e-12)
        ry = (wn[sel] * np.abs(r[..., 1][sel])).sum() / max(ws, 1e-12)
        lines.append(f"| {lo}-{hi} | {ws / wn.sum():.3f} | {rx:.3f} | {ry:.3f} |")
    e = np.concatenate(res["the model's matching"])
    edges = np.percentile(g[:, 0], [25, 50, 75])
    lines += ["", "| step length quartile | mean forward step m | mean x error m | mean abs x error m |"]
    lines += ["|---|---|---|---|"]
    bins = np.digitize(g[:, 0], edges)
    for b in range(4):
        s = bins == b
        lines.append(f"| {b + 1} | {g[s, 0].mean():.2f} | {(e[s, 0] - g[s, 0]).mean():+.3f} | "
                     f"{np.abs(e[s, 0] - g[s, 0]).mean():.3f} |")  # fmt: skip
    lines += ["", "## 4. Forward error against the body's pitch change", "", *pitch_table(g, e, np.concatenate(ATT))]
    if args.depth_seq:
        lines += ["", "## 5. Predicted against rendered depth", "", *depth_table(model, args.depth_seq)]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)


if __name__ == "__main__":
    main()
