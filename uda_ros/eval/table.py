"""Aggregate run reports into the layout of the paper's Tables I-III.

One row per scene, columns PT, MC (with its change vs PT), IR_G, IR_I, IR_GI and, where run, IR_3D
(each with its change vs MC), best of each row in bold, and an average row. Changes are relative, in
percent of the reference, as the paper reports them (+3.8% means IR is 1.038 x MC).

Runs of one scene (same run-directory name) with different training seeds are averaged into that
scene's row: fine-tuning noise moves a 3-scene average by a few tenths of a point, as much as the
gaps between strategies, so one seed cannot rank them. The single-seed averages are printed below
the average so the spread stays visible.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uda_ros.constants import OPTIONAL_STRATEGIES, STRATEGIES
from uda_ros.errors import InputError
from uda_ros.eval import provenance
from uda_ros.eval.figure_rows import load_figure_rows
from uda_ros.eval.figures import label_grid, strategy_bars
from uda_ros.eval.report import write_text
from uda_ros.io import outputs
from uda_ros.io.outputs import TABLE_FILES as outputs_table_files

#: The strategies of each section in column order (ir_gi trains on two label sets, so it has none of its own);
#: a table shows those its runs hold.
SECTIONS = {"pseudo_labels": ("pt", "mc", "ir_g", "ir_i", "ir_3d"), "adapted": STRATEGIES + OPTIONAL_STRATEGIES}
TITLES = {"pseudo_labels": "Pseudo-label quality (mIoU %, adapt frames)",
          "adapted": "Adapted model (mIoU %, test frames)"}


@dataclass
class RunRow:
    name: str
    report: dict
    path: Path | None = None  # the run directory, where its figure_rows.npz lies
    seeds: tuple[int | None, ...] = (None,)  # training seeds of the run(s) behind this row


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def check_report(report, path: Path) -> None:
    """InputError (one line naming the file and the key) unless `report` has the shape `uda-ros adapt` writes."""
    if not isinstance(report, dict):
        raise InputError(f"{path}: holds a JSON {type(report).__name__}, not a report object")
    if not ({"pseudo_labels", "adapted"} & set(report)):
        raise InputError(f"{path}: holds neither pseudo_labels nor adapted results")
    for section in (*SECTIONS, "pseudo_labels_oracle"):
        if section not in report:
            continue
        values = report[section]
        if not isinstance(values, dict):
            raise InputError(f"{path}: {section} is {json.dumps(values)[:40]}, expected an object of mIoU numbers")
        for strategy, value in values.items():
            if not _number(value):
                raise InputError(f"{path}: {section}.{strategy} is {json.dumps(value)[:40]}, expected a number (mIoU %)")
    purity = report.get("instance_purity", {})
    if not isinstance(purity, dict) or not all(
            isinstance(v, dict) and all(_number(x) for x in v.values()) for v in purity.values()):
        raise InputError(f"{path}: instance_purity is {json.dumps(purity)[:40]}, expected label set -> "
                         "{purity, wrong} numbers")
    config = report.get("config", {})
    if not isinstance(config, dict):
        raise InputError(f"{path}: config is {json.dumps(config)[:40]}, expected an object")
    seed = config.get("seed")
    if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
        raise InputError(f"{path}: config.seed is {json.dumps(seed)[:40]}, expected an integer training seed")


def load_runs(run_dirs: list[Path]) -> list[RunRow]:
    """The reports of run directories (or report.json files), each checked (InputError names file and key)."""
    rows = []
    for d in run_dirs:
        d = Path(d)
        path = d / "report.json" if d.is_dir() and d.name != "report.json" else d
        if path.is_dir():
            raise InputError(f"{path}: is a directory, not a report file")
        try:
            report = json.loads(path.read_text())
        except FileNotFoundError:
            raise InputError(f"{path}: no report.json (is it a finished `uda-ros adapt` run directory?)") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"{path}: not a valid report ({exc})") from None
        except OSError as exc:
            raise InputError(f"{path}: cannot be read ({exc.strerror or exc})") from None
        check_report(report, path)
        seed = report.get("config", {}).get("seed")
        rows.append(RunRow(path.parent.name, report, path.parent, (seed,)))
    return rows


def table_runs(table_dir: Path) -> list[RunRow]:
    """The runs of a table directory: every report.json under it, in path order, loaded by load_runs (a
    committed table keeps each room's run directory, or its report, beside its table.md)."""
    paths = sorted(Path(table_dir).glob("**/report.json"))
    if not paths:
        raise InputError(f"{table_dir}: no report.json under it")
    return load_runs(paths)


def by_scene(rows: list[RunRow]) -> dict[str, list[RunRow]]:
    """Runs grouped by scene name, in first-seen order; a scene given twice with one seed is refused."""
    groups: dict[str, list[RunRow]] = {}
    for r in rows:
        runs = groups.setdefault(r.name, [])
        if clash := next((o for o in runs if o.seeds == r.seeds), None):
            seed = "no recorded training seed" if r.seeds == (None,) else f"training seed {r.seeds[0]}"
            raise InputError(f"{r.path}: scene {r.name} with {seed} is already given by {clash.path}")
        runs.append(r)
    return groups


def merge_seeds(rows: list[RunRow]) -> list[RunRow]:
    """One row per scene name, in first-seen order: each strategy's mean over that scene's runs."""
    merged = []
    for name, runs in by_scene(rows).items():
        report = {}
        for section, strategies in SECTIONS.items():
            means = {s: float(np.mean(v)) for s in strategies
                     if (v := [r.report[section][s] for r in runs if s in r.report.get(section, {})])}
            if means:
                report[section] = means
        for key in ("pseudo_labels_oracle", "instance_purity"):  # pseudo-labels do not depend on the seed
            if key in runs[0].report:
                report[key] = runs[0].report[key]
        merged.append(RunRow(name, report, runs[0].path, tuple(sd for r in runs for sd in r.seeds)))
    return merged


def seed_averages(rows: list[RunRow], section: str, strategies: list[str]) -> dict[int, np.ndarray]:
    """Per training seed that every scene was run with: the average over scenes of that seed's runs."""
    scenes = list(by_scene(rows))
    out = {}
    for seed in sorted({sd for r in rows for sd in r.seeds if sd is not None}):
        runs = [r for r in rows if r.seeds == (seed,)]
        if sorted(r.name for r in runs) == sorted(scenes):
            _, values = section_matrix(runs, section, strategies)
            out[seed] = np.nanmean(values, axis=0)
    return out


UNKNOWN = "unknown configuration"


def _settings(prov: dict) -> dict:
    """A run's code fingerprint and resolved configuration without its training seed (the one setting the
    runs of a table vary on purpose); inputs are the scenes, not settings."""
    config = json.loads(json.dumps(prov["config"]))
    config.get("adapt", {}).pop("seed", None)
    for train in (config.get("train") or {}).values():
        if isinstance(train, dict):
            train.pop("seed", None)
    return {"code": prov.get("code"), **config}


def configuration(report: dict) -> str:
    """The key of a run's configuration (_settings as JSON), or UNKNOWN for a report without provenance."""
    prov = report.get("provenance")
    if not isinstance(prov, dict) or not isinstance(prov.get("config"), dict):
        return UNKNOWN
    return json.dumps(_settings(prov), sort_keys=True)


def configurations(runs: list[RunRow]) -> dict[str, list[RunRow]]:
    groups: dict[str, list[RunRow]] = {}
    for r in runs:
        groups.setdefault(configuration(r.report), []).append(r)
    return groups


def _label(key: str) -> str:
    import hashlib

    return UNKNOWN if key == UNKNOWN else "configuration " + hashlib.sha256(key.encode()).hexdigest()[:8]


def provenance_summary(runs: list[RunRow]) -> str:
    """Which commits and configurations the runs hold, in one paragraph."""
    commits: dict[str, int] = {}
    for r in runs:
        prov = r.report.get("provenance")
        if isinstance(prov, dict):
            name = (prov.get("commit") or "no git checkout")[:10] + (" (dirty)" if prov.get("dirty") else "")
            commits[name] = commits.get(name, 0) + 1
    groups = configurations(runs)
    parts = [f"{_label(k)} ({len(v)} run{'s' * (len(v) != 1)})" for k, v in groups.items()]
    text = f"Provenance of the {len(runs)} run{'s' * (len(runs) != 1)}: " + ", ".join(parts) + "."
    if commits:
        text += " Commits: " + ", ".join(f"{c} ({n})" for c, n in commits.items()) + "."
    if UNKNOWN in groups:
        text += (f" {len(groups[UNKNOWN])} report{'s' * (len(groups[UNKNOWN]) != 1)} record no provenance (written "
                 "before reports recorded it): their code and configuration are unknown.")
    return text + "\n"


def check_mixed(runs: list[RunRow], allow_mixed: bool = False) -> str:
    """Refuses (InputError, one line) runs of more than one configuration unless allow_mixed; then returns the
    settings that differ, one line each (empty for one configuration)."""
    groups = configurations(runs)
    if len(groups) < 2:
        return ""
    if not allow_mixed:
        other = next(iter(list(groups.values())[1]))
        raise InputError(f"{other.path}: the runs hold {len(groups)} configurations ("
                         + ", ".join(f"{_label(k)}: {len(v)} runs" for k, v in groups.items())
                         + "); refusing to average them (--allow-mixed averages them and lists the differences)")
    settings = {_label(k): (_settings(v[0].report["provenance"]) if k != UNKNOWN else {}) for k, v in groups.items()}
    lines = ["Mixed configurations (--allow-mixed): the runs differ in"]
    for key, values in provenance.differences(settings).items():
        lines.append(f"- {key}: " + "; ".join(f"{name} {json.dumps(v)}" for name, v in values.items()))
    return "\n".join(lines) + "\n"


def _rel(value: float, ref: float) -> float:
    return (value / ref - 1.0) * 100.0 if ref else float("nan")


def paired_deltas(rows: list[RunRow], section: str, unit: str) -> str:
    """Each strategy minus MC row by row (`unit`: what a row is), in points: mean ± standard error and
    in how many rows it is above MC. Empty without MC or with fewer than two rows."""
    strategies, values = section_matrix(rows, section)
    if "mc" not in strategies:
        return ""
    mc = values[:, strategies.index("mc")]
    parts = []
    for i, s in enumerate(strategies):
        if s in ("pt", "mc"):
            continue
        d = values[:, i] - mc
        d = d[np.isfinite(d)]
        if len(d) < 2:
            continue
        parts.append(f"{s.upper()} {d.mean():+.2f} ± {d.std(ddof=1) / np.sqrt(len(d)):.2f} "
                     f"(above MC in {int((d > 0).sum())} of {len(d)})")
    return (f"Against MC, {unit} by {unit}, in points (mean ± standard error over the {unit}s): "
            + "; ".join(parts) + ".\n" if parts else "")


def seed_spread(runs: list[RunRow], section: str, strategies: list[str]) -> dict[str, dict[str, float]]:
    """Standard deviation over training seeds: of each scene's runs, and ("average") of the single-seed averages."""
    spread = {}
    for name, scene_runs in by_scene(runs).items():
        _, values = section_matrix(scene_runs, section, strategies)
        if len(values) > 1:
            spread[name] = dict(zip(strategies, np.nanstd(values, axis=0, ddof=1).tolist(), strict=True))
    if len(per_seed := seed_averages(runs, section, strategies)) > 1:
        spread["average"] = dict(zip(strategies, np.std(list(per_seed.values()), axis=0, ddof=1).tolist(),
                                     strict=True))
    return spread


def section_matrix(rows: list[RunRow], section: str,
                   strategies: list[str] | None = None) -> tuple[list[str], np.ndarray]:
    """(strategies present in any run, or those given; values[run, strategy] with NaN where absent)."""
    present = strategies if strategies is not None else [
        s for s in SECTIONS[section] if any(s in r.report.get(section, {}) for r in rows)]
    values = np.array([[r.report.get(section, {}).get(s, np.nan) for s in present] for r in rows], dtype=float)
    return present, values.reshape(len(rows), len(present))


def mean_se(units: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per column of units[unit, strategy]: the mean and its standard error (NaN with fewer than two units).
    A column with a missing unit has no mean: an average over fewer units would not be comparable."""
    n = units.shape[0]
    mean = units.mean(axis=0) if n else np.full(units.shape[1], np.nan)
    se = units.std(axis=0, ddof=1) / np.sqrt(n) if n > 1 else np.full(units.shape[1], np.nan)
    return mean, se


def leader(units: np.ndarray) -> int | None:
    """The column to bold: the best mean, where its lead over the runner-up exceeds the standard error of
    their paired difference over the units (rooms, seeds); None when it does not, or with one unit."""
    mean, _ = mean_se(units)
    order = [i for i in np.argsort(-np.nan_to_num(mean, nan=-np.inf)) if np.isfinite(mean[i])]
    if len(order) < 2 or units.shape[0] < 2:
        return None
    d = units[:, order[0]] - units[:, order[1]]
    return int(order[0]) if d.mean() > d.std(ddof=1) / np.sqrt(len(d)) else None


def _cell(mean: float, se: float, bold: bool) -> str:
    if not np.isfinite(mean):
        return "–"
    text = f"{mean:.1f}" + (f" ± {se:.1f}" if np.isfinite(se) else "")
    return f"**{text}**" if bold else text


def markdown_table(runs: list[RunRow], section: str) -> str:
    """One row a scene (mean ± standard error over its training seeds), the average (over rooms and seeds:
    every run for the adapted models, every scene for the pseudo-labels, which no training seed changes),
    the single-seed averages, and bold only where a lead exceeds the standard error of the paired difference."""
    rows = merge_seeds(runs)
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
    adapted = section == "adapted"
    scenes = by_scene(runs)
    # Each row's units: the values its mean and standard error are taken over.
    units = [section_matrix(scenes[r.name], section, strategies)[1] if adapted else values[i:i + 1]
             for i, r in enumerate(rows)]
    names = [r.name for r in rows] + ["**average**"]
    units.append(section_matrix(runs, section, strategies)[1] if adapted else values)
    lines = [f"### {TITLES[section]}", ""]
    if any(len(r.seeds) > 1 for r in rows):
        per_seed = seed_averages(runs, section, strategies)
        for sd in per_seed:
            names.append(f"average, seed {sd}")
            units.append(section_matrix([r for r in runs if r.seeds == (sd,)], section, strategies)[1])
        counts = sorted({len(r.seeds) for r in rows})
        seeds = ", ".join(map(str, sorted({sd for r in rows for sd in r.seeds if sd is not None})))
        runs_each = str(counts[0]) if len(counts) == 1 else f"{counts[0]} to {counts[-1]}"
        lines += [f"Each scene: the mean of its runs, {runs_each} a scene, with training seeds {seeds}. "
                  "Rows \"average, seed k\" are the single-seed averages.", ""]
    oracle = oracle_units(rows, strategies) if section == "pseudo_labels" else None
    if oracle is not None:
        names.append("*oracle instance masks (upper bound: uses ground truth)*")
        units.append(oracle)
    n_seeds = len({sd for r in rows for sd in r.seeds})
    lines += [f"{len(rows)} scene{'s' * (len(rows) != 1)}"
              + ("" if section == "pseudo_labels" else f", {n_seeds} training seed{'s' * (n_seeds != 1)}")
              + ". Cells: mean ± standard error (over the training seeds of a scene; over "
              + ("rooms and seeds" if adapted else "scenes") + " in the averages); bold: the best, where its lead "
              "over the runner-up exceeds the standard error of their paired difference.", ""]
    lines += ["| " + " | ".join(header) + " |", "|---|" + "---:|" * (len(header) - 1)]
    for name, u in zip(names, units, strict=True):
        mean, se = mean_se(u)
        best = leader(u)
        by = dict(zip(strategies, mean, strict=True))
        cells = [name]
        for i, s in enumerate(strategies):
            cells.append(_cell(mean[i], se[i], i == best))
            ref = "pt" if s == "mc" else "mc" if s.startswith("ir") else None
            if ref in by and (s == "mc" or s.startswith("ir")):
                d = _rel(mean[i], by[ref])
                cells.append("–" if not np.isfinite(d) else f"{d:+.1f}%")
        lines.append("| " + " | ".join(cells) + " |")
    # Pseudo-labels do not depend on the training seed: one pair per scene, not per run.
    deltas = paired_deltas(runs, section, "run") if adapted else paired_deltas(rows, section, "scene")
    return "\n".join(lines) + "\n" + (f"\n{deltas}" if deltas else "")


def oracle_units(rows: list[RunRow], strategies: list[str]) -> np.ndarray | None:
    """Per scene, the pseudo-labels that ground-truth instance masks give (report pseudo_labels_oracle); PT's
    and MC's cells are what the network's own labels give (no masks involved), a masked set the oracle did
    not make (Y^IR3D) has none."""
    oracle = [r.report["pseudo_labels_oracle"] for r in rows if r.report.get("pseudo_labels_oracle")]
    if len(oracle) != len(rows) or not rows:
        return None
    _, values = section_matrix(rows, "pseudo_labels", strategies)
    for i, s in enumerate(strategies):
        if s in oracle[0] or s not in ("pt", "mc"):
            values[:, i] = [o.get(s, np.nan) for o in oracle]
    return values


PURITY_SETS = {"pt": "Y*", "mc": "Y^MC", "ir_g": "Y^IR grid", "ir_i": "Y^IR informed", "ir_3d": "Y^IR3D"}


def purity_table(rows: list[RunRow]) -> str:
    """Per scene and label set: instance purity and the share of instances wrong as a whole (a diagnostic)."""
    rows = [r for r in rows if r.report.get("instance_purity")]
    if not rows:
        return ""
    sets = [s for s in PURITY_SETS if s in rows[0].report["instance_purity"]]
    lines = ["### Instance purity (ground-truth instances of the scored adapt frames, %)", "",
             "Purity: area-weighted share of an instance's pixels holding its majority label. Wrong: share of "
             "instances whose majority label is not their class; refinement cannot fix those.", "",
             "| scene | " + " | ".join(f"{PURITY_SETS[s]} purity | {PURITY_SETS[s]} wrong" for s in sets) + " |",
             "|---|" + "---:|---:|" * len(sets)]
    table = [[r.report["instance_purity"][s][k] for s in sets for k in ("purity", "wrong")] for r in rows]
    for name, vals in zip([r.name for r in rows] + ["**average**"], [*table, np.mean(table, axis=0)], strict=True):
        lines.append(f"| {name} | " + " | ".join(f"{v:.1f}" for v in vals) + " |")
    return "\n".join(lines) + "\n"


#: Scene grids in the manner of the paper's Figure 1 (pseudo-labels) and Figure 4 (adapted models); the title
#: goes on with the panels the runs share (grid_title).
SCENE_GRIDS = {"pseudo_labels": "Pseudo-labels per scene", "adapted": "Adapted models per scene (test frame)"}


def grid_title(group: str, picked: list[tuple[str, dict[str, np.ndarray]]]) -> str:
    return f"{SCENE_GRIDS[group]}: " + " | ".join(picked[0][1])


def _scene_rows(rows: list[RunRow], group: str) -> list[tuple[str, dict[str, np.ndarray]]]:
    """(scene name, its first figure row of `group`) of every run that has one; the panels all share."""
    picked = [(r.name, fr[0]) for r in rows if r.path is not None
              and (fr := load_figure_rows(r.path / "figure_rows.npz", group))]
    if not picked:
        return []
    panels = [p for p in picked[0][1] if all(p in row for _, row in picked)]
    return [(name, {p: row[p] for p in panels}) for name, row in picked]


def scene_grid(rows: list[RunRow], group: str, path: Path) -> Path | None:
    """One row per run (its first figure row of `group`), the panels all runs share; None without data."""
    picked = _scene_rows(rows, group)
    if not picked:
        return None
    return label_grid([row for _, row in picked], path, title=grid_title(group, picked),
                      row_titles=[n for n, _ in picked])


#: Every file `write_table` may write into its directory (outputs.TABLE_FILES: "table.md", "<section>.png",
#: "scenes_<group>.png"); those a new table does not write are removed.
TABLE_FILES = outputs_table_files


def check_table_out(out: Path, run_dirs: list[Path], *, force: bool = False) -> None:
    """Refuse (InputError) a table directory that is a run directory, a file the table reads, or (unless
    force) a directory that is not a table of this project. A table inside a run directory is fine."""
    out = Path(out)
    real = Path(os.path.realpath(out))
    runs = [Path(d).parent if Path(d).name == "report.json" else Path(d) for d in run_dirs]
    for run in runs:
        if real == Path(os.path.realpath(run)):
            raise InputError(f"--out {out}: is the run directory {run}, whose report and figures it would overwrite; "
                             "choose another --out (refused even with --force)")
    reads = [run / name for run in runs for name in ("report.json", "figure_rows.npz")]
    outputs.check_out(out, outputs.TABLE_DIR, inputs=reads, force=force, inputs_may_lie_inside=True)


def write_table(runs: list[RunRow], out: Path | None, *, force: bool = False, allow_mixed: bool = False,
                sections: tuple[str, ...] = tuple(SECTIONS)) -> str:
    """The Markdown tables; with `out`, also table.md, one grouped-bar plot per section and the scene grids.

    Every input (reports and figure_rows.npz) is read and checked before anything is written; table.md
    is written first (it marks the directory as a table of this project), then the plots. Files of
    TABLE_FILES that this table does not write are removed; other files in `out` are left alone. Runs of
    different configurations are refused unless allow_mixed (check_mixed). sections: which of SECTIONS
    (e.g. only the pseudo-labels, which no training seed changes).
    """
    mixed = check_mixed(runs, allow_mixed)
    rows = merge_seeds(runs)
    text = "\n".join(t for t in (provenance_summary(runs), mixed, *(markdown_table(runs, s) for s in sections),
                                  purity_table(rows)) if t)
    if out is None:
        return text
    out = Path(out)
    check_table_out(out, [r.path for r in runs if r.path is not None], force=force)
    bars = []
    for section in sections:
        strategies, values = section_matrix(rows, section)
        if not strategies:
            continue
        groups = {r.name: {s: float(v) for s, v in zip(strategies, vals, strict=True) if np.isfinite(v)}
                  for r, vals in zip(rows, values, strict=True)}
        groups["average"] = {s: float(v) for s, v in zip(strategies, values.mean(axis=0), strict=True)}
        errors = seed_spread(runs, section, strategies) or None  # empty: one run a scene
        title = TITLES[section] + (" ± std over training seeds" if errors else "")
        bars.append((out / f"{section}.png", groups, title, errors))
    grids = [(out / f"scenes_{group}.png", group, picked) for group in SCENE_GRIDS
             if group in sections and (picked := _scene_rows(rows, group))]
    pictures = [p.name for p, *_ in bars] + [p.name for p, *_ in grids]
    if os.path.lexists(out) and not out.is_dir():  # a file, replaced only with force (check_table_out)
        out.unlink()
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "table.md", text + "\n" + "\n".join(f"![{p}]({p})" for p in pictures) + "\n")
    for path, groups, title, errors in bars:
        strategy_bars(groups, path, title=title, errors=errors)
    for path, group, picked in grids:
        label_grid([row for _, row in picked], path, title=grid_title(group, picked),
                   row_titles=[n for n, _ in picked])
    for name in TABLE_FILES:
        if name != "table.md" and name not in pictures:
            (out / name).unlink(missing_ok=True)
    return text
