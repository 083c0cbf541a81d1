"""The code passes ruff's checks as ruff.toml selects them (E without E501, F, W, B)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_no_problem_of_the_rules_ruff_toml_selects():
    done = subprocess.run([sys.executable, "-m", "ruff", "check", "--output-format", "concise", "uda_ros", "test",
                           "bench"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
