"""Signals, durability, isolation: SIGTERM, stale partial writes, fsync, one-rename swaps, ROS domains, map memory."""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from uda_ros.io import atomic
from uda_ros.io.atomic import LOCK_NAME, atomic_path, sweep_partials

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "uda_ros.cli.main", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_partial(parent: Path, proc: subprocess.Popen, timeout: float = 120.0) -> Path:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = [p for p in parent.iterdir() if atomic.is_partial_name(p.name)]
        if found and any(found[0].rglob("*.mcap")):
            return found[0]
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError("no partial write appeared")


SIM = ["sim", "--domain", "target", "--seed", "3", "--frames", "3000", "--size", "64x48"]


def test_sigterm_ends_a_command_like_ctrl_c_and_leaves_no_partial_output(tmp_path):
    proc = _cli(*SIM, "--out", str(tmp_path / "bag"))
    _wait_for_partial(tmp_path, proc)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "uda-ros sim: terminated" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_partials_of_a_killed_command_are_swept_by_the_next_write(tmp_path):
    proc = _cli(*SIM, "--out", str(tmp_path / "bag"))
    stale = _wait_for_partial(tmp_path, proc)
    proc.kill()  # SIGKILL: nothing can clean up
    proc.communicate(timeout=60)
    assert stale.exists() and (stale / LOCK_NAME).exists()
    with atomic_path(tmp_path / "other.txt") as tmp:  # any write into the same directory, another name too
        tmp.write_text("x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["other.txt"]


def test_a_partial_of_a_live_writer_is_never_swept(tmp_path):
    live = tmp_path / ".bag.abcd1234.partial"
    live.mkdir()
    (live / LOCK_NAME).touch()
    holder = subprocess.Popen([sys.executable, "-c", (
        "import fcntl, os, sys, time\n"
        f"fd = os.open({str(live / LOCK_NAME)!r}, os.O_RDWR)\n"
        "fcntl.flock(fd, fcntl.LOCK_EX)\nprint('locked', flush=True)\ntime.sleep(60)\n")],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert sweep_partials(tmp_path, "bag") == [] and live.exists()
    finally:
        holder.kill()
        holder.wait()
    assert sweep_partials(tmp_path, "bag") == [live] and not live.exists()


def test_lockless_partials_of_older_versions_are_swept_only_when_old_and_for_the_same_name(tmp_path):
    old, young, other = (tmp_path / n for n in (".bag.aaaaaaaa.partial", ".bag.bbbbbbbb.partial",
                                                  ".notes.cccccccc.partial"))
    for p in (old, young, other):
        p.mkdir()
    past = time.time() - atomic.UNLOCKED_STALE_S - 60
    os.utime(old, (past, past))
    os.utime(other, (past, past))
    (tmp_path / "user.partial").mkdir()  # not this project's naming
    assert sweep_partials(tmp_path, "bag") == [old]
    assert young.exists() and other.exists() and (tmp_path / "user.partial").exists()


def test_files_and_directories_are_fsynced_before_the_rename_and_the_parent_after(tmp_path, monkeypatch):
    final = tmp_path / "run"
    synced = []
    real = atomic._fsync

    def record(path, *, directory):
        synced.append((Path(path), final.exists()))
        real(path, directory=directory)

    monkeypatch.setattr(atomic, "_fsync", record)
    with atomic_path(final) as tmp:
        (tmp / "sub").mkdir(parents=True)
        (tmp / "report.json").write_text("{}")
        (tmp / "sub" / "a.png").write_bytes(b"x")
    before = {p.name for p, existed in synced if not existed}
    assert {"report.json", "a.png", "sub", "run"} <= before  # every file and directory, before final appears
    assert synced[-1] == (tmp_path, True)  # the parent, after the rename


def test_an_existing_directory_is_swapped_in_one_rename(tmp_path, monkeypatch):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    if not atomic._exchange(a, b):
        pytest.skip("this file system has no RENAME_EXCHANGE")
    final = tmp_path / "bag"
    final.mkdir()
    (final / "old").write_text("old")
    renames = []
    real_replace = os.replace
    monkeypatch.setattr(os, "replace", lambda s, d: renames.append((s, d)) or real_replace(s, d))
    with atomic_path(final) as tmp:
        tmp.mkdir()
        (tmp / "new").write_text("new")
    assert [p.name for p in final.iterdir()] == ["new"]
    assert renames == []  # never a moment where `final` is absent (two renames)


# --- ROS domains -------------------------------------------------------------------------------------


def _lock(path: Path) -> int:
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    fcntl.flock(fd, fcntl.LOCK_EX)
    return fd


def _source_ros_env(lock_dir: Path, *, hold: float = 0.0) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_DOMAIN_ID", "UDA_ROS_DOMAIN_LOCKED")}
    env["UDA_ROS_LOCK_DIR"] = str(lock_dir)
    return subprocess.Popen(["bash", "-c", f'source scripts/ros_env.sh || exit 1; echo "$ROS_DOMAIN_ID"; sleep {hold}'],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_concurrent_runs_never_share_a_ros_domain(tmp_path):
    free = {17, 58}
    held = [_lock(tmp_path / f"uda_ros_domain_{d}.lock") for d in range(1, 101) if d not in free]
    try:
        first = _source_ros_env(tmp_path, hold=30)
        a = int(first.stdout.readline())
        second = _source_ros_env(tmp_path)
        b = int(second.communicate(timeout=30)[0])
        assert {a, b} == free  # the second run skipped the domain the first one holds
        third = _source_ros_env(tmp_path)
        out, err = third.communicate(timeout=30)
        assert b in free and third.returncode == 0  # the second run ended: its domain is free again
        first.kill()
        first.wait()
        held.append(_lock(tmp_path / f"uda_ros_domain_{a}.lock"))
        held.append(_lock(tmp_path / f"uda_ros_domain_{b}.lock"))
        full = _source_ros_env(tmp_path)
        out, err = full.communicate(timeout=30)
        assert full.returncode == 1 and "no free ROS_DOMAIN_ID" in err
    finally:
        for fd in held:
            os.close(fd)


# --- map memory --------------------------------------------------------------------------------------


def test_map_growth_keeps_old_and_new_storage_within_the_budget(monkeypatch):
    from mapping_scenes import SyntheticRoom

    from uda_ros.mapping.config import MapConfig
    from uda_ros.mapping.semantic_tsdf import MapMemoryError, SemanticTSDF

    cfg = MapConfig(memory_budget_mb=16.0, initial_memory_mb=1.0)
    tsdf = SemanticTSDF(cfg)
    peaks = []
    real_grow = SemanticTSDF._grow

    def grow(self, block_count):
        peaks.append((self.capacity_blocks + block_count) * self.bytes_per_block)
        real_grow(self, block_count)

    monkeypatch.setattr(SemanticTSDF, "_grow", grow)
    with pytest.raises(MapMemoryError) as err:
        for f in SyntheticRoom().frames(40):
            tsdf.integrate_frame(f, f.semantic_gt)
    assert "\n" not in str(err.value) and "memory_budget_mb=16" in str(err.value)
    assert len(peaks) >= 2 and max(peaks) <= 16 * 2**20
    assert tsdf.capacity_blocks * tsdf.bytes_per_block > 0.6 * 16 * 2**20  # most of the budget is still usable


def test_adapt_refuses_a_voxel_size_whose_frame_cannot_fit_before_any_work(tmp_path, capsys, monkeypatch):
    from uda_ros.cli.main import main
    from uda_ros.sim.config import SimConfig
    from uda_ros.sim.generate import write_sim_bag

    bag = tmp_path / "bag"
    write_sim_bag(SimConfig(domain="target", seed=4, frames=2, width=640, height=480), bag)  # ~43k blocks a frame
    monkeypatch.setattr("uda_ros.models.checkpoint.load_checkpoint", lambda *a, **k: pytest.fail("work began"))
    assert main(["adapt", str(bag), "--voxel-size", "0.0005", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--voxel-size 0.0005" in err[0] and "memory_budget_mb=2048" in err[0], err
    assert not (tmp_path / "run").exists()


def test_frame_blocks_leave_the_map_unchanged():
    from mapping_scenes import SyntheticRoom

    from uda_ros.mapping.semantic_tsdf import SemanticTSDF

    tsdf = SemanticTSDF()
    f = next(iter(SyntheticRoom().frames(1)))
    n = tsdf.check_frame_fits(f)
    assert n > 0 and tsdf.num_blocks == 0
    assert tsdf.integrate_frame(f, f.semantic_gt) and tsdf.num_blocks == n
    assert np.isfinite(tsdf.peak_bytes(n, n))


def test_a_map_that_outgrows_its_budget_during_adapt_is_one_line(tmp_path, capsys, monkeypatch):
    from uda_ros.cli.main import main
    from uda_ros.mapping.semantic_tsdf import MapMemoryError, SemanticTSDF
    from uda_ros.sim.config import SimConfig
    from uda_ros.sim.generate import write_sim_bag

    bag = tmp_path / "bag"
    write_sim_bag(SimConfig(domain="target", seed=4, frames=3, width=64, height=48), bag)

    def full(self, frame, labels):
        raise MapMemoryError("semantic map memory budget exhausted: (test)")

    monkeypatch.setattr(SemanticTSDF, "integrate_frame", full)
    assert main(["adapt", str(bag), "--strategies", "pt", "--out", str(tmp_path / "run")]) == 2
    err = [line for line in capsys.readouterr().err.replace("\r", "\n").splitlines() if line.startswith("uda-ros")]
    assert len(err) == 1 and "--voxel-size 0.05" in err[0] and "budget exhausted" in err[0]
    assert not (tmp_path / "run").exists()
