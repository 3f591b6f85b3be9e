"""Metrics, plots and the short ``report.md`` of one run."""

from __future__ import annotations

from pathlib import Path

from bevfg.errors import BevfgError
from bevfg.eval.report import RUN_VARIANTS as VARIANT_ORDER  # the order `bevfg eval RUNDIR` reads
from bevfg.io import atomic_write_text
from bevfg.types import Trajectory


def evaluate_run(
    gt: Trajectory, trajs: dict[str, Trajectory], lengths=(), metric_scale: bool = True, T_body_cam=None
) -> tuple[dict, str, dict]:
    """Evaluate every variant against ground truth -> ({name: to_dict()}, table, {name: EvalResult}).

    Front ends without metric scale are scaled by the first 10 m of ground truth (the
    paper's protocol for monocular methods) before every metric. Against 3-D ground truth
    the primary figures are the devkit's in SE(3), the RTE/RRE on the poses of the camera
    mounted at ``T_body_cam`` (4, 4) when given (:func:`bevfg.eval.evaluate`); the planar ones
    stay beside them.
    """
    from bevfg.eval import evaluate, format_table

    results = {}
    for name in [n for n in VARIANT_ORDER if n in trajs]:
        try:
            results[name] = evaluate(
                gt,
                trajs[name],
                associate="time",
                tol=1e-3,
                lengths=tuple(lengths) or None,
                scale_first_m=None if metric_scale else 10.0,
                T_body_cam=T_body_cam,
            )
        except BevfgError as e:
            results[name] = e
    ok = {n: r for n, r in results.items() if not isinstance(r, Exception)}
    table = format_table(ok) if ok else ""
    failed = [f"{n}: {r}" for n, r in results.items() if isinstance(r, Exception)]
    if failed:
        table += "\n" + "\n".join(f"not evaluated [{line}]" for line in failed)
    metrics = {n: (r.to_dict() if not isinstance(r, Exception) else {"error": str(r)}) for n, r in results.items()}
    return metrics, table, ok


def write_plots(plot_dir: Path, gt, trajs: dict, results: dict, frontend, match_codes: dict) -> list[Path]:
    """Trajectories, segment errors, scale along the path, and BEV keypoint matches."""
    from bevfg.eval import plots
    from bevfg.pipeline.plots import plot_trajectories_no_gt

    plot_dir = Path(plot_dir)
    ests = {n: trajs[n] for n in VARIANT_ORDER if n in trajs}
    if gt is None:
        out = [plot_trajectories_no_gt(ests, plot_dir / "trajectories.png")]
    else:
        out = [plots.plot_trajectories(gt, ests, plot_dir / "trajectories.png")]
        out.append(plots.plot_scale_along_path(gt, ests, plot_dir / "scale.png", by="time", tol=1e-3))
        if results:
            out.append(plots.plot_segment_errors(results, plot_dir / "segment_errors.png"))
    for k, (code_i, code_j) in match_codes.items():
        out.append(frontend.plot_matches(code_i, code_j, plot_dir / f"matches_{k:06d}.png"))  # None: draws nothing
    return [p for p in out if p is not None]


def write_report(out: Path, seq, info: dict, result, plots: list[Path], *, title: str = "", source: str = "") -> Path:
    """A short markdown report that links every output.

    ``title`` and ``source`` replace the heading and the sequence line (``bevfg fuse``, which
    has no sequence: ``seq`` may then be None).
    """
    lines = [
        title or f"# bevfg run: {seq.name}",
        "",
        source or f"- sequence: `{seq.root}` ({seq.kind}, {len(seq)} frames, {seq.camera.width}x{seq.camera.height})",
        f"- frames used: {info['frames_used']} of {info['frames']} selected; {info['frames_per_s']:.1f} frames/s",
        f"- front end: {info['frontend']}",
        f"- fused sensors: {', '.join(info['fused']) or 'none (visual only)'}",
    ]
    if "frontend_choice" in info:  # (a run's; bevfg fuse re-uses edges and has no choice of its own)
        choice = info["frontend_choice"]
        lines.insert(4, f"- front end used: {choice['frontend']} ({choice['reason']})")
    if info["skipped"]:
        lines.append(f"- skipped frames ({len(info['skipped'])}):")
        lines += [f"  - {s['frame']}: {s['reason']}" for s in info["skipped"]]
    if info.get("edges_beyond_baseline"):
        lines.append(
            f"- skip edges not matched: {info['edges_beyond_baseline']} (predicted motion beyond the front end's "
            f"max_baseline_m {info['frontend'].get('max_baseline_m')} m); {info['edges']} edges matched"
        )
    if info.get("skip_edges_inflated") or info.get("skip_edges_rejected"):
        lines.append(
            f"- learned skip edges checked against their chain of consecutive edges: "
            f"{info['skip_edges_inflated']} inflated, {info['skip_edges_rejected']} rejected"
        )
    if info["sensor_notes"]:
        lines.append(f"- sensor notes ({len(info['sensor_notes'])}): first: {info['sensor_notes'][0]}")
    lines += ["", "## Metrics", ""]
    lines += ["```", result.table, "```"] if result.table else ["No ground truth: no metrics."]
    lines += ["", "## Files", ""]
    lines += [f"- `{n}.txt` / `{n}.tum`" for n in result.trajectories]
    if result.metrics:
        lines.append("- `gt.txt` / `gt.tum`: the 3-D ground truth at the run's frames")
    lines += [
        "- `frames.txt`: the sequence frame of each pose; `T_body_cam.txt`: the camera mount",
        "- `edges.csv`: every relative pose with covariance and diagnostics",
        "- `metrics.json`, `config.yaml`",
    ]
    if plots:
        lines += ["", "## Plots", ""]
        lines += [f"![{p.stem}](plots/{p.name})" for p in plots]
    return atomic_write_text(Path(out) / "report.md", "\n".join(lines) + "\n")
