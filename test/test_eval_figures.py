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


def test_strategy_bars(tmp_path):
    path = strategy_bars({"scene": {"pt": 40.0, "mc": 45.0}, "avg": {"pt": 41.0, "mc": float("nan")}},
                         tmp_path / "bars.png")
    assert Image.open(path).size[0] > 300
