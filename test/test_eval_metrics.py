import numpy as np
import pytest

from uda_ros.eval.metrics import ConfusionMatrix, miou


def test_perfect_prediction_is_100():
    gt = np.array([[1, 2], [3, 0]], dtype=np.uint8)
    assert miou([gt], [gt]) == pytest.approx(100.0)


def test_contract_definition_by_hand():
    # gt: class 1 on 3 px, class 2 on 1 px; unlabeled pixel ignored whatever is predicted there.
    gt = np.array([[1, 1, 1, 2, 0]], dtype=np.uint8)
    pred = np.array([[1, 1, 2, 2, 5]], dtype=np.uint8)
    # class 1: tp 2, fn 1, fp 0 -> 2/3; class 2: tp 1, fp 1 -> 1/2; class 5 not in gt -> not averaged
    assert miou([pred], [gt]) == pytest.approx((2 / 3 + 1 / 2) / 2 * 100)


def test_predicting_zero_counts_as_a_miss():
    gt = np.array([[4, 4]], dtype=np.uint8)
    pred = np.array([[4, 0]], dtype=np.uint8)
    assert miou([pred], [gt]) == pytest.approx(50.0)


def test_streaming_equals_batch_and_per_class_names():
    rng = np.random.default_rng(0)
    gts = [rng.integers(0, 41, (8, 8), dtype=np.uint8) for _ in range(3)]
    preds = [rng.integers(0, 41, (8, 8), dtype=np.uint8) for _ in range(3)]
    cm = ConfusionMatrix()
    for p, g in zip(preds, gts, strict=True):
        cm.update(p, g)
    big = ConfusionMatrix()
    big.update(np.concatenate(preds), np.concatenate(gts))
    assert cm.miou() == pytest.approx(big.miou())
    names = cm.per_class()
    present = {int(c) for g in gts for c in np.unique(g) if c}
    assert len(names) == len(present) and all(0.0 <= v <= 100.0 for v in names.values())
    assert ConfusionMatrix().merge(cm).miou() == pytest.approx(cm.miou())


def test_size_mismatch_raises():
    with pytest.raises(ValueError):
        ConfusionMatrix().update(np.zeros((2, 2)), np.zeros((2, 3)))


def test_empty_is_nan():
    assert np.isnan(ConfusionMatrix().miou())
