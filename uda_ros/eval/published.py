"""The published results: which runs make which table, as the commands `uda-ros tables` runs.

Every table is made by `uda-ros` commands (and the node graph, scripts/run_graph.sh) at the shipped
defaults; the settings below are the experiments' own (which rooms, which training seeds, how long a
walk), never a method setting but the two the room tables compare (IR_3D, opt-in, and confidence
weighting, off by default). A step that is up to date is kept: `uda-ros sim --keep-current` keeps a
bag, `uda-ros adapt --keep-current` a run whose provenance records this code, configuration and inputs
(eval/provenance.py), and a graph run is kept on the same rule (graph_current), so an interrupted
invocation continues where it stopped and a change of code reruns what it changes. This module and
cli/tables.py are not in the code fingerprint (provenance.PLAN_FILES): a new plan keeps the runs it names.

A simulated bag made again by this same code from the same command is the same input even when its bytes
differ: the simulator renders in floating point, and on another machine the last bits of its images change
(room 300's bag, made again on a fresh machine, moved two per-class IoUs of its PT pass, one of Y* and one of
PT, by 0.01 and no mIoU). So a run whose report records this code and this command is kept although its
simulated bags' bytes changed (inputs_state), as long as its frames agree with the bags' lengths now (a plan
that changes a walk's length reruns its runs).

The room tables show the paper's five strategies and IR_3D side by side (one `uda-ros adapt` a room and
training seed), and MC, IR_GI and IR_3D again with confidence weighting (`--pseudo-weight confidence`),
every training seed, in runs and tables of their own (`same_5cm_confidence`, `cross_5cm_confidence`), so
that no table mixes the two configurations. The room runs cost 2.00 times the paper's five strategies
alone (RoomTables.relative_cost, in fine-tunings, the 3D instance layer's lifting aside; `--dry-run`
prints it); weighting IR_G and IR_I too would make it 2.45.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

from uda_ros.constants import STRATEGIES
from uda_ros.sim.seeds import BUILDING_EVAL_SEEDS, TARGET_EVAL_SEEDS, TRAINING_SEEDS

#: The tables, in the order they are made.
TABLES = ("same", "cross", "pseudo_labels", "building")
#: Beside a graph run: the command that made it (a graph run is current only for the same command).
GRAPH_COMMAND = "tables_command.json"
#: What a room run costs besides its fine-tunings (map, pseudo-labels, evaluation), in fine-tunings: about
#: 10 % of the training time of a run of four fine-tunings (timing_s of the reports under docs/results/tables).
RUN_OVERHEAD = 0.4


@dataclass(frozen=True)
class RoomTables:
    """Same- and cross-sequence tables on the evaluation rooms (the paper's protocols), and the pseudo-label
    table (from the same-sequence runs of the first training seed: no training seed changes a pseudo-label).
    Each protocol has a second table, `weighting` (`uda-ros adapt --pseudo-weight`), of runs of its own."""

    rooms: tuple[int, ...] = TARGET_EVAL_SEEDS
    train_seeds: tuple[int, ...] = TRAINING_SEEDS
    voxel_size: float = 0.05
    #: The paper's five and IR_3D (opt-in in `uda-ros adapt`), side by side; IR_G3D is left out (no gain over
    #: IR_GI on development rooms 110, 111: docs/results/ablations/ir_3d_recipe_dev_rooms.md).
    strategies: tuple[str, ...] = (*STRATEGIES, "ir_3d")
    #: same: one walk, adapt on the first 80 %, test on the rest; cross: adapt on walk 0, test on walk 1.
    same_frames: int = 300
    cross_frames: int = 150
    #: The weighted variant: its `--pseudo-weight`, the strategies it fine-tunes again (MC against the two
    #: best refined recipes; PT does not train) and the training seeds it runs with.
    weighting: str = "confidence"
    weighted_strategies: tuple[str, ...] = ("mc", "ir_gi", "ir_3d")
    weighted_seeds: tuple[int, ...] = TRAINING_SEEDS

    def cost(self) -> float:
        """The room runs of one protocol in fine-tunings: per run one a strategy but PT (IR_GI's half epochs
        over both label sets count as one) and RUN_OVERHEAD."""
        def runs(strategies: tuple[str, ...], seeds: tuple[int, ...]) -> float:
            return len(seeds) * (sum(s != "pt" for s in strategies) + RUN_OVERHEAD)
        return len(self.rooms) * (runs(self.strategies, self.train_seeds)
                                  + runs(self.weighted_strategies, self.weighted_seeds))

    def relative_cost(self) -> float:
        """cost against the paper's five strategies alone, unweighted (the room tables before IR_3D and
        weighting)."""
        return self.cost() / replace(self, strategies=STRATEGIES, weighted_seeds=()).cost()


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
        """Every run of the first training seed (rooms of both protocols, then the buildings) before the other
        seeds, and the weighted runs last: an evaluation cut short, or stopped by a failing step, already
        holds every table's rooms and buildings at one seed. Each table follows the last run it reads."""
        r, wanted = self.rooms, set(tables)
        first, later = r.train_seeds[0], r.train_seeds[1:]
        rooms = {protocol: self._room_steps(protocol, paths) for protocol in ("same", "cross")
                 if protocol in wanted or (protocol == "same" and "pseudo_labels" in wanted)}
        steps: list[Step] = []
        for protocol, (bags, runs, _) in rooms.items():
            steps += [step for room, bag in enumerate(bags) for step in (bag, runs[self._name(protocol), first][room])]
        if "pseudo_labels" in wanted:
            steps.append(rooms["same"][2]["pseudo_labels"])
        if "building" in wanted:
            steps += self._building_steps(paths)
        for weighted in (False, True):
            for protocol, (_, runs, tables_of) in rooms.items():
                if protocol not in wanted:
                    continue
                name = self._name(protocol, weighted)
                seeds = r.weighted_seeds if weighted else later
                steps += [step for sd in seeds for step in runs[name, sd]]
                steps.append(tables_of[name])
        return steps

    def _name(self, protocol: str, weighted: bool = False) -> str:
        return f"{protocol}_{round(self.rooms.voxel_size * 100)}cm" + (f"_{self.rooms.weighting}" * weighted)

    def summary(self, tables: Sequence[str] = TABLES) -> list[str]:
        """What the room tables hold and what their runs cost, for `--dry-run` (empty without a room table)."""
        r = self.rooms
        if not {"same", "cross", "pseudo_labels"} & set(tables):
            return []
        seeds = ", ".join(map(str, r.train_seeds))
        lines = [f"rooms {','.join(map(str, r.rooms))}: {','.join(r.strategies)} with training seeds {seeds}"]
        if r.weighted_seeds and {"same", "cross"} & set(tables):
            lines += [f"--pseudo-weight {r.weighting}: {','.join(r.weighted_strategies)} with training seed"
                      f"{'s' * (len(r.weighted_seeds) != 1)} {', '.join(map(str, r.weighted_seeds))}, tables of "
                      f"their own (<protocol>_{round(r.voxel_size * 100)}cm_{r.weighting})",
                      f"cost: {r.cost():g} fine-tunings a protocol, {r.relative_cost():.2f} x the paper's five "
                      "strategies alone"]
        return lines

    def _room_steps(self, protocol: str, paths: Paths
                    ) -> tuple[list[Step], dict[tuple[str, int], list[Step]], dict[str, Step]]:
        """A protocol's bag steps (one a room), its runs by (table, training seed), one a room, and its tables
        by name: the unweighted, the weighted (`weighting`, runs of their own) and, of the same-sequence
        protocol, the pseudo-labels."""
        r = self.rooms
        name = self._name(protocol)
        # (table, training seeds, strategies, extra adapt options)
        variants = [(name, r.train_seeds, r.strategies, ())]
        if r.weighted_seeds:
            variants.append((self._name(protocol, True), r.weighted_seeds, r.weighted_strategies,
                             ("--pseudo-weight", r.weighting)))
        bags: list[Step] = []
        runs: dict[tuple[str, int], list[Step]] = {(v[0], sd): [] for v in variants for sd in v[1]}
        for room in r.rooms:
            if protocol == "same":
                bag = paths.bags / f"target_seed{room}"
                bags.append(Step(f"room {room}: bag", ("uda-ros", "sim", "--domain", "target", "--seed", str(room),
                                                       "--frames", str(r.same_frames), "--out", str(bag),
                                                       "--keep-current"), "sim"))
                adapt_in = (str(bag),)
            else:
                walks = paths.bags / "cross" / f"target_seed{room}"
                bags.append(Step(f"room {room}: walks", ("uda-ros", "sim", "--domain", "target", "--seed", str(room),
                                                         "--frames", str(r.cross_frames), "--sequences", "2",
                                                         "--out", str(walks), "--keep-current"), "sim"))
                adapt_in = (str(walks / "seq0"), "--test-bag", str(walks / "seq1"))
            for variant, seeds, strategies, extra in variants:
                for sd in seeds:
                    run = paths.runs / variant / f"train_seed{sd}" / f"target_seed{room}"
                    runs[variant, sd].append(Step(f"{variant}, room {room}, training seed {sd}",
                                                  ("uda-ros", "adapt", *adapt_in, "--voxel-size", f"{r.voxel_size:g}",
                                                   "--seed", str(sd), "--strategies", ",".join(strategies), *extra,
                                                   "--out", str(run), "--keep-current"),
                                                  "adapt", run))
        tables = {}
        for variant, seeds, _, extra in variants:
            every = [str(step.run) for sd in seeds for step in runs[variant, sd]]
            # A weighted run's pseudo-labels are the unweighted run's: its table shows the adapted models.
            sections = ("--sections", "adapted") if extra else ()
            tables[variant] = Step(f"table {variant}", ("uda-ros", "table", *every, *sections,
                                                        "--out", str(paths.out / variant)), "table")
        if protocol == "same":
            first = [str(step.run) for step in runs[name, r.train_seeds[0]]]
            pseudo = f"pseudo_labels_{name.split('_')[1]}"
            tables["pseudo_labels"] = Step(f"table {pseudo}", ("uda-ros", "table", *first, "--sections",
                                                               "pseudo_labels", "--out", str(paths.out / pseudo)),
                                           "table")
        return bags, runs, tables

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


#: The inputs of a run's provenance that are bags (both `uda-ros adapt` and the node graph's trainer name them so).
BAG_INPUTS = ("bag", "test_bag")
#: inputs_state: every input's bytes are those recorded; only simulated bags differ, made again (module doc).
SAME, MADE_AGAIN = "same", "made again"


def _report(path: Path) -> dict | None:
    try:
        report = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return report if isinstance(report, dict) else None


def inputs_state(report: dict) -> str | None:
    """SAME when the inputs a report's provenance records (bags, model) have those bytes now; MADE_AGAIN when
    only simulated bags (sim.json beside their metadata) differ and the report's frames agree with their
    lengths now: with a test walk, it tested every frame of it and integrated no more than the walk holds
    (the node graph may skip frames while it maps); without one, integrated and tested frames add up to the
    walk. None otherwise (a bag that is not the simulator's never counts as made again)."""
    from uda_ros.eval.provenance import input_fingerprint
    from uda_ros.io.outputs import SIM_PROVENANCE

    prov = report.get("provenance")
    inputs = prov.get("inputs") if isinstance(prov, dict) else None
    if not isinstance(inputs, dict) or "bag" not in inputs or not all(isinstance(v, dict) for v in inputs.values()):
        return None
    changed = {k for k, v in inputs.items() if v.get("sha256") != input_fingerprint(v.get("path", ""))}
    if not changed:
        return SAME
    if not changed <= set(BAG_INPUTS):
        return None
    sims = {k: _report(Path(inputs[k].get("path", "")) / SIM_PROVENANCE) for k in BAG_INPUTS if k in inputs}
    frames = report.get("frames")
    try:
        held = {k: int(sim["config"]["frames"]) for k, sim in sims.items()}
        integrated, tested = int(frames["integrated"]), int(frames["test"])
    except (KeyError, TypeError, ValueError):
        return None
    if "test_bag" in held:
        agree = tested == held["test_bag"] and integrated <= held["bag"]
    else:
        agree = integrated + tested == held["bag"]
    return MADE_AGAIN if agree else None


def _same_code(report: dict) -> bool:
    from uda_ros.eval.provenance import code_fingerprint

    prov = report.get("provenance")
    return isinstance(prov, dict) and prov.get("code") == code_fingerprint()


def graph_current(step: Step) -> bool:
    """A graph run is kept when its report's provenance records this code and its inputs (bags, model) as they
    are now or made again (inputs_state), and it was made by this same command (GRAPH_COMMAND beside it)."""
    try:
        command = json.loads((step.run / GRAPH_COMMAND).read_text())
    except (OSError, ValueError):
        return False
    report = _report(step.run / "report.json")
    return (report is not None and command == list(step.argv) and _same_code(report)
            and inputs_state(report) is not None)


def kept_on_bags_made_again(step: Step) -> bool:
    """An adapt run is kept by the plan when its report records this code and this same `uda-ros adapt`
    command, and its simulated bags were made again (inputs_state MADE_AGAIN). Runs whose inputs are unchanged
    are left to `uda-ros adapt --keep-current`, which also compares the resolved configuration."""
    report = _report(step.run / "report.json") if step.kind == "adapt" and step.run is not None else None
    if report is None or not _same_code(report):
        return False
    argv = report["provenance"].get("argv")
    return (isinstance(argv, list) and argv[1:] == list(step.argv[1:])
            and inputs_state(report) == MADE_AGAIN)
