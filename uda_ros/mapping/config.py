"""Configuration of the semantic TSDF map (docs/MAPPING.md explains each choice)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

from uda_ros.errors import check_all

UpdateRule = Literal["log_likelihood", "count"]
EvidenceDtype = Literal["float16", "float32"]
VoteWeight = Literal["frame", "rays"]
VOTE_WEIGHTS: tuple[str, ...] = ("frame", "rays")
#: "rays" weights never exceed this (a view from depth_max / 10 or nearer), which keeps float16 evidence in range.
MAX_RAY_WEIGHT = 100.0
McFill = Literal["nearest", "none"]
MC_FILL_MODES: tuple[str, ...] = ("nearest", "none")


@dataclass(frozen=True)
class MapConfig:
    """Semantic TSDF map parameters; defaults are the method's (5 cm voxels, Kimera-Semantics p = 0.8, votes by ray)."""

    #: Voxel edge length in metres (the method uses 0.05; 0.03 for finer maps).
    voxel_size: float = 0.05
    #: TSDF truncation distance in voxels (Open3D's trunc_voxel_multiplier); also the half-width of
    #: the band of voxels whose class evidence an observation updates, unless label_band_voxels says otherwise.
    truncation_voxels: float = 4.0
    #: Half-width in voxels of the band of class-evidence updates around the observed depth; 0 = the
    #: truncation band (Kimera's). A development knob: thin things in front of a wall share its band.
    label_band_voxels: float = 0.0
    #: Valid depth range in metres; depth outside it, 0, NaN or inf is "no measurement".
    depth_min: float = 0.1
    depth_max: float = 5.0
    #: Voxels per block edge (Open3D VoxelBlockGrid block_resolution): 8 or 16.
    block_resolution: int = 8
    #: "log_likelihood": Kimera-Semantics' rule (per observation log p to the observed class and
    #: log((1 - p) / (C - 1)) to the others, stored as the difference on the observed class only);
    #: "count": add 1 to the observed class.
    update_rule: UpdateRule = "log_likelihood"
    #: How much one frame's observation of a voxel counts. "frame" (Kimera's fast and merged integrators):
    #: the same in every frame that sees the voxel. "rays" (Kimera's simple integrator, which updates a voxel
    #: once for every pixel ray through it): in proportion to the pixels the voxel covers, (depth_max / z)^2
    #: for a voxel z metres from the camera, at most MAX_RAY_WEIGHT; so a few near views in which a small
    #: thing fills many pixels outweigh the many far ones in which it is a few pixels the network misreads.
    vote_weight: VoteWeight = "rays"
    #: p of the log-likelihood rule: probability that an observed label is right.
    label_confidence: float = 0.8
    #: C: number of classes that carry evidence (NYU40 ids 1..40; id 0 never updates).
    num_classes: int = 40
    #: Storage of the per-voxel class evidence. Open3D has no float16 dtype, so float16 is stored in
    #: a UInt16 attribute and reinterpreted (bit-exact) by numpy.
    evidence_dtype: EvidenceDtype = "float16"
    #: Hard cap on the voxel-block storage (all attributes + hash keys). Exceeding it raises MapMemoryError.
    memory_budget_mb: float = 2048.0
    #: Storage preallocated at construction; it doubles on demand up to memory_budget_mb.
    initial_memory_mb: float = 64.0
    #: Minimum TSDF weight (observations) of a voxel for the renderers to treat its surface as real.
    min_weight: float = 1.0

    def __post_init__(self) -> None:
        checks = {
            "voxel_size must be > 0": self.voxel_size > 0,
            "truncation_voxels must be >= 1": self.truncation_voxels >= 1,
            "label_band_voxels must be 0 (the truncation band) or in (0, truncation_voxels]":
                0 <= self.label_band_voxels <= self.truncation_voxels,
            "need 0 <= depth_min < depth_max": 0 <= self.depth_min < self.depth_max,
            "block_resolution must be 8 or 16": self.block_resolution in (8, 16),
            "update_rule must be log_likelihood or count": self.update_rule in ("log_likelihood", "count"),
            "vote_weight must be frame or rays": self.vote_weight in VOTE_WEIGHTS,
            "label_confidence must be in (1/num_classes, 1)": 1.0 / self.num_classes < self.label_confidence < 1.0,
            "num_classes must be in 2..255": 2 <= self.num_classes <= 255,
            "evidence_dtype must be float16 or float32": self.evidence_dtype in ("float16", "float32"),
            "need 0 < initial_memory_mb <= memory_budget_mb": 0 < self.initial_memory_mb <= self.memory_budget_mb,
        }
        check_all(checks, ValueError, "MapConfig: ")

    @property
    def sdf_trunc(self) -> float:
        """Truncation distance in metres."""
        return self.truncation_voxels * self.voxel_size

    @property
    def label_band(self) -> float:
        """Half-width in metres of the band of voxels an observation gives class evidence to."""
        return (self.label_band_voxels or self.truncation_voxels) * self.voxel_size

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class RenderConfig:
    """How Y^MC is rendered from the map (docs/MAPPING.md, "Y^MC rendering")."""

    #: Pixels without a map hit: "nearest" takes the class of the nearest pixel with a hit (the paper's
    #: reference renderer, so Y^MC is dense); "none" leaves them 0 (no information).
    fill: McFill = "nearest"

    def __post_init__(self) -> None:
        if self.fill not in MC_FILL_MODES:
            raise ValueError(f"RenderConfig: fill must be one of {', '.join(MC_FILL_MODES)}, got {self.fill!r}")
