"""The code passes ruff's pyflakes (F) and bugbear (B) checks (ruff.toml)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_no_pyflakes_or_bugbear_problem():
    done = subprocess.run([sys.executable, "-m", "ruff", "check", "--select", "F,B", "--output-format", "concise",
                           "uda_ros", "test", "bench"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
