"""``bevfg data check`` / ``list`` on fixtures and the real snippet."""

from __future__ import annotations

import json

import pytest

from bevfg.cli import main
from bevfg.data import open_sequence
from bevfg.data.check import ImageCheck, check_path
from tests.bevfg.data.test_kitti import _write_png, make_kitti, make_sim
from tests.bevfg.data.test_nclt import make_nclt


def test_check_dataset_root_with_a_bad_image(tmp_path):
    out, seq_dir, _, _ = make_sim(tmp_path)
    (seq_dir / "image_2" / "000004.png").write_bytes(b"not a png")
    reports = check_path(out, ImageCheck.ALL)
    assert len(reports) == 1
    r = reports[0]
    assert r.kind == "sim" and r.frames == 5 and not r.ok
    assert len(r.bad_images) == 1 and "000004.png" in r.bad_images[0]
    assert r.gt_coverage == 1.0 and r.gt_path_length_m == pytest.approx(2.0, abs=0.01)
    assert r.wheel["samples"] == 9 and r.depth and r.missing == []


def test_check_reports_missing(tmp_path):
    seq_dir = make_kitti(tmp_path, with_gt=False)
    (r,) = check_path(seq_dir)
    assert r.ok and set(r.missing) == {"ground truth", "wheel odometry", "IMU"}
    (tmp_path / "empty").mkdir()
    (bad,) = check_path(tmp_path / "empty")  # holds no sequence
    assert not bad.ok and "no sequence found" in bad.error


def test_cli_check_and_list(tmp_path, capsys, kitti06_snippet):
    _, nclt_dir, _ = make_nclt(tmp_path)
    assert main(["data", "check", str(nclt_dir), "gt_tolerance=0.02"]) == 0
    text = capsys.readouterr().out
    assert "nclt" in text and "ground truth  6/6 frames" in text and "1/1 sequences OK" in text
    assert main(["data", "check", str(kitti06_snippet), "--json"]) == 0
    (rep,) = json.loads(capsys.readouterr().out)
    assert rep["frames"] == 51 and 55 < rep["gt_path_length_m"] < 65 and rep["camera"]["fx"] == 707.0912
    assert main(["data", "check", str(nclt_dir), "no_such_option=1"]) == 1
    assert "no option(s) no_such_option" in capsys.readouterr().out
    assert main(["data", "list", str(tmp_path)]) == 0
    assert capsys.readouterr().out.split() == ["nclt", str(nclt_dir)]
    assert main(["data", "check", str(tmp_path / "missing")]) == 2


def test_open_sequence_rejects_unknown_options(tmp_path):
    seq_dir = make_kitti(tmp_path)
    with pytest.raises(ValueError, match="accepts"):
        open_sequence(seq_dir, camera="Cam5")


def _damage(path, how):
    """Spoil one image file: not an image, cut short, or another size."""
    if how == "garbage":
        path.write_bytes(b"not a png")
    elif how == "truncated":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    else:
        _write_png(path, h=5, w=7)


@pytest.mark.parametrize("how", ["garbage", "truncated", "resized"])
def test_default_check_finds_a_bad_middle_frame(tmp_path, capsys, how):
    _, seq_dir, _, _ = make_sim(tmp_path, n=25, depth=False)
    middle = seq_dir / "image_2" / "000012.png"  # not among the decoded sample
    _damage(middle, how)
    assert main(["data", "check", str(seq_dir)]) == 1
    text = capsys.readouterr().out
    assert "000012.png" in text and "0/1 sequences OK" in text, text
    assert "25 of 25 looked at (headers of 25, 10 decoded): 24 OK, 1 unreadable" in text, text
    assert "25 of 25 images looked at, 10 decoded)" in text, text


def test_check_counts_add_up_and_say_what_was_not_checked(tmp_path, capsys):
    _, seq_dir, _, _ = make_sim(tmp_path, n=9, depth=False)
    (seq_dir / "image_2" / "000004.png").write_bytes(b"not a png")
    assert main(["data", "check", str(seq_dir), "--images", "all"]) == 1
    text = capsys.readouterr().out
    assert "9 of 9 looked at (9 decoded): 8 OK, 1 unreadable" in text, text
    assert main(["data", "check", str(seq_dir), "--images", "ends"]) == 0  # the bad frame is not looked at
    text = capsys.readouterr().out
    assert "2 of 9 looked at (2 decoded): 2 OK, 0 unreadable" in text, text
    assert "1/1 sequences OK (2 of 9 images looked at, 2 decoded; 7 images not checked)" in text, text
    (r,) = check_path(seq_dir, ImageCheck.NONE)
    assert r.images_looked_at == 0 and r.image_check == "none"


def test_list_of_a_directory_without_sequences_is_an_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["data", "list", str(tmp_path / "empty")]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "no sequence found" in captured.err and str(tmp_path / "empty") in captured.err
