"""Writes every figure of README.md's result blocks (between <!-- NAME:start --> and <!-- NAME:end -->) from
the run reports committed under docs/results/, so the README never carries a figure typed by hand.

    .venv/bin/python scripts/readme_table.py            # rewrite the blocks of README.md
    .venv/bin/python scripts/readme_table.py --check    # exit 1 and print the difference if a block is stale

test/test_readme.py runs the check. Each block names the commit and the configuration its reports were made
with: from each report's `provenance` (report.json, docs/CONTRACT.md) or, for reports that predate it, from the
table directory's provenance.json in the same shape, recorded from the run's log.
"""

from __future__ import annotations

import argparse
import difflib
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from uda_ros.errors import InputError  # noqa: E402
from uda_ros.eval.table import by_scene, leader, mean_se, table_runs  # noqa: E402
from uda_ros.mapping.config import MapConfig  # noqa: E402

#: The tables the README shows; when new tables are committed, point these at them and rerun the script.
TABLES = ROOT / "docs" / "results" / "tables"
SAME, CROSS = TABLES / "same_5cm", TABLES / "cross_5cm"
#: The committed run of scripts/demo.sh (its report.json, report.md and table).
DEMO = ROOT / "docs" / "results" / "demo"
ADAPTED = ("pt", "mc", "ir_g", "ir_i", "ir_gi")
ADAPTED_NAMES = ("PT", "MC", "IR_G", "IR_I", "IR_GI")
PSEUDO = ("pt", "mc", "ir_g", "ir_i")
PSEUDO_NAMES = ("Y\\*", "Y^MC", "Y^IR grid", "Y^IR informed")
#: The paper's relative gains on ScanNet (its Tables I-III), quoted beside ours.
PAPER_PSEUDO = {"mc": "+3.9 %", "ir_g": "+3.8 %", "ir_i": "+4.1 %"}
PAPER_IR_GI_OVER_MC = "+6.7 %"
#: Config fields that differ from run to run of one table by design (paths, the training seed, parallelism).
PER_RUN = frozenset({"bag", "out", "test_bag", "seed", "train_workers", "figure_rows", "save_models", "device"})


@dataclass(frozen=True)
class Table:
    """The reports of one table directory: per room, the runs of its training seeds."""

    rooms: dict[str, list[dict]]
    commits: tuple[str, ...]
    config: dict
    seeds: tuple[int, ...]

    def mean(self, section: str, keys: tuple[str, ...]) -> np.ndarray:
        """rooms x keys: each room's figure averaged over its training seeds."""
        return np.array([[np.mean([r[section][k] for r in runs]) for k in keys] for runs in self.rooms.values()])


def _leaves(d: dict) -> dict:
    """Every non-dict value of a nested dict by its own key (config sections nest in provenance)."""
    out = {}
    for k, v in d.items():
        out.update(_leaves(v) if isinstance(v, dict) else {k: v})
    return out


def _method_config(report: dict, provenance: dict) -> dict:
    resolved = dict(provenance.get("config", {}))
    # One training config a strategy (two-set strategies at half the epochs): compared, by strategy, but
    # not flattened over the adapt config's settings, which the heading shows.
    train = resolved.pop("train", None) or {}
    cfg = {**_leaves(report.get("config", {})), **_leaves(resolved)}
    cfg.update({f"train.{s}.{k}": v for s, t in train.items() if isinstance(t, dict) for k, v in t.items()
                if k != "seed"})
    if "model" in cfg and cfg["model"]:
        cfg["model"] = Path(cfg["model"]).name
    return {k: v for k, v in cfg.items() if k not in PER_RUN}


def load_table(table_dir: Path) -> Table:
    """The runs of a table directory (eval/table.py's loader: checked reports, one a room and training seed),
    with the commit and configuration they were made with."""
    sidecar = table_dir / "provenance.json"
    recorded = json.loads(sidecar.read_text()) if sidecar.exists() else {}
    try:
        rooms = by_scene(table_runs(table_dir))
    except InputError as exc:
        raise SystemExit(f"readme_table: {exc}") from None
    commits, seeds, configs = set(), set(), {}
    for run in (run for runs in rooms.values() for run in runs):
        path, report = run.path / "report.json", run.report
        prov = report.get("provenance") or recorded
        if "commit" not in prov:
            raise SystemExit(f"readme_table: {path} has no provenance and {sidecar} no commit")
        if run.seeds == (None,):
            raise SystemExit(f"readme_table: {path} records no training seed (config.seed)")
        commits.add(prov["commit"][:7] + ("+dirty" if prov.get("dirty") else ""))
        seeds.update(run.seeds)
        cfg = _method_config(report, prov)
        configs[json.dumps(cfg, sort_keys=True, default=str)] = path
    if len(configs) > 1:
        a, b = (json.loads(c) for c in list(configs)[:2])
        diff = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
        raise SystemExit(f"readme_table: {table_dir} holds reports of different configurations ({', '.join(diff)})")
    return Table({name: [run.report for run in runs] for name, runs in rooms.items()}, tuple(sorted(commits)),
                 json.loads(next(iter(configs))), tuple(sorted(seeds)))


def _room_id(run_dir_name: str) -> int:
    return int(re.sub(r"\D", "", run_dir_name))


def _room_names(table: Table) -> str:
    ids = [_room_id(name) for name in table.rooms]
    if ids == list(range(ids[0], ids[0] + len(ids))) and len(ids) > 2:
        return f"{len(ids)} rooms ({ids[0]}–{ids[-1]})"
    return f"{len(ids)} rooms ({', '.join(map(str, ids))})"


def provenance_line(table: Table, training: bool = True) -> str:
    """Rooms, seeds, commit and configuration of a table, for its block's heading (training=False: the map's only)."""
    head = f"{_room_names(table)}"
    if training:
        seeds = ", ".join(map(str, table.seeds))
        head += f", training seed{'s' if len(table.seeds) > 1 else ''} {seeds}"
    return f"{head}; {settings_line(table, training)}"


def settings_line(table: Table, training: bool = True) -> str:
    """The commit and configuration of a table's reports."""
    c = table.config
    vote, today = c.get("vote_weight"), MapConfig().vote_weight
    if vote is None:
        vote_note = f"the map's `MapConfig.vote_weight` is not recorded (today's default is `{today}`)"
    elif vote != today:
        vote_note = f"map votes **by {vote}** (`MapConfig.vote_weight: {vote}`; today's default is `{today}`)"
    else:
        vote_note = f"map votes by {vote} (`MapConfig.vote_weight`, today's default)"
    parts = [f"{c['segmenter']} segmenter", f"{c['voxel_size'] * 100:g} cm voxels", f"Y^MC fill {c['mc_fill']}"]
    if training:
        parts += [f"{c['epochs']} epochs", f"lr {c['lr']:g}", f"batch {c['batch_size']}",
                  "BatchNorm frozen" if c["freeze_batchnorm"] else "BatchNorm updated"]
        if "loss" in c:
            parts.append(f"loss {c['loss']}")
    return f"made at commit {', '.join(table.commits)}; " + ", ".join(parts) + f"; {vote_note}."


def _frames(table: Table, kind: str) -> str:
    counts = {r["frames"][kind] for runs in table.rooms.values() for r in runs}
    return f"{min(counts)}–{max(counts)}" if len(counts) > 1 else str(counts.pop())


def _mean_se(x: np.ndarray) -> tuple[float, float]:
    """Mean and standard error of one column of per-room values (eval/table.py's rule)."""
    mean, se = mean_se(x[:, None])
    return float(mean[0]), float(se[0])


def adapted_block(table: Table, title: str, paper: str = "") -> str:
    values = table.mean("adapted", ADAPTED)
    n = len(values)
    best = leader(values)
    lines = [f"**{title}** (mIoU %, {_frames(table, 'test')} test frames a room) — {provenance_line(table)}", "",
             "| room | " + " | ".join(ADAPTED_NAMES) + " |", "|---|" + "---:|" * len(ADAPTED)]
    for name, v in zip(table.rooms, values, strict=True):
        lines.append(f"| room {_room_id(name)} | " + " | ".join(f"{x:.1f}" for x in v) + " |")
    cells = []
    for i in range(len(ADAPTED)):
        m, se = _mean_se(values[:, i])
        cells.append(f"**{m:.2f}** ± {se:.2f}" if i == best else f"{m:.2f} ± {se:.2f}")
    per_room = f", each the mean of its {len(table.seeds)} seeds" if len(table.seeds) > 1 else ""
    lines.append(f"| **mean ± s.e. over {n} rooms{per_room}** | " + " | ".join(cells) + " |")
    lines.append("")
    mc = values[:, 1]
    against = []
    for i in (4, 3, 2):
        m, se = _mean_se(values[:, i] - mc)
        against.append(f"{ADAPTED_NAMES[i]} {m:+.2f} ± {se:.2f} (above MC in {int((values[:, i] > mc).sum())} of {n})")
    m, se = _mean_se(mc - values[:, 0])
    mean = values.mean(axis=0)
    quoted = f"; the paper's IR_GI over MC: {paper}" if paper else ""
    lines.append(f"Against MC, room by room, in mIoU points (mean ± standard error): {'; '.join(against)}. "
                 f"MC against PT: {m:+.2f} ± {se:.2f}. Relative to the means: IR_GI "
                 f"{100 * (mean[4] / mean[1] - 1):+.1f} % over MC{quoted}. Bold: best only where its margin over "
                 f"the runner-up exceeds that margin's standard error"
                 f"{'' if best is not None else ' (none here)'}.")
    return "\n".join(lines)


def pseudo_block(same: Table, cross: Table) -> str:
    lines = [f"**Pseudo-labels** (mIoU %, the posed adapt frames) — same sequence: {provenance_line(same, False)} "
             f"Cross sequence: {provenance_line(cross, False)}", "",
             "| adapt frames | " + " | ".join(PSEUDO_NAMES) + " |", "|---|" + "---:|" * len(PSEUDO)]
    for label, table in (("same sequence", same), ("cross sequence", cross)):
        v = table.mean("pseudo_labels", PSEUDO).mean(axis=0)
        cells = [f"{v[0]:.2f}", f"{v[1]:.2f} ({100 * (v[1] / v[0] - 1):+.1f} % vs Y\\*)",
                 f"{v[2]:.2f} ({100 * (v[2] / v[1] - 1):+.1f} % vs Y^MC)",
                 f"{v[3]:.2f} ({100 * (v[3] / v[1] - 1):+.1f} % vs Y^MC)"]
        lines.append(f"| {label}, {_room_names(table)}, {_frames(table, 'scored')} frames each | "
                     + " | ".join(cells) + " |")
    lines.append("| the paper (ScanNet) | | " + " | ".join(PAPER_PSEUDO[k] for k in PSEUDO[1:]) + " |")
    lines.append("")
    wrong = np.array([[np.mean([r["instance_purity"][k]["wrong"] for r in runs]) for k in PSEUDO]
                      for runs in same.rooms.values()])
    lo, hi = wrong[:, 1].min(), wrong[:, 1].max()
    lines.append(f"Instance purity, same sequence: {wrong[:, 1].mean():.1f} % of the ground-truth instances "
                 f"(rooms {lo:.1f}–{hi:.1f} %) have a wrong majority label in Y^MC, {wrong[:, 2].mean():.1f} % in "
                 f"Y^IR grid, {wrong[:, 3].mean():.1f} % in Y^IR informed: refinement paints one class per "
                 f"mask and cannot fix those.")
    return "\n".join(lines)


def demo_block(demo: Table) -> str:
    """The committed run of scripts/demo.sh: what its pseudo-labels and adapted models scored."""
    if len(demo.rooms) != 1 or len(runs := next(iter(demo.rooms.values()))) != 1:
        raise SystemExit(f"readme_table: {DEMO} must hold the report of one demo run")
    report = runs[0]
    frames, pseudo, adapted = report["frames"], report["pseudo_labels"], report["adapted"]
    scores = ", ".join(f"{n} {adapted[k]:.2f}" for k, n in zip(ADAPTED, ADAPTED_NAMES, strict=True) if k in adapted)
    minutes = report["timing_s"]["total"] / 60
    return (f"The committed run ([docs/results/demo](docs/results/demo/report.md), {settings_line(demo)[:-1]}) "
            f"scored, in mIoU %, on its {frames['adapt']} adapt frames: "
            + ", ".join(f"{n} {pseudo[k]:.2f}" for k, n in zip(PSEUDO, PSEUDO_NAMES, strict=True))
            + f"; and on its {frames['test']} test frames: {scores}. The node graph lost {frames['lost']} of its "
            f"frames and took {minutes:.0f} min on this project's 2-core CPU.")


def blocks() -> dict[str, str]:
    same, cross = load_table(SAME), load_table(CROSS)
    return {
        "demo": demo_block(load_table(DEMO)),
        "pseudo": pseudo_block(same, cross),
        "rooms": adapted_block(same, "Adapted models, same sequence", PAPER_IR_GI_OVER_MC),
        "cross": adapted_block(cross, "Adapted models, cross sequence"),
    }


def render(text: str, generated: dict[str, str]) -> str:
    for name, body in generated.items():
        pattern = rf"(<!-- {re.escape(name)}:start -->\n).*?(<!-- {re.escape(name)}:end -->)"
        if not re.search(pattern, text, flags=re.S):
            raise SystemExit(f"readme_table: README.md has no <!-- {name}:start --> ... <!-- {name}:end --> block")
        text = re.sub(pattern, lambda m, body=body: m.group(1) + body + "\n" + m.group(2), text, count=1, flags=re.S)
    return text


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--readme", type=Path, default=ROOT / "README.md")
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 if a block differs")
    args = ap.parse_args(argv)
    if not args.readme.is_file():
        print(f"readme_table: {args.readme}: no such file", file=sys.stderr)
        return 2
    text = args.readme.read_text()
    new = render(text, blocks())
    if args.check:
        if new == text:
            return 0
        sys.stdout.writelines(difflib.unified_diff(text.splitlines(True), new.splitlines(True),
                                                   str(args.readme), "from docs/results reports"))
        return 1
    if new != text:
        from uda_ros.io.atomic import atomic_path

        with atomic_path(args.readme) as tmp:
            tmp.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
