"""scripts/scannet_tables.sh end to end on small ScanNet-format downloads written by the tests.

Two environments: scene0000 with a second sequence (_00 and _01), scene0001 with _00 only; the
other eight of scene0000 .. scene0009 are absent, as in a partial download.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

import scannet_fixtures as fx
from uda_ros.constants import STRATEGIES
from uda_ros.models.checkpoint import default_checkpoint_path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "scannet_tables.sh"
# 160x120 colour, 80x60 depth, converted at 160x120: the smallest images the renderer is quick on.
SMALL = {"color_size": (160, 120), "depth_size": (80, 60)}
#: Frames a sequence in the slow case: a map and an 80/20 split at both voxel sizes, in a few minutes.
FRAMES = 24


def download(root: Path, frames: int) -> Path:
    return fx.write_download(root, {
        "scene0000_00": fx.make_scene(frames, seed=0, **SMALL),
        "scene0000_01": fx.make_scene(frames, seed=1, **SMALL),
        "scene0001_00": fx.make_scene(frames, seed=2, **SMALL),
    })


def run_script(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, timeout=timeout)


def common(data: Path, out: Path) -> list[str]:
    return ["--scannet", str(data), "--model", str(default_checkpoint_path()), "--size", "160x120", "--out", str(out)]


def table_rows(table: Path) -> list[str]:
    """Row names of the first table in table.md (the pseudo-label one), average excluded."""
    rows, in_table = [], False
    for line in table.read_text().splitlines():
        if line.startswith("|"):
            cells = [c.strip().strip("*") for c in line.strip("|").split("|")]
            if in_table and not set(cells[0]) <= set("-: "):
                rows.append(cells[0])
            in_table = True
        elif in_table:
            break
    return [r for r in rows if not r.lower().startswith(("average", "mean", "seed"))]


def mtimes(paths: list[Path]) -> list[int]:
    return [p.stat().st_mtime_ns for p in paths]


def test_both_protocols_end_to_end_and_a_rerun_reuses_conversions_and_runs(tmp_path):
    data, out = download(tmp_path / "scannet", 24), tmp_path / "out"
    args = [*common(data, out), "--protocols", "same cross", "--voxels", "0.05", "--epochs", "1", "--every", "2",
            "--adapt-args", "--strategies pt,mc"]
    first = run_script(*args)
    assert first.returncode == 0, first.stderr[-3000:]

    same, cross = out / "same_5cm", out / "cross_5cm"
    assert table_rows(same / "table.md") == ["scene0000_00", "scene0001_00"]
    assert table_rows(cross / "table.md") == ["scene0000_00"]
    assert not (cross / "scene0001_00").exists()
    for run in (same / "scene0000_00", same / "scene0001_00", cross / "scene0000_00"):
        report = json.loads((run / "report.json").read_text())
        assert set(report["adapted"]) == {"pt", "mc"}  # --adapt-args reached uda-ros adapt
        assert report["config"]["voxel_size"] == 0.05 and report["config"]["epochs"] == 1
    same_report = json.loads((same / "scene0000_00" / "report.json").read_text())
    cross_report = json.loads((cross / "scene0000_00" / "report.json").read_text())
    # --every 2 keeps 12 of 24 frames; same sequence: 80 % adapt, 20 % test; cross: all of _00 / all of _01.
    assert same_report["frames"]["adapt"] + same_report["frames"]["test"] == 12
    assert same_report["config"]["test_bag"] is None
    assert (cross_report["frames"]["adapt"], cross_report["frames"]["test"]) == (12, 12)
    assert cross_report["config"]["test_bag"].endswith("scene0000_01")
    lines = first.stdout.splitlines()
    assert any("cross sequence: environment 2 (scene0001) skipped, no second sequence" in line and "scene0001_01.sens" in line
               for line in lines), first.stdout
    assert sum("skipped" in line and "scene0001" not in line for line in lines) == 8  # scene0002 .. scene0009
    assert any("environment 10 (scene0009): skipped, no" in line for line in lines)

    bags = sorted((out / "bags" / "every2").glob("*/scannet2bag.json"))
    assert [b.parent.name for b in bags] == ["scene0000_00", "scene0000_01", "scene0001_00"]
    reports = sorted(out.glob("*_5cm/*/report.json"))
    before = mtimes(bags + reports)
    again = run_script(*args)
    assert again.returncode == 0, again.stderr[-3000:]
    assert mtimes(bags + reports) == before
    assert again.stdout.count("kept: converted before from the same sources") == 3
    assert again.stdout.count("its report records this code, configuration and inputs") == 3


def test_no_scene_or_a_bad_flag_is_one_line_and_exit_2(tmp_path):
    data = fx.write_download(tmp_path / "scannet", {})
    for args, message in [
        (common(data, tmp_path / "out"), "none of the scenes asked"),
        ([*common(data, tmp_path / "out"), "--protocols", "same other"], "--protocols"),
        ([*common(data, tmp_path / "out"), "--every", "0"], "--every"),
        ([*common(data, tmp_path / "out"), "--segmenter", "sam"], "--sam-checkpoint"),
        ([*common(data, tmp_path / "out"), "--voxels", "5cm"], "--voxels"),
        ([*common(data, tmp_path / "out"), "--frames", "3"], "unknown option --frames"),
        (["--scannet", str(data)], "--model"),
        ([*common(tmp_path / "elsewhere", tmp_path / "out")], "elsewhere/scans"),
        ([*common(data, tmp_path / "out"), "--out"], "--out needs a value"),
    ]:
        result = run_script(*args, timeout=60)
        err = result.stderr.strip().splitlines()
        assert result.returncode == 2 and len(err) == 1 and message in err[0], (args, result.stderr)
        assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_both_voxel_sizes_what_makes_a_run_stale_and_every_strategy(tmp_path):
    # Staleness is a matter of inputs and settings, not of which strategies train: PT and MC keep the runs
    # that check it short, and the last run, at the default strategies, checks those reach the report.
    data, out = download(tmp_path / "scannet", FRAMES), tmp_path / "out"
    args = [*common(data, out), "--voxels", "0.05 0.03", "--epochs", "1", "--adapt-args", "--strategies pt,mc"]
    first = run_script(*args, timeout=3000)
    assert first.returncode == 0, first.stderr[-3000:]
    for name, rows in [("same_5cm", 2), ("same_3cm", 2), ("cross_5cm", 1), ("cross_3cm", 1)]:
        assert len(table_rows(out / name / "table.md")) == rows
        for run in (out / name).glob("scene*_00"):
            report = json.loads((run / "report.json").read_text())
            assert list(report["adapted"]) == ["pt", "mc"]
            assert report["config"]["voxel_size"] == (0.05 if name.endswith("5cm") else 0.03)
    reports = {p: p.stat().st_mtime_ns for p in out.glob("*/*/report.json")}

    # A sequence downloaded again with other content: it is converted again and the runs on it run again
    # (a run is current by its inputs' content, not their times); the other runs are kept.
    scene, again_downloaded = data / "scans" / "scene0001_00", fx.make_scene(FRAMES, seed=3, **SMALL)
    fx.write_sens(scene / "scene0001_00.sens", again_downloaded)
    fx.write_label_zip(scene / "scene0001_00_2d-label-filt.zip", again_downloaded.labels)
    again = run_script(*args, timeout=3000)
    assert again.returncode == 0, again.stderr[-3000:]
    changed = {p.parent.parent.name + "/" + p.parent.name for p, t in reports.items() if p.stat().st_mtime_ns != t}
    assert changed == {"same_5cm/scene0001_00", "same_3cm/scene0001_00"}
    assert again.stdout.count("kept: converted before from the same sources") == 2

    # Other settings than a kept run's, one at a time: two epochs, then the default strategies. Each runs again.
    cross = ["--protocols", "cross", "--voxels", "0.05", "--epochs", "2"]
    for extra, strategies in ((["--adapt-args", "--strategies pt,mc"], ["pt", "mc"]), ([], list(STRATEGIES))):
        rerun = run_script(*common(data, out), *cross, *extra, timeout=3000)
        assert rerun.returncode == 0, rerun.stderr[-3000:]
        report = json.loads((out / "cross_5cm" / "scene0000_00" / "report.json").read_text())
        assert list(report["adapted"]) == strategies and report["config"]["epochs"] == 2
