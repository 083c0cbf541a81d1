"""SAM plumbing: a randomly initialised SAM2-tiny, saved like a real checkpoint, through the real loading path.

No weights can be downloaded here, so mask content is meaningless; the test checks that a checkpoint
file goes through exactly the code a user's file takes (file name -> Ultralytics builder, weights-only
check, Ultralytics' loader, predictor set-up) and that prompts come back as one mask per prompt.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("ultralytics")

from uda_ros.errors import InputError  # noqa: E402
from uda_ros.refine.prompts import grid_prompts, informed_prompts  # noqa: E402
from uda_ros.refine.refine import RefineConfig, refine_grid, refine_informed  # noqa: E402
from uda_ros.refine.segmenters import make_segmenter  # noqa: E402


@pytest.fixture(scope="module")
def sam2_t_checkpoint(tmp_path_factory):
    """A random SAM2-tiny stored as real SAM2 checkpoints are: {"model": state_dict}, named sam2_t.pt."""
    from ultralytics.models.sam.build import build_sam2_t

    torch.manual_seed(0)
    model = build_sam2_t(checkpoint=None)
    path = tmp_path_factory.mktemp("sam") / "sam2_t.pt"
    torch.save({"model": model.state_dict()}, path)
    return path


@pytest.fixture(scope="module")
def segmenter(sam2_t_checkpoint):
    return make_segmenter("sam", checkpoint=sam2_t_checkpoint, device="cpu")


class NotWeights:
    """Any pickled object beyond tensors and containers must be refused before Ultralytics unpickles it."""


def small_frame():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    y_mc = np.zeros((48, 64), np.uint8)
    y_mc[:, :] = 1
    y_mc[20:40, 5:25] = 3
    y_mc[10:30, 40:60] = 7
    return rgb, y_mc


def test_grid_and_informed_prompts_give_one_mask_per_prompt(segmenter):
    rgb, y_mc = small_frame()
    grid = grid_prompts(48, 64, spacing=32)
    masks = segmenter.segment(rgb, grid)
    assert masks.shape == (len(grid), 48, 64) and masks.dtype == bool
    informed = informed_prompts(y_mc, 0.001)
    assert len(informed) == 3
    masks = segmenter.segment(rgb, informed)
    assert masks.shape == (3, 48, 64) and masks.dtype == bool
    cfg = RefineConfig(grid_spacing=32)
    for fn in (refine_grid, refine_informed):
        y_ir = fn(rgb, y_mc, segmenter, cfg)
        assert y_ir.shape == y_mc.shape and y_ir.dtype == y_mc.dtype


def test_the_image_is_encoded_once_for_many_prompt_sets(segmenter, monkeypatch):
    rgb, y_mc = small_frame()
    segmenter.segment(rgb, grid_prompts(48, 64, spacing=32))
    calls = []
    original = segmenter._predictor.set_image
    monkeypatch.setattr(segmenter._predictor, "set_image", lambda im: calls.append(1) or original(im))
    segmenter.segment(rgb, informed_prompts(y_mc, 0.001))
    assert calls == []
    segmenter.segment(rgb[::-1].copy(), grid_prompts(48, 64, spacing=32))
    assert calls == [1]


def test_the_checkpoint_is_read_once_with_weights_only(sam2_t_checkpoint, monkeypatch):
    """Ultralytics' own loader (torch.load weights_only=False) is never reached; one weights-only load is."""
    import ultralytics.models.sam.build as build
    import ultralytics.utils.patches as patches

    from uda_ros.refine.segmenters.sam import load_sam_model

    loads = []
    real_load = torch.load
    monkeypatch.setattr(torch, "load", lambda *a, **k: loads.append(k.get("weights_only")) or real_load(*a, **k))
    monkeypatch.setattr(patches, "torch_load", lambda *a, **k: pytest.fail("Ultralytics' unsafe load was called"))
    monkeypatch.setattr(build, "torch_load", lambda *a, **k: pytest.fail("Ultralytics' unsafe load was called"))
    model = load_sam_model(sam2_t_checkpoint)
    assert loads == [True]
    saved = real_load(sam2_t_checkpoint, weights_only=True)["model"]
    key = next(iter(saved))
    assert torch.equal(model.state_dict()[key], saved[key])
    assert build._load_checkpoint.__module__ == build.__name__  # restored after the call


def test_sam2_1_names_still_select_the_sam2_1_architecture(tmp_path):
    from ultralytics.models.sam.build import build_sam2_t

    from uda_ros.refine.segmenters.sam import load_sam_model

    reference = build_sam2_t(checkpoint=None)
    path = tmp_path / "sam2.1_t.pt"
    # SAM2.1 has an extra no_obj_embed_spatial parameter: a SAM2 state dict lacks it.
    torch.save({"model": reference.state_dict()}, path)
    with pytest.raises(InputError, match="do not fit the architecture"):
        load_sam_model(path)


def test_checkpoint_names_and_contents_are_checked(tmp_path):
    bad_name = tmp_path / "my_model.pt"
    torch.save({"model": {}}, bad_name)
    with pytest.raises(InputError, match="file name must end in"):
        make_segmenter("sam", checkpoint=bad_name)

    unsafe = tmp_path / "sam2_t.pt"
    torch.save({"model": NotWeights()}, unsafe)
    with pytest.raises(InputError, match="not a weights-only torch checkpoint"):
        make_segmenter("sam", checkpoint=unsafe)

    wrong = tmp_path / "mobile_sam.pt"
    torch.save({"model": {"x": torch.zeros(1)}}, wrong)
    with pytest.raises(InputError, match="do not fit the architecture"):
        make_segmenter("sam", checkpoint=wrong)


def test_missing_ultralytics_names_the_extra(tmp_path, monkeypatch):
    path = tmp_path / "sam2_t.pt"
    path.write_bytes(b"")
    monkeypatch.setitem(sys.modules, "ultralytics", None)
    monkeypatch.setitem(sys.modules, "ultralytics.models.sam", None)
    with pytest.raises(InputError, match=r"pip install uda_ros\[sam\]"):
        make_segmenter("sam", checkpoint=path)
