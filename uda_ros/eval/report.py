"""RUNDIR/report.json and report.md (shared/CONTRACT.md section 4)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from uda_ros.constants import STRATEGIES
from uda_ros.io.atomic import atomic_path

SECTION_TITLES = {
    "pseudo_labels": "Pseudo-label mIoU on the adapt frames (%)",
    "adapted": "Adapted-model mIoU on the test frames (%)",
}


def write_json(path: str | Path, data: Any) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
    return path


def write_text(path: str | Path, text: str) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path


def _ordered(section: dict[str, float]) -> list[tuple[str, float]]:
    known = [(s, section[s]) for s in STRATEGIES if s in section]
    return known + [(k, v) for k, v in section.items() if k not in STRATEGIES]


def render_markdown(report: dict[str, Any], figures: list[str]) -> str:
    """report.md: the two mIoU tables, frame counts, timing and the figures beside it."""
    lines = ["# uda_ros adaptation run", ""]
    cfg = report.get("config", {})
    if cfg:
        lines += [f"- adapt bag: `{cfg.get('bag')}`", f"- test bag: `{cfg.get('test_bag') or '(last 20% of the adapt bag)'}`",
                  f"- voxel size: {cfg.get('voxel_size')} m, segmenter: {cfg.get('segmenter')}, "
                  f"Y* from: {cfg.get('labels_topic') or 'network ' + str(cfg.get('model'))}", ""]
    frames = report.get("frames", {})
    lines += [f"Frames: {frames.get('adapt', 0)} adapt, {frames.get('test', 0)} test, "
              f"{frames.get('integrated', 0)} integrated into the map.", ""]
    for key, title in SECTION_TITLES.items():
        section = report.get(key) or {}
        if not section:
            continue
        rows = _ordered(section)
        best = max(v for _, v in rows)
        lines += [f"## {title}", "", "| " + " | ".join(s.upper() for s, _ in rows) + " |",
                  "|" + "---:|" * len(rows),
                  "| " + " | ".join((f"**{v:.1f}**" if v == best else f"{v:.1f}") for _, v in rows) + " |", ""]
    timing = report.get("timing_s", {})
    if timing:
        lines += ["## Timing (s)", "", "| " + " | ".join(timing) + " |", "|" + "---:|" * len(timing),
                  "| " + " | ".join(f"{v:.1f}" for v in timing.values()) + " |", ""]
    if figures:
        lines += ["## Figures", ""] + [f"![{Path(f).stem}]({f})" for f in figures] + [""]
    return "\n".join(lines)
