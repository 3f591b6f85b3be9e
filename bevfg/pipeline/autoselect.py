"""``--frontend auto``: the learned model where the evidence says it works, else a geometric front end.

The decision takes two steps (:func:`domain_choice`, :func:`probe_choice`), and records why:

1. **Domain**: the learned model's training domain (:mod:`bevfg.pipeline.domain`: camera field
   of view and mounting, simulator or real scene, colour or grey images) must cover the
   sequence; otherwise the geometric front end is used.
2. **Probe**: the learned model runs on the first :data:`PROBE_EDGES` consecutive edges (at
   its stride) next to a reference that does not come from it: the wheel's distance when a
   wheel log is fused, else the geometric front end's edges; when
   :class:`~bevfg.pipeline.guard.ForwardMonitor` says they disagree the geometric front end is used.

While running, the odometry loop keeps the same monitor going (every consecutive edge against
the wheel, or every :data:`bevfg.pipeline.odometry.CHECK_EVERY`-th frame against the geometric
front end) and switches to the geometric front end when it fails
(:class:`~bevfg.pipeline.odometry.Odometry`).

The geometric front end is :data:`GEOMETRIC_FRONTENDS`' first registered name.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from bevfg.errors import BevfgError, InputFileError
from bevfg.pipeline.domain import check_domain, image_is_grey, model_domain, summary
from bevfg.pipeline.guard import ForwardCheck, ForwardMonitor, forward

__all__ = ["GEOMETRIC_FRONTENDS", "Choice", "domain_choice", "geometric_frontend", "make_monitor", "probe_choice"]

#: The training-free metric front ends ``auto`` falls back to, best first; the first registered is used.
GEOMETRIC_FRONTENDS = ("mono-ground", "ipm")
#: Consecutive edges the learned model is probed on before a run.
PROBE_EDGES = 8


@dataclass(frozen=True)
class Choice:
    """The front end ``auto`` chose and why (``report.md``, ``metrics.json``, the printed summary)."""

    name: str
    reason: str
    learned: bool  # the learned model was kept (the run monitors it against ``reference``)
    reference: str = ""  # "wheel" or a geometric front end name
    probe_ratio: float | None = None  # learned / reference forward motion over the probe
    monitor: ForwardMonitor | None = field(default=None, compare=False)  # the probe's, for the run to go on with


def geometric_frontend() -> str:
    """The first of :data:`GEOMETRIC_FRONTENDS` that is registered."""
    from bevfg.frontends import FRONTENDS

    for name in GEOMETRIC_FRONTENDS:
        if name in FRONTENDS:
            return name
    raise BevfgError(f"no geometric front end registered (looked for {', '.join(GEOMETRIC_FRONTENDS)})")


def make_monitor(reference: str) -> ForwardMonitor:
    """The learned-vs-reference monitor: two-sided against the wheel, one-sided against a geometric front end."""
    check = ForwardCheck() if reference == "wheel" else ForwardCheck().one_sided()
    return ForwardMonitor(check, reference)


def _probe(seq, frames, learned, geometric, wheel, graph_cfg, attitude) -> ForwardMonitor:
    """Run ``learned`` (and ``geometric`` when there is no ``wheel``) on the consecutive edges of ``frames``."""
    from graph.measurements import integrate_wheel

    monitor = make_monitor("wheel" if wheel is not None else geometric.name)
    prev = None
    for n, k in enumerate(frames):
        try:
            image = seq.image(k)
        except InputFileError:
            prev = None
            continue
        att = None if attitude is None else attitude[n]
        cur = (learned.encode(image, k, seq.stamps[k], attitude=att), None)
        if wheel is None:
            cur = (cur[0], geometric.encode(image, k, seq.stamps[k]))
        if prev is not None:
            rl = learned.match(prev[0], cur[0])
            try:
                ref = _reference_step(prev, cur, geometric, wheel, graph_cfg, integrate_wheel)
            except BevfgError:
                ref = None
            if rl.ok and ref is not None:
                monitor.add(forward(rl.T_ij, rl.cov), ref, (prev[0].k, k))
        prev = cur
    return monitor


def _reference_step(prev, cur, geometric, wheel, graph_cfg, integrate_wheel):
    if wheel is not None:
        inc = integrate_wheel(wheel, prev[0].t, cur[0].t, graph_cfg)
        return inc.distance, float(inc.cov[0, 0])
    rg = geometric.match(prev[1], cur[1])
    return forward(rg.T_ij, rg.cov) if rg.ok else None


def _grey(seq, first: int, tries: int = 5) -> bool:
    """Whether the sequence's images are grey: the first readable of frames ``first`` .. ``first + tries - 1``."""
    for k in range(first, min(first + tries, len(seq))):
        try:
            return image_is_grey(seq.image(k))
        except InputFileError:
            continue
    raise InputFileError(seq.root, f"frames {first}..{first + tries - 1}: none readable")


def domain_choice(seq, learned_name: str, model: str, first_frame: int) -> Choice:
    """Step 1: whether the training domain of ``model`` covers ``seq`` (its camera, kind and frame ``first_frame``).

    Returns the geometric front end's :class:`Choice` when it does not; else a provisional
    learned one whose reason lists the checks (:func:`probe_choice` completes it).
    """
    checks = check_domain(model_domain(model), seq.camera, seq.kind, _grey(seq, first_frame))
    if not all(c.ok for c in checks):
        reason = f"{learned_name} ({model}) is out of its training domain: {summary(checks)}"
        return Choice(geometric_frontend(), reason, learned=False)
    return Choice(learned_name, f"in its training domain ({summary(checks)})", learned=True)


def probe_choice(choice: Choice, seq, frames, learned, geometric, wheel, graph_cfg, attitude=None) -> Choice:
    """Step 2: probe the learned front end on the first consecutive edges of ``frames`` against a reference.

    Args:
        choice: :func:`domain_choice`'s learned choice.
        seq: the opened sequence; ``frames``: the run's frame indices at the learned stride.
        learned, geometric: the two front ends (the geometric one only encodes without ``wheel``).
        wheel: the fused wheel log or None; ``graph_cfg``: the run's graph config (wheel noise).
        attitude: (M, 2) pitch and roll per frame of ``frames`` for a learned front end that needs them.
    Returns:
        the learned choice with the probe's ratio, or the geometric one with the probe's verdict.
    """
    monitor = _probe(seq, frames[: PROBE_EDGES + 1], learned, geometric, wheel, graph_cfg, attitude)
    verdict = monitor.verdict()
    if verdict:
        reason = f"{choice.name} is in its training domain, but on the first frames {verdict}"
        return Choice(geometric.name, reason, learned=False, reference=monitor.reference)
    r = monitor.ratio()
    how = "agree with" if monitor.check.hi < float("inf") else "are not shorter than those of"
    agree = (
        f"its first {monitor.tested} steps {how} the {monitor.reference} (forward ratio {r:.2f})"
        if r is not None
        else f"too few probe steps ({monitor.tested}) to compare with the {monitor.reference}"
    )
    reason = f"{choice.reason}; {agree}; checked against the {monitor.reference} while running"
    return Choice(choice.name, reason, learned=True, reference=monitor.reference, probe_ratio=r, monitor=monitor)
