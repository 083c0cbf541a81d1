import json

import numpy as np
import pytest

from uda_ros.errors import InputError
from uda_ros.eval.figure_rows import load_figure_rows, save_figure_rows
from uda_ros.eval.report import render_markdown
from uda_ros.eval.table import load_runs, markdown_table, seed_spread, table_runs, write_table


def _run(tmp_path, name, pseudo, adapted):
    d = tmp_path / name
    d.mkdir()
    (d / "report.json").write_text(json.dumps({"pseudo_labels": pseudo, "adapted": adapted}))
    return d


def test_table_layout_average_and_relative_deltas(tmp_path):
    a = _run(tmp_path, "scene_a", {"pt": 40.0, "mc": 50.0, "ir_g": 55.0, "ir_i": 52.0},
             {"pt": 40.0, "mc": 45.0, "ir_g": 46.0, "ir_i": 47.0, "ir_gi": 48.0})
    b = _run(tmp_path, "scene_b", {"pt": 30.0, "mc": 40.0, "ir_g": 38.0, "ir_i": 44.0},
             {"pt": 30.0, "mc": 32.0, "ir_g": 33.0, "ir_i": 31.0, "ir_gi": 36.0})
    rows = load_runs([a, b])
    pseudo = markdown_table(rows, "pseudo_labels")
    # one scene is one unit: no standard error, so no lead can be shown to exceed it (no bold)
    assert "| scene_a | 40.0 | 50.0 | +25.0% | 55.0 | +10.0% | 52.0 | +4.0% |" in pseudo
    # average row: mc 45, ir_g 46.5 -> +3.3%, ir_i 48 -> +6.7% (best, but ir_i - ir_g = -3, +6 has standard
    # error 4.5 > its mean 1.5: not bold)
    assert "| **average** | 35.0 ± 5.0 | 45.0 ± 5.0 | +28.6% | 46.5 ± 8.5 | +3.3% | 48.0 ± 4.0 | +6.7% |" in pseudo
    # ir_g - mc per scene: +5, -2 -> mean +1.5, standard error 3.5
    assert "scene by scene" in pseudo and "IR_G +1.50 ± 3.50 (above MC in 1 of 2)" in pseudo
    adapted = markdown_table(rows, "adapted")
    assert "IR_GI" in adapted
    assert "| scene_b | 30.0 | 32.0 | +6.7% | 33.0 | +3.1% | 31.0 | -3.1% | 36.0 | +12.5% |" in adapted
    # ir_gi 42 leads ir_g 39.5 by 2, 3 (mean 2.5, standard error 0.5): bold
    assert ("| **average** | 35.0 ± 5.0 | 38.5 ± 6.5 | +10.0% | 39.5 ± 6.5 | +2.6% | 39.0 ± 8.0 | +1.3% | "
            "**42.0 ± 6.0** | +9.1% |") in adapted
    text = write_table(rows, tmp_path / "table")
    assert (tmp_path / "table" / "table.md").read_text().startswith(text)
    assert (tmp_path / "table" / "adapted.png").stat().st_size > 1000


def test_missing_strategy_shows_dash(tmp_path):
    a = _run(tmp_path, "a", {"pt": 40.0, "mc": 50.0}, {"pt": 40.0})
    b = _run(tmp_path, "b", {"pt": 40.0, "mc": 50.0, "ir_g": 60.0}, {"pt": 41.0})
    text = markdown_table(load_runs([a, b]), "pseudo_labels")
    assert "| a | 40.0 | 50.0 | +25.0% | – | – |" in text
    # a strategy that one scene lacks has no average (an average over fewer scenes would not compare)
    assert "| **average** | 40.0 ± 0.0 | **50.0 ± 0.0** | +25.0% | – | – |" in text


def test_bad_run_dirs(tmp_path):
    with pytest.raises(InputError, match="no report.json"):
        load_runs([tmp_path])
    (tmp_path / "report.json").write_text("{not json")
    with pytest.raises(InputError, match="not a valid report"):
        load_runs([tmp_path])
    with pytest.raises(InputError, match="no report.json under it"):
        table_runs(tmp_path / "table")


def test_report_markdown_bolds_best():
    md = render_markdown({"pseudo_labels": {"pt": 40.0, "mc": 45.5}, "frames": {"adapt": 8, "test": 2, "integrated": 7},
                          "timing_s": {"total": 3.0}}, ["miou.png"])
    assert "| 40.0 | **45.5** |" in md and "8 adapt, 2 test, 7 integrated" in md and "![miou](miou.png)" in md


def _rows(n: int, panels: list[str], value: int) -> list[dict[str, np.ndarray]]:
    return [{p: np.full((6, 8, 3) if p == "rgb" else (6, 8), value + i, np.uint8) for p in panels} for i in range(n)]


def test_figure_rows_round_trip_and_scene_grids(tmp_path):
    a = _run(tmp_path, "scene_a", {"pt": 40.0, "mc": 50.0}, {"pt": 40.0, "mc": 45.0})
    b = _run(tmp_path, "scene_b", {"pt": 30.0, "mc": 40.0}, {"pt": 30.0, "mc": 32.0})
    save_figure_rows(a / "figure_rows.npz", {"pseudo_labels": _rows(2, ["rgb", "Y*", "Y^MC", "GT"], 3),
                                             "adapted": _rows(1, ["rgb", "PT", "MC", "GT"], 5)})
    save_figure_rows(b / "figure_rows.npz", {"pseudo_labels": _rows(3, ["rgb", "Y*", "Y^MC", "GT"], 7), "adapted": []})
    back = load_figure_rows(a / "figure_rows.npz", "pseudo_labels")
    assert [list(r) for r in back] == [["rgb", "Y*", "Y^MC", "GT"]] * 2  # panel order kept
    assert int(back[1]["Y^MC"][0, 0]) == 4 and back[1]["rgb"].shape == (6, 8, 3)
    assert load_figure_rows(b / "figure_rows.npz", "adapted") == []
    assert load_figure_rows(tmp_path / "absent.npz", "adapted") == []

    write_table(load_runs([a, b]), tmp_path / "table")
    md = (tmp_path / "table" / "table.md").read_text()
    # Both scenes have pseudo-label rows; only scene_a has adapted rows: each grid is made from what exists.
    assert "scenes_pseudo_labels.png" in md and "scenes_adapted.png" in md
    assert (tmp_path / "table" / "scenes_pseudo_labels.png").stat().st_size > 1000

    (b / "figure_rows.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="figure_rows"):
        load_figure_rows(b / "figure_rows.npz", "pseudo_labels")


def _seeded_run(tmp_path, seed, name, adapted):
    d = tmp_path / f"seed{seed}" / name
    d.mkdir(parents=True)
    (d / "report.json").write_text(json.dumps({"pseudo_labels": {"pt": 40.0, "mc": 42.0}, "adapted": adapted,
                                               "config": {"seed": seed}}))
    return d


def test_training_seeds_of_a_scene_are_averaged_and_listed_per_seed(tmp_path):
    runs = [_seeded_run(tmp_path, 0, "a", {"mc": 50.0, "ir_gi": 49.0}),
            _seeded_run(tmp_path, 0, "b", {"mc": 30.0, "ir_gi": 30.0}),
            _seeded_run(tmp_path, 1, "a", {"mc": 48.0, "ir_gi": 51.0}),
            _seeded_run(tmp_path, 1, "b", {"mc": 32.0, "ir_gi": 31.0})]
    adapted = markdown_table(load_runs(runs), "adapted")
    assert "mean of its runs, 2 a scene, with training seeds 0, 1." in adapted
    # scene a: mc (50+48)/2 = 49, ir_gi (49+51)/2 = 50 -> +2.0 %; one row per scene, not per run
    assert "| a | 49.0 ± 1.0 | 50.0 ± 1.0 | +2.0% |" in adapted and adapted.count("| a |") == 1
    # over rooms and seeds (4 runs): ir_gi leads by 0.25 with a paired standard error of 0.95: no bold
    assert "| **average** | 40.0 ± 5.2 | 40.2 ± 5.6 | +0.6% |" in adapted
    # seed 0 alone: mc 40.0 beats ir_gi 39.5; the per-seed rows keep that visible
    assert "| average, seed 0 | 40.0 ± 10.0 | 39.5 ± 9.5 | -1.2% |" in adapted
    assert "| average, seed 1 | 40.0 ± 8.0 | 41.0 ± 10.0 | +2.5% |" in adapted
    # run by run: ir_gi - mc = -1, 0, +3, -1 -> mean +0.25, standard error 0.95, above in 1 of 4
    assert "IR_GI +0.25 ± 0.95 (above MC in 1 of 4)" in adapted
    # the bars carry the spread over seeds: scene a's mc 50, 48 -> std 1.41; the average's ir_gi 39.5, 41 -> 1.06
    spread = seed_spread(load_runs(runs), "adapted", ["mc", "ir_gi"])
    assert spread["a"]["mc"] == pytest.approx(2 ** 0.5) and spread["average"]["ir_gi"] == pytest.approx(1.5 / 2 ** 0.5)
    write_table(load_runs(runs), tmp_path / "table")
    assert (tmp_path / "table" / "adapted.png").stat().st_size > 1000
    # a single-seed table has no per-seed rows, and says how many scenes and seeds it holds
    single = markdown_table(load_runs(runs[:2]), "adapted")
    assert "average, seed" not in single and "2 scenes, 1 training seed." in single
    assert "2 scenes, 2 training seeds." in adapted


def test_a_scene_given_twice_with_one_seed_is_refused(tmp_path):
    a = _seeded_run(tmp_path, 0, "a", {"mc": 50.0})
    (tmp_path / "copy").mkdir()
    b = _seeded_run(tmp_path / "copy", 0, "a", {"mc": 51.0})
    with pytest.raises(InputError, match="scene a with training seed 0 is already given by"):
        markdown_table(load_runs([a, b]), "adapted")


def test_oracle_upper_bound_row_and_instance_purity_table(tmp_path):
    runs = []
    for name, ir_g, oracle_g, purity in (("a", 50.0, 60.0, 80.0), ("b", 40.0, 44.0, 90.0)):
        d = _run(tmp_path, name, {"pt": 30.0, "mc": 40.0, "ir_g": ir_g, "ir_i": 45.0}, {"pt": 30.0, "mc": 35.0})
        report = json.loads((d / "report.json").read_text())
        report["pseudo_labels_oracle"] = {"ir_g": oracle_g, "ir_i": 50.0}
        report["instance_purity"] = {s: {"purity": purity, "wrong": 10.0, "instances": 7} for s in ("pt", "mc", "ir_g")}
        (d / "report.json").write_text(json.dumps(report))
        runs.append(d)
    text = write_table(load_runs(runs), None)
    # the oracle row: PT and MC as the network gives them, IR from ground-truth masks (mean 52, 50)
    assert ("| *oracle instance masks (upper bound: uses ground truth)* | 30.0 ± 0.0 | 40.0 ± 0.0 | +33.3% | "
            "52.0 ± 8.0 | +30.0% | 50.0 ± 0.0 | +25.0% |") in text
    assert "2 scenes." in text
    assert "| a | 80.0 | 10.0 | 80.0 | 10.0 | 80.0 | 10.0 |" in text
    assert "| **average** | 85.0 | 10.0 | 85.0 | 10.0 | 85.0 | 10.0 |" in text


def _provenanced_run(tmp_path, name, seed, adapted, **adapt_settings):
    from uda_ros.eval.provenance import jsonable
    from uda_ros.pipeline.config import AdaptConfig

    d = tmp_path / f"seed{seed}" / name
    d.mkdir(parents=True)
    config = {"adapt": jsonable(AdaptConfig(seed=seed, **adapt_settings)), "train": {"mc": {"seed": seed}}}
    prov = {"commit": "abc1234def", "dirty": False, "code": "c0de", "config": config, "inputs": {}}
    (d / "report.json").write_text(json.dumps({"adapted": adapted, "config": {"seed": seed}, "provenance": prov}))
    return d


def test_runs_of_different_configurations_are_refused_unless_allowed(tmp_path, capsys):
    from uda_ros.cli.main import main

    same = [_provenanced_run(tmp_path, "a", sd, {"mc": 40.0 + sd}) for sd in (0, 1)]  # the training seed may differ
    text = write_table(load_runs(same), None)
    assert "Provenance of the 2 runs: configuration " in text and "(2 runs). Commits: abc1234def (2)." in text
    other = _provenanced_run(tmp_path, "b", 0, {"mc": 30.0}, epochs=5)
    runs = [*same, other]
    with pytest.raises(InputError, match="the runs hold 2 configurations .*--allow-mixed"):
        write_table(load_runs(runs), None)
    assert main(["table", *map(str, runs)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refusing to average" in err[0]
    assert main(["table", *map(str, runs), "--allow-mixed"]) == 0
    out = capsys.readouterr().out
    assert "Mixed configurations (--allow-mixed)" in out and "- adapt.epochs: configuration" in out
    assert " 10; configuration " in out and out.count("- ") >= 1 and "adapt.seed" not in out


def test_ir_3d_columns_and_a_table_of_confidence_weighted_runs(tmp_path):
    """IR_3D (Y^IR3D) is a column of both sections where run; weighted runs make a table of their own, and
    one with unweighted runs is refused (uda_ros/eval/published.py keeps them apart)."""
    a = _run(tmp_path, "a", {"pt": 40.0, "mc": 50.0, "ir_3d": 55.0}, {"pt": 40.0, "mc": 45.0, "ir_3d": 49.5})
    report = json.loads((a / "report.json").read_text())
    report["instance_purity"] = {s: {"purity": 80.0, "wrong": 10.0} for s in ("mc", "ir_3d")}
    report["pseudo_labels_oracle"] = {"ir_g": 60.0}  # made without the instance layer: no Y^IR3D of its own
    (a / "report.json").write_text(json.dumps(report))
    text = write_table(load_runs([a]), None)
    assert "| scene | PT | MC | Δ vs PT | IR_3D | Δ vs MC |" in text
    assert "| a | 40.0 | 50.0 | +25.0% | 55.0 | +10.0% |" in text  # Y^IR3D in the pseudo-label table
    assert "| *oracle instance masks (upper bound: uses ground truth)* | 40.0 | 50.0 | +25.0% | – | – |" in text
    assert "| a | 40.0 | 45.0 | +12.5% | 49.5 | +10.0% |" in text and "Y^IR3D purity | Y^IR3D wrong" in text
    weighted = [_provenanced_run(tmp_path, n, 0, {"mc": 41.0, "ir_gi": 43.0, "ir_3d": 42.0},
                                 strategies=("mc", "ir_gi", "ir_3d"), pseudo_weight="confidence") for n in "ab"]
    text = write_table(load_runs(weighted), None, sections=("adapted",))
    assert "(2 runs). Commits" in text and "| scene | MC | IR_GI | Δ vs MC | IR_3D | Δ vs MC |" in text
    assert "| **average** | 41.0 ± 0.0 | **43.0 ± 0.0** | +4.9% | 42.0 ± 0.0 | +2.4% |" in text
    plain = _provenanced_run(tmp_path / "plain", "a", 0, {"mc": 40.0, "ir_gi": 42.0, "ir_3d": 41.0},
                             strategies=("mc", "ir_gi", "ir_3d"))
    with pytest.raises(InputError, match="2 configurations"):
        write_table(load_runs([*weighted, plain]), None)


def test_reports_without_provenance_are_an_unknown_configuration(tmp_path):
    old = [_run(tmp_path, n, {"pt": 40.0}, {"pt": 40.0}) for n in ("a", "b")]
    assert "unknown configuration (2 runs)" in write_table(load_runs(old), None)
    new = _provenanced_run(tmp_path, "c", 0, {"pt": 41.0})
    with pytest.raises(InputError, match="2 configurations"):
        write_table(load_runs([*old, new]), None)
    mixed = write_table(load_runs([*old, new]), None, allow_mixed=True)
    assert "2 reports record no provenance" in mixed and "- code: unknown configuration null" in mixed


def test_bold_only_where_the_lead_exceeds_the_paired_standard_error():
    from uda_ros.eval.table import leader, mean_se

    steady = np.array([[40.0, 41.0], [30.0, 31.5], [50.0, 50.5]])  # +1, +1.5, +0.5: mean 1, s.e. 0.29
    assert leader(steady) == 1
    noisy = np.array([[40.0, 43.0], [30.0, 28.0], [50.0, 51.5]])  # +3, -2, +1.5: mean 0.83, s.e. 1.48
    assert leader(noisy) is None
    assert leader(steady[:1]) is None  # one unit: no standard error, no claim
    mean, se = mean_se(steady)
    assert mean[1] == pytest.approx(41.0) and se[1] == pytest.approx(np.std([41, 31.5, 50.5], ddof=1) / np.sqrt(3))
    assert np.isnan(mean_se(np.array([[1.0, np.nan], [2.0, 3.0]]))[0][1])  # a missing unit: no mean
