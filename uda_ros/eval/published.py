"""The published results: which runs make which table, as the commands `uda-ros tables` runs.

Every table is made by `uda-ros` commands (and the node graph, scripts/run_graph.sh) at the shipped
defaults; the settings below are the experiments' own (which rooms, which training seeds, how long a
walk), never a method setting. A step that is up to date is kept: `uda-ros sim --keep-current` keeps a
bag, `uda-ros adapt --keep-current` a run whose provenance records this code, configuration and inputs
(eval/provenance.py), and a graph run is kept on the same rule (graph_current), so an interrupted
invocation continues where it stopped and a change of code reruns what it changes.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from uda_ros.constants import STRATEGIES
from uda_ros.sim.seeds import BUILDING_EVAL_SEEDS, TARGET_EVAL_SEEDS, TRAINING_SEEDS

#: The tables, in the order they are made.
TABLES = ("same", "cross", "pseudo_labels", "building")
#: Beside a graph run: the command that made it (a graph run is current only for the same command).
GRAPH_COMMAND = "tables_command.json"


@dataclass(frozen=True)
class RoomTables:
    """Same- and cross-sequence tables on the evaluation rooms (the paper's protocols), and the pseudo-label
    table (from the same-sequence runs of the first training seed: no training seed changes a pseudo-label)."""

    rooms: tuple[int, ...] = TARGET_EVAL_SEEDS
    train_seeds: tuple[int, ...] = TRAINING_SEEDS
    voxel_size: float = 0.05
    strategies: tuple[str, ...] = STRATEGIES
    #: same: one walk, adapt on the first 80 %, test on the rest; cross: adapt on walk 0, test on walk 1.
    same_frames: int = 300
    cross_frames: int = 150


@dataclass(frozen=True)
class BuildingTables:
    """Continual rounds over the evaluation buildings, by the node graph at config/uda_ros.yaml's defaults, against
    the same walk adapted offline once at the end. Only evaluation options are added to the graph's defaults:
    the test walk, a round every `rounds_every` keyframes, and the player paused while a round trains (so
    the figures do not depend on the machine's speed)."""

    buildings: tuple[int, ...] = BUILDING_EVAL_SEEDS
    rooms: int = 4
    frames: int = 400
    rounds_every: int = 80
    timeout_s: int = 36000


@dataclass(frozen=True)
class Paths:
    root: Path  # the checkout: scripts/run_graph.sh, bags/, runs/
    out: Path  # where the tables go

    @property
    def bags(self) -> Path:
        return self.root / "bags"

    @property
    def runs(self) -> Path:
        return self.root / "runs" / "published"


@dataclass(frozen=True)
class Step:
    """One command of the plan. kind: sim, adapt, graph or table; run: the run directory a graph step writes."""

    label: str
    argv: tuple[str, ...]
    kind: str
    run: Path | None = None


@dataclass(frozen=True)
class Plan:
    rooms: RoomTables = field(default_factory=RoomTables)
    buildings: BuildingTables = field(default_factory=BuildingTables)

    def steps(self, paths: Paths, tables: Sequence[str] = TABLES) -> list[Step]:
        steps: list[Step] = []
        if {"same", "pseudo_labels"} & set(tables):
            steps += self._room_steps("same", paths, pseudo="pseudo_labels" in tables, table="same" in tables)
        if "cross" in tables:
            steps += self._room_steps("cross", paths, pseudo=False, table=True)
        if "building" in tables:
            steps += self._building_steps(paths)
        return steps

    def _room_steps(self, protocol: str, paths: Paths, *, pseudo: bool, table: bool) -> list[Step]:
        r = self.rooms
        name = f"{protocol}_{round(r.voxel_size * 100)}cm"
        steps, runs = [], {sd: [] for sd in r.train_seeds}
        for room in r.rooms:
            if protocol == "same":
                bag = paths.bags / f"target_seed{room}"
                steps.append(Step(f"room {room}: bag", ("uda-ros", "sim", "--domain", "target", "--seed", str(room),
                                                        "--frames", str(r.same_frames), "--out", str(bag),
                                                        "--keep-current"), "sim"))
                adapt_in = (str(bag),)
            else:
                bags = paths.bags / "cross" / f"target_seed{room}"
                steps.append(Step(f"room {room}: walks", ("uda-ros", "sim", "--domain", "target", "--seed", str(room),
                                                          "--frames", str(r.cross_frames), "--sequences", "2",
                                                          "--out", str(bags), "--keep-current"), "sim"))
                adapt_in = (str(bags / "seq0"), "--test-bag", str(bags / "seq1"))
            for sd in r.train_seeds:
                run = paths.runs / name / f"train_seed{sd}" / f"target_seed{room}"
                runs[sd].append(run)
                steps.append(Step(f"{name}, room {room}, training seed {sd}",
                                  ("uda-ros", "adapt", *adapt_in, "--voxel-size", f"{r.voxel_size:g}",
                                   "--seed", str(sd), "--strategies", ",".join(r.strategies), "--out", str(run),
                                   "--keep-current"),
                                  "adapt", run))
        every = [str(run) for sd in r.train_seeds for run in runs[sd]]
        if table:
            steps.append(Step(f"table {name}", ("uda-ros", "table", *every, "--out", str(paths.out / name)), "table"))
        if pseudo:
            first = [str(run) for run in runs[r.train_seeds[0]]]
            steps.append(Step(f"table pseudo_labels_{name.split('_')[1]}",
                              ("uda-ros", "table", *first, "--sections", "pseudo_labels",
                               "--out", str(paths.out / f"pseudo_labels_{name.split('_')[1]}")), "table"))
        return steps

    def _building_steps(self, paths: Paths) -> list[Step]:
        b = self.buildings
        steps = []
        for seed in b.buildings:
            bags = paths.bags / f"building{seed}"
            runs = paths.runs / "building" / str(seed)
            walk, test = str(bags / "seq0"), str(bags / "seq1")
            steps.append(Step(f"building {seed}: walks", (
                "uda-ros", "sim", "--domain", "target", "--seed", str(seed), "--rooms", str(b.rooms), "--frames",
                str(b.frames), "--sequences", "2", "--out", str(bags), "--keep-current"), "sim"))
            # The graph run at the shipped defaults is the continual one (continual previous, deploy final):
            # scripts/building_table.py names it "previous".
            steps.append(Step(f"building {seed}: node graph, a round every {b.rounds_every} keyframes", (
                str(paths.root / "scripts" / "run_graph.sh"), walk, "--test-bag", test,
                "--rounds-every", str(b.rounds_every), "--out", str(runs / "previous"), "--quiet",
                "--timeout", str(b.timeout_s), "-p", "bag_player_node:pause_for_rounds:=true",
                "-p", "bag_player_node:test_rate:=0.0"), "graph", runs / "previous"))
            steps.append(Step(f"building {seed}: offline, once at the end", (
                "uda-ros", "adapt", walk, "--test-bag", test, "--out", str(runs / "offline"), "--keep-current"),
                "adapt", runs / "offline"))
            steps.append(Step(f"building {seed}: table", (
                "python", str(paths.root / "scripts" / "building_table.py"), str(runs),
                "--out", str(paths.out / "building" / str(seed))), "table"))
        steps.append(Step("buildings: summary", (
            "python", str(paths.root / "scripts" / "building_table.py"),
            *(str(paths.runs / "building" / str(seed)) for seed in b.buildings),
            "--out", str(paths.out / "building")), "table"))
        return steps


def graph_current(step: Step) -> bool:
    """A graph run is kept when its report's provenance records this code and the fingerprints of the inputs
    (bags, model) as they are now, and it was made by this same command (GRAPH_COMMAND beside it)."""
    from uda_ros.eval.provenance import code_fingerprint, input_fingerprint

    try:
        report = json.loads((step.run / "report.json").read_text())
        command = json.loads((step.run / GRAPH_COMMAND).read_text())
    except (OSError, ValueError):
        return False
    prov = report.get("provenance") if isinstance(report, dict) else None
    if not isinstance(prov, dict) or command != list(step.argv) or prov.get("code") != code_fingerprint():
        return False
    inputs = prov.get("inputs")
    return (isinstance(inputs, dict) and "bag" in inputs
            and all(isinstance(v, dict) and v.get("sha256") == input_fingerprint(v.get("path", ""))
                    for v in inputs.values()))
