"""Aggregate run reports into the layout of the paper's Tables I-III.

One row per run (scene), columns PT, MC (with its change vs PT), IR_G, IR_I, IR_GI (each with its
change vs MC), best of each row in bold, and an average row. Changes are relative, in percent of
the reference, as the paper reports them (+3.8% means IR is 1.038 x MC).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uda_ros.errors import InputError

SECTIONS = {"pseudo_labels": ("pt", "mc", "ir_g", "ir_i"), "adapted": ("pt", "mc", "ir_g", "ir_i", "ir_gi")}
TITLES = {"pseudo_labels": "Pseudo-label quality (mIoU %, adapt frames)",
          "adapted": "Adapted model (mIoU %, test frames)"}


@dataclass
class RunRow:
    name: str
    report: dict
    path: Path | None = None  # the run directory, where its figure_rows.npz lies


def load_runs(run_dirs: list[Path]) -> list[RunRow]:
    rows = []
    for d in run_dirs:
        path = d / "report.json" if d.is_dir() else d
        try:
            report = json.loads(path.read_text())
        except FileNotFoundError:
            raise InputError(f"{path}: no report.json (is it a finished `uda-ros adapt` run directory?)") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"{path}: not a valid report ({exc})") from None
        if not isinstance(report, dict) or not ({"pseudo_labels", "adapted"} & set(report)):
            raise InputError(f"{path}: holds neither pseudo_labels nor adapted results")
        rows.append(RunRow(path.parent.name, report, path.parent))
    return rows


def _rel(value: float, ref: float) -> float:
    return (value / ref - 1.0) * 100.0 if ref else float("nan")


def section_matrix(rows: list[RunRow], section: str) -> tuple[list[str], np.ndarray]:
    """(strategies present in any run, values[run, strategy] with NaN where absent)."""
    present = [s for s in SECTIONS[section] if any(s in r.report.get(section, {}) for r in rows)]
    values = np.array([[r.report.get(section, {}).get(s, np.nan) for s in present] for r in rows], dtype=float)
    return present, values.reshape(len(rows), len(present))


def markdown_table(rows: list[RunRow], section: str) -> str:
    strategies, values = section_matrix(rows, section)
    if not strategies:
        return ""
    header = ["scene"]
    for s in strategies:
        header.append(s.upper())
        if s == "mc" and "pt" in strategies:
            header.append("Δ vs PT")
        elif s.startswith("ir") and "mc" in strategies:
            header.append("Δ vs MC")
    names = [r.name for r in rows] + ["**average**"]
    matrix = np.vstack([values, np.nanmean(values, axis=0, keepdims=True)]) if len(rows) else values
    lines = [f"### {TITLES[section]}", "", "| " + " | ".join(header) + " |", "|---|" + "---:|" * (len(header) - 1)]
    for name, vals in zip(names, matrix, strict=True):
        by = dict(zip(strategies, vals, strict=True))
        best = np.nanmax(vals) if np.any(np.isfinite(vals)) else np.nan
        cells = [name]
        for s in strategies:
            v = by[s]
            cells.append("–" if not np.isfinite(v) else (f"**{v:.1f}**" if v == best else f"{v:.1f}"))
            ref = "pt" if s == "mc" else "mc" if s.startswith("ir") else None
            if ref in by and (s == "mc" or s.startswith("ir")):
                d = _rel(v, by[ref])
                cells.append("–" if not np.isfinite(d) else f"{d:+.1f}%")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


#: Scene grids in the manner of the paper's Figure 1 (pseudo-labels) and Figure 4 (adapted models).
SCENE_GRIDS = {"pseudo_labels": "Pseudo-labels per scene: rgb | Y* | Y^MC | Y^IR | GT",
               "adapted": "Adapted models per scene (test frame): rgb | PT | MC | IR_G | IR_I | IR_GI | GT"}


def scene_grid(rows: list[RunRow], group: str, path: Path) -> Path | None:
    """One row per run (its first figure row of `group`), the panels all runs share; None without data."""
    from uda_ros.eval.figure_rows import load_figure_rows
    from uda_ros.eval.figures import label_grid

    picked = [(r.name, fr[0]) for r in rows if r.path is not None
              and (fr := load_figure_rows(r.path / "figure_rows.npz", group))]
    if not picked:
        return None
    panels = [p for p in picked[0][1] if all(p in row for _, row in picked)]
    return label_grid([{p: row[p] for p in panels} for _, row in picked], path, title=SCENE_GRIDS[group],
                      row_titles=[name for name, _ in picked])


def write_table(rows: list[RunRow], out: Path | None) -> str:
    """The Markdown tables; with `out`, also table.md, one grouped-bar plot per section and the scene grids."""
    from uda_ros.eval.figures import strategy_bars
    from uda_ros.eval.report import write_text

    text = "\n".join(t for t in (markdown_table(rows, s) for s in SECTIONS) if t)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        pictures = []
        for section in SECTIONS:
            strategies, values = section_matrix(rows, section)
            if not strategies:
                continue
            groups = {r.name: {s: float(v) for s, v in zip(strategies, vals, strict=True) if np.isfinite(v)}
                      for r, vals in zip(rows, values, strict=True)}
            groups["average"] = {s: float(v) for s, v in zip(strategies, np.nanmean(values, axis=0), strict=True)}
            pictures.append(strategy_bars(groups, out / f"{section}.png", title=TITLES[section]).name)
        for group in SCENE_GRIDS:
            if (grid := scene_grid(rows, group, out / f"scenes_{group}.png")) is not None:
                pictures.append(grid.name)
        write_text(out / "table.md", text + "\n" + "\n".join(f"![{p}]({p})" for p in pictures) + "\n")
    return text
