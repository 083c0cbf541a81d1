"""README.md's result blocks are what scripts/readme_table.py writes from the reports under docs/results/."""

from __future__ import annotations

import importlib.util
import json
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


@pytest.fixture(scope="module")
def readme_table():
    spec = importlib.util.spec_from_file_location("readme_table", ROOT / "scripts" / "readme_table.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["readme_table"] = module  # dataclasses look their module up while the script runs
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def generated(readme_table) -> dict[str, str]:
    return readme_table.blocks()


def test_every_result_block_of_the_readme_is_the_one_the_reports_give(readme_table, generated):
    text = README.read_text()
    assert readme_table.render(text, generated) == text, "run: .venv/bin/python scripts/readme_table.py"


def test_a_hand_edited_figure_fails_the_check(readme_table, generated, tmp_path):
    text = README.read_text()
    body = generated["rooms"]
    figure = re.search(r"\| room 102 \| (\d+\.\d) ", body).group(1)
    edited = text.replace(f"| room 102 | {figure} ", f"| room 102 | {float(figure) + 0.1:.1f} ", 1)
    assert edited != text
    copy = tmp_path / "README.md"
    copy.write_text(edited)
    assert readme_table.main(["--readme", str(copy), "--check"]) == 1
    assert readme_table.main(["--readme", str(copy)]) == 0
    assert copy.read_text() == text


def test_each_block_names_its_commit_and_the_vote_weight_of_its_maps(generated):
    for name, body in generated.items():
        assert re.search(r"made at commit [0-9a-f]{7}", body), name
        assert "MapConfig.vote_weight" in body, name


def test_reports_of_different_configurations_are_refused(readme_table, tmp_path):
    for room, epochs in (("target_seed1", 10), ("target_seed2", 2)):
        run = tmp_path / room
        run.mkdir()
        (run / "report.json").write_text(
            '{"config": {"seed": 0, "epochs": %d}, "provenance": {"commit": "0123456789"}, "adapted": {"pt": 40.0}}'
            % epochs)
    with pytest.raises(SystemExit, match="different configurations.*epochs"):
        readme_table.load_table(tmp_path)
    # the loader is eval/table.py's: a file that is no report is refused, naming it
    (tmp_path / "target_seed2" / "report.json").write_text('{"config": {"seed": 0}}')
    with pytest.raises(SystemExit, match="target_seed2/report.json: holds neither pseudo_labels nor adapted"):
        readme_table.load_table(tmp_path)


def _report(seed: int, adapted: dict[str, float], **config) -> str:
    config = {"seed": seed, "segmenter": "geometric", "voxel_size": 0.05, "mc_fill": "nearest", "epochs": 10,
              "lr": 1e-5, "batch_size": 4, "freeze_batchnorm": True, **config}
    provenance = {"commit": "89abcdef0123", "dirty": False, "config": {"map": {"vote_weight": "rays"}}}
    return json.dumps({"config": config, "provenance": provenance, "adapted": adapted,
                       "frames": {"adapt": 240, "test": 60, "scored": 240}})


#: The published room tables' strategies: the paper's five and IR_3D.
PUBLISHED = ("pt", "mc", "ir_g", "ir_i", "ir_gi", "ir_3d")


def _seeded_rooms(root, strategies=PUBLISHED, shift=0.0, **config):
    """Rooms 300 and 301 at training seeds 0-2: room base (40, 50) + the strategy's index + the seed + shift."""
    for room, base in (("target_seed300", 40.0), ("target_seed301", 50.0)):
        for seed in (0, 1, 2):
            run = root / f"train_seed{seed}" / room
            run.mkdir(parents=True)
            figures = {s: base + PUBLISHED.index(s) + seed + shift for s in strategies}
            (run / "report.json").write_text(_report(seed, figures, **config))


def test_runs_of_several_training_seeds_make_one_row_a_room_and_the_averages_are_over_every_run(
        readme_table, tmp_path):
    _seeded_rooms(tmp_path)
    table = readme_table.load_table(tmp_path)
    assert table.seeds == (0, 1, 2) and list(table.rooms) == ["target_seed300", "target_seed301"]
    body = readme_table.adapted_block(table, "t")
    assert "| room | PT | MC | IR_G | IR_I | IR_GI | IR_3D |" in body
    assert "| room 300 | 41.0 | 42.0 | 43.0 | 44.0 | 45.0 | 46.0 |" in body
    assert "training seeds 0, 1, 2" in body
    # PT over the six runs 40, 41, 42, 50, 51, 52: 46 ± sqrt(30.8 / 6); IR_3D leads IR_GI by 1 in every run
    assert ("| **mean ± s.e. over 6 runs (2 rooms, training seeds 0, 1, 2), each room the mean of its 3 seeds** "
            "| 46.00 ± 2.27 |") in body and "| **51.00** ± 2.27 |" in body
    assert "run by run (same room and training seed)" in body
    assert "IR_3D +4.00 ± 0.00 (above MC in 6 of 6); IR_GI +3.00 ± 0.00 (above MC in 6 of 6)" in body
    assert "made at commit 89abcde" in body and "(`MapConfig.vote_weight`, today's default)" in body


def test_the_weighted_block_pairs_each_weighted_run_with_the_unweighted_run_of_its_room_and_seed(
        readme_table, tmp_path):
    _seeded_rooms(tmp_path / "plain")
    _seeded_rooms(tmp_path / "weighted", ("mc", "ir_gi", "ir_3d"), shift=0.5, pseudo_weight="confidence")
    plain, weighted = readme_table.load_table(tmp_path / "plain"), readme_table.load_table(tmp_path / "weighted")
    body = readme_table.weighted_block(plain, weighted, "w")
    assert "`--pseudo-weight confidence`" in body and "| | MC | IR_GI | IR_3D |" in body
    assert "| unweighted | 47.00 ± 2.27 | 50.00 ± 2.27 | 51.00 ± 2.27 |" in body
    assert "| weighted (confidence) | 47.50 ± 2.27 |" in body
    assert "| weighted − unweighted, paired | +0.50 ± 0.00 | +0.50 ± 0.00 | +0.50 ± 0.00 |" in body
    assert "of 6: MC 6, IR_GI 6, IR_3D 6." in body
    for run in (tmp_path / "plain" / "train_seed2").iterdir():
        (run / "report.json").unlink()
    with pytest.raises(SystemExit, match="no unweighted run of target_seed300, training seed 2"):
        readme_table.weighted_block(readme_table.load_table(tmp_path / "plain"), weighted, "w")


def test_the_pseudo_label_block_shows_y_ir3d_where_every_report_has_it(readme_table, tmp_path):
    for protocol in ("same", "cross"):
        for room, base in (("target_seed300", 40.0), ("target_seed301", 50.0)):
            run = tmp_path / protocol / room
            run.mkdir(parents=True)
            report = json.loads(_report(0, {"pt": base}))
            report["pseudo_labels"] = {"pt": base, "mc": base + 1, "ir_g": base + 2, "ir_i": base + 3,
                                       "ir_3d": base + 4}
            report["instance_purity"] = {k: {"purity": 80.0, "wrong": w} for k, w in
                                         (("pt", 50.0), ("mc", 40.0), ("ir_g", 38.0), ("ir_i", 37.0), ("ir_3d", 30.0))}
            (run / "report.json").write_text(json.dumps(report))
    same, cross = readme_table.load_table(tmp_path / "same"), readme_table.load_table(tmp_path / "cross")
    body = readme_table.pseudo_block(same, cross)
    assert "| adapt frames | Y\\* | Y^MC | Y^IR grid | Y^IR informed | Y^IR3D |" in body
    # means over the rooms: Y^MC 46, Y^IR3D 49 (+6.5 % vs Y^MC)
    assert "| 49.00 (+6.5 % vs Y^MC) |" in body
    assert "| the paper (ScanNet) | | +3.9 % | +3.8 % | +4.1 % |  |" in body
    assert "37.0 % in Y^IR informed, 30.0 % in Y^IR3D: refinement" in body


def test_the_building_block_averages_each_run_over_the_buildings_with_the_forgetting_of_the_source_domain(
        readme_table, tmp_path):
    for building, base in (("400", 40.0), ("401", 44.0)):
        for run in ("previous", "offline"):
            report = json.loads(_report(0, {"pt": base, "mc": base + 1, "ir_gi": base + 2 + (run == "previous")},
                                        strategy="ir_gi"))
            if run == "previous":
                report["rounds"] = [{"miou": {"source": {"pt": 60.0, "mc": 58.0, "ir_gi": 57.0 + int(building) - 400}}}]
            (tmp_path / building / run).mkdir(parents=True)
            (tmp_path / building / run / "report.json").write_text(json.dumps(report))
    body = readme_table.building_block(readme_table.load_buildings(tmp_path), 80)
    assert "over 2 buildings (400, 401)" in body and "a round every 80 keyframes" in body and "deploying IR_GI" in body
    assert "| continual: the node graph at the shipped defaults | 42.00 ± 2.00 | 43.00 ± 2.00 | 45.00 ± 2.00 |" in body
    assert "| offline, once at the end | 42.00 ± 2.00 | 43.00 ± 2.00 | 44.00 ± 2.00 |" in body
    assert "| continual, on source-domain frames | 60.00 ± 0.00 | 58.00 ± 0.00 | 57.50 ± 0.50 |" in body
    assert "IR_GI against offline, building by building: +1.00 ± 0.00" in body
    assert "against PT (forgetting): MC -2.00 ± 0.00, IR_GI -2.50 ± 0.50." in body
    (tmp_path / "401" / "offline" / "report.json").unlink()
    with pytest.raises(SystemExit, match="401 lacks some"):
        readme_table.load_buildings(tmp_path)


def _prose_figures(text: str) -> list[str]:
    """Decimals and percentages outside the generated blocks, code and link targets (versions are no figures)."""
    text = re.sub(r"<!-- (\w+):start -->.*?<!-- \1:end -->", "", text, flags=re.S)
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    text = re.sub(r"`[^`\n]*`", "", text)
    text = re.sub(r"\]\([^)]*\)", "]", text)
    return re.findall(r"(?<![\w.-])(?<!Python )\d+\.\d+\b|\d+(?:\.\d+)?\s?%", text)


def test_no_figure_outside_the_generated_blocks():
    """A figure in the README's prose would be typed by hand: results belong in the generated blocks."""
    assert not _prose_figures(README.read_text())
    planted = "Python 3.11, Apache-2.0, `--voxel-size 0.05`\n<!-- a:start -->\n41.76\n<!-- a:end -->\nIR_GI 30.8, +4 %"
    assert _prose_figures(planted) == ["30.8", "4 %"]


def test_the_demo_sentence_is_written_from_the_demo_report(readme_table, tmp_path):
    report = json.loads(_report(0, {"pt": 30.0, "mc": 31.25, "ir_g": 32.0, "ir_i": 32.5, "ir_gi": 33.0}))
    report["pseudo_labels"] = {"pt": 35.0, "mc": 36.0, "ir_g": 37.0, "ir_i": 38.5}
    report["frames"].update(adapt=120, test=30, lost=2)
    report["timing_s"] = {"total": 600.0}
    # each strategy's training config: the two-set one at half the epochs, which the heading must not show
    report["provenance"]["config"]["train"] = {"mc": {"epochs": 10, "seed": 0}, "ir_gi": {"epochs": 5, "seed": 0}}
    run = tmp_path / "demo"
    run.mkdir()
    (run / "report.json").write_text(json.dumps(report))
    body = readme_table.demo_block(readme_table.load_table(run))
    assert "on its 120 adapt frames: Y\\* 35.00, Y^MC 36.00, Y^IR grid 37.00, Y^IR informed 38.50" in body
    assert "on its 30 test frames: PT 30.00, MC 31.25, IR_G 32.00, IR_I 32.50, IR_GI 33.00" in body
    assert "lost 2 of its frames and took 10 min" in body and "made at commit 89abcde" in body
    assert "10 epochs" in body and "5 epochs" not in body
    (tmp_path / "demo2").mkdir()
    (tmp_path / "demo2" / "report.json").write_text(json.dumps(report))
    with pytest.raises(SystemExit, match="one demo run"):
        readme_table.demo_block(readme_table.load_table(tmp_path))


def test_the_demo_and_every_published_run_share_one_code_fingerprint_of_a_clean_tree():
    """What the README shows was made by one state of the code (docs/results/evaluation/README.md)."""
    reports = [ROOT / "docs" / "results" / "demo" / "report.json",
               *sorted((ROOT / "docs" / "results" / "evaluation").glob("**/report.json"))]
    provenance = {str(p.relative_to(ROOT)): json.loads(p.read_text())["provenance"] for p in reports}
    assert len(provenance) > 1
    assert len({p["code"] for p in provenance.values()}) == 1, {k: p["code"][:12] for k, p in provenance.items()}
    assert not [k for k, p in provenance.items() if p["dirty"]]
