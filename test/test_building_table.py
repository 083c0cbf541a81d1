"""scripts/building_table.py over several buildings: mean ± standard error, the bold rule, mixed runs refused."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "building_table.py"


def _building(root: Path, seed: int, previous: dict, offline: dict, epochs: int = 10) -> Path:
    runs = root / str(seed)
    for name, adapted in (("previous", previous), ("offline", offline)):
        (runs / name).mkdir(parents=True)
        prov = {"commit": "abc", "dirty": False, "code": "c0de", "config": {"adapt": {"epochs": epochs, "name": name}}}
        report = {"adapted": adapted, "config": {"bag": f"/x/bags/building{seed}/seq0"}, "provenance": prov,
                  "timing_s": {"train": 1.0}}
        (runs / name / "report.json").write_text(json.dumps(report))
    return runs


def _table(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True, timeout=120)


def test_summary_over_buildings_and_mixed_configurations(tmp_path):
    runs = [_building(tmp_path, 400 + i, {"pt": 30.0 + i, "mc": 32.0 + i, "ir_gi": 33.0 + i + 0.1 * i},
                      {"pt": 30.0 + i, "mc": 33.0 - i, "ir_gi": 33.0}) for i in range(3)]
    done = _table(*runs, "--out", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    text = (tmp_path / "out" / "README.md").read_text()
    # previous: ir_gi 33.0, 34.1, 35.2 leads mc 32, 33, 34 by 1.0, 1.1, 1.2 (s.e. 0.06): bold
    assert "| continual (round before's models + replay memory) | 31.0 ± 0.6 | 33.0 ± 0.6 | **34.1 ± 0.6** |" in text
    # offline: ir_gi 33 against mc 33, 32, 31: a lead of 1 with s.e. 0.58 -> bold; pt is behind
    assert "| offline, once at the end | 31.0 ± 0.6 | 32.0 ± 0.6 | **33.0 ± 0.0** |" in text
    assert "Commits: abc (6)." in text
    _building(tmp_path / "other", 400, {"pt": 1.0}, {"pt": 1.0}, epochs=5)
    mixed = _table(*runs[:2], tmp_path / "other" / "400", "--out", tmp_path / "mixed")
    assert mixed.returncode == 2 and len(mixed.stderr.strip().splitlines()) == 1 and "--allow-mixed" in mixed.stderr
    allowed = _table(*runs[:2], tmp_path / "other" / "400", "--out", tmp_path / "mixed", "--allow-mixed")
    assert allowed.returncode == 0 and "adapt.epochs" in (tmp_path / "mixed" / "README.md").read_text()
