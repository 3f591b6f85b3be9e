"""The front-end contract: a front end defined here, registered by one call, runs through the pipeline.

It declares its capabilities and nothing else tells the pipeline about it: the odometry loop
hands it priors (``takes_prior``) for skip edges only and skips edges beyond ``max_baseline_m``;
``bevfg run`` uses its ``recommended_stride``, ``describe`` and failure reasons (``edges.csv``).
"""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest

from bevfg.data import open_sequence
from bevfg.errors import BevfgError
from bevfg.frontends import FRONTENDS, FrameCode, FrontEnd, make_frontend, register_frontend
from bevfg.geometry import se2_relative
from bevfg.pipeline.odometry import Odometry
from bevfg.pipeline.run import RunOptions, run_sequence
from bevfg.types import MatchFailure, RelativePose
from graph.config import load_graph_config


class ToyFrontEnd(FrontEnd):
    """Ground truth, every frame index divisible by 7 failing to match; records every call."""

    name = "toy"
    description = "ground-truth steps, for the contract test"
    takes_prior = True
    recommended_stride = 2
    max_baseline_m = 0.15  # m: the tiny sequence moves about 0.05 m a frame

    def __init__(self, camera, gt=None):
        self.camera, self.gt, self.priors = camera, gt, []

    def encode(self, image, k, t, attitude=None):
        self.check_attitude(attitude)
        return FrameCode(k, t, None)

    def match(self, code_i, code_j, prior=None):
        self.priors.append((code_i.k, code_j.k, prior))
        if code_j.k % 7 == 0:
            return RelativePose(code_i.k, code_j.k, np.eye(3), None, 0.0, False, {}, MatchFailure.TOO_FEW_INLIERS)
        T = se2_relative(self.gt[code_i.k], self.gt[code_j.k])
        return RelativePose(code_i.k, code_j.k, T, np.diag([1e-4, 1e-4, 1e-6]), 1.0, True, {"toy": 1.0})

    def describe(self):
        return {"name": self.name, "note": "a test front end"}


@pytest.fixture()
def toy():
    register_frontend("toy", __name__, "ToyFrontEnd")
    yield
    del FRONTENDS["toy"]


def test_a_registered_front_end_runs_through_odometry(toy, tiny_sim_root):
    seq = open_sequence(tiny_sim_root / "sequences" / "00")
    fe = make_frontend("toy", seq.camera, gt=seq.gt_se2, model="unused", backend="onnx")  # model options dropped
    assert isinstance(fe, ToyFrontEnd) and fe.plot_matches(None, None, "x.png") is None
    odo = Odometry(fe, load_graph_config("default"))
    for k in range(12):
        odo.step(seq.image(k), seq.stamps[k], k)
    consecutive = [p for i, j, p in fe.priors if j == i + 1]
    skips = [(i, j, p) for i, j, p in fe.priors if j > i + 1]
    assert consecutive and all(p is None for p in consecutive)  # the consecutive edge leads, without a prior
    assert skips and all((p is None) == (j % 7 == 0) for _, j, p in skips)  # no prediction past a failed step
    for _, _, p in skips:  # the prediction from the online poses: within the baseline
        assert p is None or np.hypot(*p[:2, 2]) <= fe.max_baseline_m
    failed = [e for e in odo.log.edges if not e.ok]
    assert failed and all(e.failure is MatchFailure.TOO_FEW_INLIERS for e in failed)
    assert odo.log.beyond_baseline > 0  # older frames predicted beyond 0.15 m were not asked for


def test_a_registered_front_end_runs_through_run_sequence(toy, tiny_sim_root, tmp_path):
    seq_dir = tmp_path / "data"
    shutil.copytree(tiny_sim_root, seq_dir)
    seq = open_sequence(seq_dir / "sequences" / "00")
    fe = make_frontend("toy", seq.camera, gt=seq.gt_se2)
    res = run_sequence(seq_dir / "sequences" / "00", tmp_path / "run", RunOptions(plots=False), False, fe)
    info = json.loads((tmp_path / "run" / "metrics.json").read_text())["run"]
    assert info["stride"] == 2 and info["frontend"] == {"name": "toy", "note": "a test front end"}
    with open(tmp_path / "run" / "edges.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["failure"] for r in rows if r["ok"] == "0"} == {"too_few_inliers"}
    assert all(r["failure"] == "" for r in rows if r["ok"] == "1") and all(int(r["j"]) % 2 == 0 for r in rows)
    assert np.isfinite(res.metrics["raw"]["row"]["rte_pct"])


def test_registration_refuses_a_clash_and_non_front_ends(toy, tiny_sim_root):
    with pytest.raises(BevfgError, match="already registered"):
        register_frontend("toy", "bevfg.frontends.ipm", "IpmFrontEnd")
    register_frontend("not-a-front-end", "bevfg.types", "RelativePose")
    try:
        with pytest.raises(BevfgError, match=r"is not a bevfg\.frontends\.FrontEnd"):
            make_frontend("not-a-front-end", open_sequence(tiny_sim_root / "sequences" / "00").camera)
    finally:
        del FRONTENDS["not-a-front-end"]
    with pytest.raises(BevfgError, match="unknown front end"):
        make_frontend("nope", None)


def test_every_registered_front_end_declares_the_contract():
    from bevfg.frontends import frontend_class

    for name in FRONTENDS:
        cls = frontend_class(name)
        assert issubclass(cls, FrontEnd) and cls.name == name, name
        assert isinstance(cls.description, str) and cls.description, name
        for field in ("metric_scale", "has_covariance", "needs_attitude", "takes_prior", "takes_model"):
            assert isinstance(getattr(cls, field), bool), (name, field)
        assert cls.recommended_stride >= 1 and (cls.max_baseline_m is None or cls.max_baseline_m > 0), name
