"""mIoU exactly as docs/CONTRACT.md section 4 defines it.

Per-class IoU over pixels whose ground truth is 1..40, averaged over the classes that occur in
the ground truth of the evaluated frames; in percent. Accumulated as a confusion matrix so that
frames can be streamed.
"""

from __future__ import annotations

import numpy as np

from uda_ros.constants import NUM_CLASSES, NYU40_NAMES


class ConfusionMatrix:
    """confusion[gt, pred] pixel counts over NYU40 ids 0..40 (gt 0 is never counted)."""

    def __init__(self) -> None:
        self.counts = np.zeros((NUM_CLASSES, NUM_CLASSES), dtype=np.int64)

    def update(self, pred: np.ndarray, gt: np.ndarray) -> None:
        if pred.shape != gt.shape:
            raise ValueError(f"prediction {pred.shape} and ground truth {gt.shape} differ in size")
        gt = gt.astype(np.int64).ravel()
        pred = np.clip(pred.astype(np.int64).ravel(), 0, NUM_CLASSES - 1)
        valid = (gt >= 1) & (gt < NUM_CLASSES)
        idx = gt[valid] * NUM_CLASSES + pred[valid]
        self.counts += np.bincount(idx, minlength=NUM_CLASSES * NUM_CLASSES).reshape(NUM_CLASSES, NUM_CLASSES)

    def merge(self, other: "ConfusionMatrix") -> "ConfusionMatrix":
        self.counts += other.counts
        return self

    def iou(self) -> np.ndarray:
        """IoU per class (NaN for classes absent from the ground truth)."""
        tp = np.diag(self.counts).astype(np.float64)
        gt_count = self.counts.sum(axis=1).astype(np.float64)
        # Predictions of class c on pixels with gt 0 are not counted: the contract evaluates only gt 1..40.
        pred_count = self.counts.sum(axis=0).astype(np.float64)
        union = gt_count + pred_count - tp
        iou = np.full(NUM_CLASSES, np.nan)
        present = gt_count > 0
        iou[present] = tp[present] / union[present]
        iou[0] = np.nan
        return iou

    def miou(self) -> float:
        """Mean IoU in percent over classes present in the ground truth (NaN if none)."""
        iou = self.iou()
        return float(np.nanmean(iou) * 100.0) if np.any(~np.isnan(iou)) else float("nan")

    def per_class(self) -> dict[str, float]:
        """{class name: IoU %} for the classes present in the ground truth."""
        return {NYU40_NAMES[c]: round(float(v) * 100.0, 2) for c, v in enumerate(self.iou()) if not np.isnan(v)}


def miou(preds, gts) -> float:
    """mIoU % of a sequence of (pred, gt) label images."""
    cm = ConfusionMatrix()
    for p, g in zip(preds, gts, strict=True):
        cm.update(p, g)
    return cm.miou()
