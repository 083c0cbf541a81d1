"""The one place for label-space and interface constants (NYU40, palette, contract topics)."""

from __future__ import annotations

import numpy as np

#: NYU40 class names, index = NYU40 id. Id 0 is "unlabeled" and is ignored by losses and metrics.
NYU40_NAMES: tuple[str, ...] = (
    "unlabeled",
    "wall", "floor", "cabinet", "bed", "chair", "sofa", "table", "door", "window", "bookshelf",
    "picture", "counter", "blinds", "desk", "shelves", "curtain", "dresser", "pillow", "mirror",
    "floor mat", "clothes", "ceiling", "books", "refrigerator", "television", "paper", "towel",
    "shower curtain", "box", "whiteboard", "person", "night stand", "toilet", "sink", "lamp",
    "bathtub", "bag", "otherstructure", "otherfurniture", "otherprop",
)

NUM_CLASSES = 41  # network outputs: ids 0..40; id 0 is never a training target
IGNORE_ID = 0

#: Fine-tuning losses (train/trainer.py): "ce" cross-entropy of the logits, "softmax_ce" the paper's
#: code's cross-entropy applied to the softmax probabilities.
LOSSES: tuple[str, ...] = ("ce", "softmax_ce")

#: ScanNet's NYU40 colour palette (util.py create_color_palette), index = NYU40 id.
NYU40_PALETTE = np.array(
    [
        (0, 0, 0), (174, 199, 232), (152, 223, 138), (31, 119, 180), (255, 187, 120),
        (188, 189, 34), (140, 86, 75), (255, 152, 150), (214, 39, 40), (197, 176, 213),
        (148, 103, 189), (196, 156, 148), (23, 190, 207), (178, 76, 76), (247, 182, 210),
        (66, 188, 102), (219, 219, 141), (140, 57, 197), (202, 185, 52), (51, 176, 203),
        (200, 54, 131), (92, 193, 61), (78, 71, 183), (172, 114, 82), (255, 127, 14),
        (91, 163, 138), (153, 98, 156), (140, 153, 101), (158, 218, 229), (100, 125, 154),
        (178, 127, 135), (120, 185, 128), (146, 111, 194), (44, 160, 44), (112, 128, 144),
        (96, 207, 209), (227, 119, 194), (213, 92, 176), (94, 106, 211), (82, 84, 163),
        (100, 85, 144),
    ],
    dtype=np.uint8,
)

NYU40_ID = {name: i for i, name in enumerate(NYU40_NAMES)}


def colorize(labels: np.ndarray) -> np.ndarray:
    """NYU40 id image (H, W) -> RGB picture (H, W, 3) in the ScanNet palette."""
    return NYU40_PALETTE[np.clip(labels, 0, NUM_CLASSES - 1)]


#: Colour of "no instance" in instance_colors: grey, which no NYU40 class has.
NO_INSTANCE_RGB = (128, 128, 128)
#: What the mapper's mesh is coloured by (mapping_node `mesh_color`).
MESH_COLORS: tuple[str, ...] = ("class", "instance")


def instance_colors(ids: np.ndarray) -> np.ndarray:
    """3D instance ids (N,) -> RGB (N, 3) uint8, fixed per id: hue by golden-ratio steps (neighbouring ids far
    apart), two saturations and two brightnesses alternating; id 0 (none) grey. Not the NYU40 palette, so an
    instance-coloured mesh is not read as classes."""
    ids = np.asarray(ids, np.int64)
    hue = (ids * 0.6180339887498949) % 1.0
    sat = np.where(ids % 2 == 0, 0.9, 0.6)
    val = np.where(ids // 2 % 2 == 0, 0.95, 0.75)
    k = (np.array([5.0, 3.0, 1.0]) + hue[:, None] * 6.0) % 6.0  # HSV -> RGB, one channel a column
    rgb = val[:, None] * (1.0 - sat[:, None] * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0))
    out = np.rint(rgb * 255.0).astype(np.uint8)
    out[ids == 0] = NO_INSTANCE_RGB
    return out


# --- contract topics (docs/CONTRACT.md sections 1-2) ---------------------------------------
TOPIC_COLOR = "/camera/color/image_raw"
TOPIC_COLOR_COMPRESSED = "/camera/color/image_raw/compressed"
TOPIC_DEPTH = "/camera/depth/image_raw"
TOPIC_CAMERA_INFO = "/camera/color/camera_info"
TOPIC_POSE = "/camera/pose"
TOPIC_SEMANTIC_GT = "/camera/semantic/ground_truth"
TOPIC_INSTANCE_GT = "/camera/instance/ground_truth"

TOPIC_PREDICTION = "/uda/labels/prediction"
TOPIC_MULTIVIEW = "/uda/labels/multiview"
TOPIC_MULTIVIEW_CONFIDENCE = "/uda/labels/multiview/confidence"
TOPIC_REFINED_GRID = "/uda/labels/refined/grid"
TOPIC_REFINED_INFORMED = "/uda/labels/refined/informed"
TOPIC_REFINED_INSTANCE3D = "/uda/labels/refined/instance3d"
TOPIC_MODEL_UPDATE = "/uda/model/update"

FRAME_ID_MAP = "map"
FRAME_ID_CAMERA = "camera_color_optical_frame"

#: Adaptation strategies in report order (docs/CONTRACT.md section 4): the paper's five, run by default.
STRATEGIES: tuple[str, ...] = ("pt", "mc", "ir_g", "ir_i", "ir_gi")
#: Strategies run only when asked for: IR_3D trains on Y^IR3D, the 3D instance layer's labels; IR_G3D on Y^IR grid
#: and Y^IR3D, IR_GI's two-set recipe with the 3D layer's labels in place of the informed ones.
OPTIONAL_STRATEGIES: tuple[str, ...] = ("ir_3d", "ir_g3d")
