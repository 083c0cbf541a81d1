import numpy as np
from PIL import Image

from uda_ros.constants import NYU40_PALETTE
from uda_ros.eval.figures import label_grid, strategy_bars


def test_label_grid_draws_labels_in_the_nyu40_palette(tmp_path):
    labels = np.zeros((24, 32), np.uint8)
    labels[:, 16:] = 5  # chair
    rgb = np.full((24, 32, 3), 128, np.uint8)
    path = label_grid([{"rgb": rgb, "Y*": labels, "GT": labels}] * 2, tmp_path / "grid.png", title="t")
    img = np.asarray(Image.open(path).convert("RGB")).reshape(-1, 3)
    chair = NYU40_PALETTE[5]
    assert (np.abs(img.astype(int) - chair).sum(axis=1) < 6).sum() > 500  # the chair panels are there
    assert not list(tmp_path.glob("*.partial"))


def _bars(img: np.ndarray, color: str) -> list[int]:
    """Heights in pixels of the bars of one matplotlib colour, left to right (a column's longest run of it)."""
    rgb = np.array([int(color[i:i + 2], 16) for i in (1, 3, 5)])
    mask = np.abs(img.astype(int) - rgb).sum(axis=2) < 12
    runs = []
    for column in mask.T:
        edges = np.flatnonzero(np.diff(np.concatenate([[0], column.astype(int), [0]])))
        runs.append(int((edges[1::2] - edges[::2]).max()) if edges.size else 0)
    heights, current = [], []
    for run in runs + [0]:
        if run > 20:  # a bar, not the legend's patch
            current.append(run)
        elif current:
            heights.append(int(np.median(current)))
            current = []
    return heights


def test_strategy_bars_draw_a_bar_per_value_to_scale_and_none_for_nan(tmp_path):
    path = strategy_bars({"scene": {"pt": 40.0, "mc": 45.0}, "avg": {"pt": 41.0, "mc": float("nan")}},
                         tmp_path / "bars.png")
    img = np.asarray(Image.open(path).convert("RGB"))
    pt, mc = _bars(img, "#1f77b4"), _bars(img, "#ff7f0e")  # the first two colours of matplotlib's cycle
    assert len(pt) == 2 and len(mc) == 1, (pt, mc)  # the NaN bar is not drawn
    # The y axis starts 10 below the lowest value (30): bars of 10, 11 and 15 above it.
    assert abs(pt[1] / pt[0] - 11 / 10) < 0.04 and abs(mc[0] / pt[0] - 15 / 10) < 0.04, (pt, mc)
