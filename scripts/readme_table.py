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
#: Each strategy's name in the adapted-model blocks, and its pseudo-label set's in the pseudo-label block, in
#: column order; a block shows those every report of its table has.
ADAPTED = {"pt": "PT", "mc": "MC", "ir_g": "IR_G", "ir_i": "IR_I", "ir_gi": "IR_GI", "ir_3d": "IR_3D", "ir_g3d": "IR_G3D"}
PSEUDO = {"pt": "Y\\*", "mc": "Y^MC", "ir_g": "Y^IR grid", "ir_i": "Y^IR informed", "ir_3d": "Y^IR3D"}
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

    def runs(self, section: str, keys: tuple[str, ...]) -> np.ndarray:
        """runs x keys: every run's figure (room by room, seeds in order), the units of the adapted averages."""
        return np.array([[r[section][k] for k in keys] for runs in self.rooms.values() for r in runs])

    def keys(self, section: str, names: dict[str, str]) -> tuple[str, ...]:
        """The keys of `names` that every report of the table has in `section`, in the order of `names`."""
        return tuple(k for k in names if all(k in r.get(section, {}) for runs in self.rooms.values() for r in runs))

    @property
    def n_runs(self) -> int:
        return sum(len(runs) for runs in self.rooms.values())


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


def _commit(prov: dict) -> str:
    """A report's commit as a block's heading names it."""
    return prov["commit"][:7] + ("+dirty" if prov.get("dirty") else "")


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
        commits.add(_commit(prov))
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


def _units(table: Table) -> str:
    """What the adapted averages are taken over: the rooms, or every run of rooms and training seeds."""
    n = len(table.rooms)
    if table.n_runs == n:
        return f"{n} rooms"
    return f"{table.n_runs} runs ({n} rooms, training seeds {', '.join(map(str, table.seeds))})"


def adapted_block(table: Table, title: str, paper: str = "") -> str:
    keys = table.keys("adapted", ADAPTED)
    names = [ADAPTED[k] for k in keys]
    col = {k: i for i, k in enumerate(keys)}
    rooms, runs = table.mean("adapted", keys), table.runs("adapted", keys)
    n, units = runs.shape[0], _units(table)
    best = leader(runs)
    lines = [f"**{title}** (mIoU %, {_frames(table, 'test')} test frames a room) — {provenance_line(table)}", "",
             "| room | " + " | ".join(names) + " |", "|---|" + "---:|" * len(keys)]
    for name, v in zip(table.rooms, rooms, strict=True):
        lines.append(f"| room {_room_id(name)} | " + " | ".join(f"{x:.1f}" for x in v) + " |")
    cells = []
    for i in range(len(keys)):
        m, se = _mean_se(runs[:, i])
        cells.append(f"**{m:.2f}** ± {se:.2f}" if i == best else f"{m:.2f} ± {se:.2f}")
    per_room = f", each room the mean of its {len(table.seeds)} seeds" if len(table.seeds) > 1 else ""
    lines.append(f"| **mean ± s.e. over {units}{per_room}** | " + " | ".join(cells) + " |")
    lines.append("")
    mc = runs[:, col["mc"]]
    against = []
    for k in reversed(keys):
        if k.startswith("ir"):
            m, se = _mean_se(runs[:, col[k]] - mc)
            above = int((runs[:, col[k]] > mc).sum())
            against.append(f"{ADAPTED[k]} {m:+.2f} ± {se:.2f} (above MC in {above} of {n})")
    m, se = _mean_se(mc - runs[:, col["pt"]])
    mean = runs.mean(axis=0)
    quoted = f"; the paper's IR_GI over MC: {paper}" if paper else ""
    unit = "room by room" if n == len(table.rooms) else "run by run (same room and training seed)"
    lines.append(f"Against MC, {unit}, in mIoU points (mean ± standard error): {'; '.join(against)}. "
                 f"MC against PT: {m:+.2f} ± {se:.2f}. Relative to the means: IR_GI "
                 f"{100 * (mean[col['ir_gi']] / mean[col['mc']] - 1):+.1f} % over MC{quoted}. Bold: best only where "
                 f"its margin over the runner-up exceeds that margin's standard error"
                 f"{'' if best is not None else ' (none here)'}.")
    return "\n".join(lines)


def weighted_block(plain: Table, weighted: Table, title: str) -> str:
    """The strategies fine-tuned again with `--pseudo-weight` (weighted), against the same strategies of the
    unweighted runs (plain) of the same rooms and training seeds: both means and their paired difference."""
    keys = weighted.keys("adapted", ADAPTED)
    pairs = [(room, r["config"]["seed"]) for room, runs in weighted.rooms.items() for r in runs]
    plain_runs = {(room, r["config"]["seed"]): r for room, runs in plain.rooms.items() for r in runs}
    if missing := [f"{room}, training seed {sd}" for room, sd in pairs if (room, sd) not in plain_runs]:
        raise SystemExit(f"readme_table: no unweighted run of {missing[0]} to compare the weighted run with")
    w = weighted.runs("adapted", keys)
    u = np.array([[plain_runs[pair]["adapted"][k] for k in keys] for pair in pairs])
    mode = weighted.config.get("pseudo_weight")
    lines = [f"**{title}** (`--pseudo-weight {mode}`; mIoU %, {_frames(weighted, 'test')} test frames a room) — "
             f"{provenance_line(weighted)}", "",
             "| | " + " | ".join(ADAPTED[k] for k in keys) + " |", "|---|" + "---:|" * len(keys)]
    rows = (("unweighted", u), (f"weighted ({mode})", w), ("weighted − unweighted, paired", w - u))
    for label, values in rows:
        cells = [f"{m:+.2f} ± {se:.2f}" if label.endswith("paired") else f"{m:.2f} ± {se:.2f}"
                 for m, se in (_mean_se(values[:, i]) for i in range(len(keys)))]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    better = ", ".join(f"{ADAPTED[k]} {int((w[:, i] > u[:, i]).sum())}" for i, k in enumerate(keys))
    lines += ["", f"Mean ± standard error over {_units(weighted)}. Runs where weighting scored higher, of "
              f"{w.shape[0]}: {better}."]
    return "\n".join(lines)


def pseudo_block(same: Table, cross: Table) -> str:
    keys = tuple(k for k in same.keys("pseudo_labels", PSEUDO) if k in cross.keys("pseudo_labels", PSEUDO))
    lines = [f"**Pseudo-labels** (mIoU %, the posed adapt frames) — same sequence: {provenance_line(same, False)} "
             f"Cross sequence: {provenance_line(cross, False)}", "",
             "| adapt frames | " + " | ".join(PSEUDO[k] for k in keys) + " |", "|---|" + "---:|" * len(keys)]
    for label, table in (("same sequence", same), ("cross sequence", cross)):
        v = dict(zip(keys, table.mean("pseudo_labels", keys).mean(axis=0), strict=True))
        cells = [f"{v['pt']:.2f}", f"{v['mc']:.2f} ({100 * (v['mc'] / v['pt'] - 1):+.1f} % vs Y\\*)"]
        cells += [f"{v[k]:.2f} ({100 * (v[k] / v['mc'] - 1):+.1f} % vs Y^MC)" for k in keys[2:]]
        lines.append(f"| {label}, {_room_names(table)}, {_frames(table, 'scored')} frames each | "
                     + " | ".join(cells) + " |")
    lines.append("| the paper (ScanNet) | | " + " | ".join(PAPER_PSEUDO.get(k, "") for k in keys[1:]) + " |")
    lines.append("")
    sets = [k for k in keys if all(k in runs[0]["instance_purity"] for runs in same.rooms.values())]
    wrong = {k: np.array([np.mean([r["instance_purity"][k]["wrong"] for r in runs]) for runs in same.rooms.values()])
             for k in sets}
    refined = ", ".join(f"{wrong[k].mean():.1f} % in {PSEUDO[k]}" for k in sets[2:])
    lines.append(f"Instance purity, same sequence: {wrong['mc'].mean():.1f} % of the ground-truth instances "
                 f"(rooms {wrong['mc'].min():.1f}–{wrong['mc'].max():.1f} %) have a wrong majority label in Y^MC, "
                 f"{refined}: refinement paints one class per mask and cannot fix those.")
    return "\n".join(lines)


#: The building table's runs (scripts/building_table.py names them so): the node graph at the shipped defaults,
#: and the same walk adapted offline once at the end.
BUILDING_RUNS = {"previous": "continual: the node graph at the shipped defaults", "offline": "offline, once at the end"}


def load_buildings(root: Path) -> dict[str, dict[str, dict]]:
    """building -> run -> report, from root/<building>/<run>/report.json; every building must hold every run of
    BUILDING_RUNS, and a run of one configuration in every building."""
    buildings = {d.name: {run: json.loads((d / run / "report.json").read_text()) for run in BUILDING_RUNS
                          if (d / run / "report.json").is_file()}
                 for d in sorted(p for p in root.iterdir() if p.is_dir())}
    if not buildings or (short := [b for b, runs in buildings.items() if set(runs) != set(BUILDING_RUNS)]):
        raise SystemExit(f"readme_table: {root}: every building needs the reports of {', '.join(BUILDING_RUNS)}"
                         + (f" ({', '.join(short)} lacks some)" if buildings else ""))
    for run in BUILDING_RUNS:
        configs = {json.dumps(_method_config(r[run], r[run].get("provenance", {})), sort_keys=True, default=str)
                   for r in buildings.values()}
        if len(configs) > 1:
            raise SystemExit(f"readme_table: {root}: the {run} runs of the buildings differ in configuration")
    return buildings


def building_block(buildings: dict[str, dict[str, dict]], rounds_every: int) -> str:
    """Each run's mIoU on the second walk after the last round and, for the node graph, on the source-domain
    frames: mean ± standard error over the buildings."""
    continual = {b: runs["previous"] for b, runs in buildings.items()}
    commits = tuple(sorted({_commit(r["provenance"]) for runs in buildings.values() for r in runs.values()}))
    first = next(iter(continual.values()))
    table = Table({}, commits, _method_config(first, first["provenance"]), (first["config"]["seed"],))
    keys = tuple(k for k in ADAPTED if all(k in r["adapted"] for runs in buildings.values() for r in runs.values()))
    source = np.array([[r["rounds"][-1]["miou"]["source"][k] for k in keys] for r in continual.values()])
    n = len(buildings)
    lines = [f"**Continual adaptation over {n} buildings ({', '.join(buildings)})** (mIoU %, the second walk after "
             f"the last round; the node graph with a round every {rounds_every} keyframes at `config/uda_ros.yaml`'s "
             f"defaults, deploying {first['config']['strategy'].upper()} after its final round) — "
             f"{settings_line(table)}", "",
             "| run | " + " | ".join(ADAPTED[k] for k in keys) + " |", "|---|" + "---:|" * len(keys)]
    units = {}
    for run, label in BUILDING_RUNS.items():
        units[run] = np.array([[runs[run]["adapted"][k] for k in keys] for runs in buildings.values()])
        mean, se = mean_se(units[run])
        lines.append(f"| {label} | " + " | ".join(f"{m:.2f} ± {e:.2f}" for m, e in zip(mean, se, strict=True)) + " |")
    mean, se = mean_se(source)
    lines.append("| continual, on source-domain frames | "
                 + " | ".join(f"{m:.2f} ± {e:.2f}" for m, e in zip(mean, se, strict=True)) + " |")
    col = {k: i for i, k in enumerate(keys)}
    deployed = first["config"]["strategy"]
    vs_offline = _mean_se(units["previous"][:, col[deployed]] - units["offline"][:, col[deployed]])
    forgetting = [f"{ADAPTED[k]} {m:+.2f} ± {e:.2f}" for k in keys if k != "pt"
                  for m, e in [_mean_se(source[:, col[k]] - source[:, col["pt"]])]]
    lines += ["", f"Mean ± standard error over the buildings. Continual {ADAPTED[deployed]} against offline, building "
              f"by building: {vs_offline[0]:+.2f} ± {vs_offline[1]:.2f}. Source-domain mIoU after the last round "
              f"against PT (forgetting): {', '.join(forgetting)}."]
    return "\n".join(lines)


def demo_block(demo: Table) -> str:
    """The committed run of scripts/demo.sh: what its pseudo-labels and adapted models scored."""
    if len(demo.rooms) != 1 or len(runs := next(iter(demo.rooms.values()))) != 1:
        raise SystemExit(f"readme_table: {DEMO} must hold the report of one demo run")
    report = runs[0]
    frames, pseudo, adapted = report["frames"], report["pseudo_labels"], report["adapted"]
    scores = ", ".join(f"{n} {adapted[k]:.2f}" for k, n in ADAPTED.items() if k in adapted)
    minutes = report["timing_s"]["total"] / 60
    return (f"The committed run ([docs/results/demo](docs/results/demo/report.md), {settings_line(demo)[:-1]}) "
            f"scored, in mIoU %, on its {frames['adapt']} adapt frames: "
            + ", ".join(f"{n} {pseudo[k]:.2f}" for k, n in PSEUDO.items() if k in pseudo)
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
