"""A bounded triangle soup of the labelled map surface, for viewers (the mapper's /uda/map/mesh Marker)."""

from __future__ import annotations

import numpy as np

from uda_ros.mapping.instance_layer import InstanceLayer
from uda_ros.mapping.semantic_tsdf import SemanticTSDF


def mesh_preview(tsdf: SemanticTSDF, max_triangles: int, instances: InstanceLayer | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Triangle soup (3T, 3) of the labelled map surface and each vertex's NYU40 id, at most max_triangles.
    With `instances`, each vertex's 3D instance id (int32, 0 = none) instead of its class."""
    vertices, triangles, labels = tsdf.labeled_mesh()
    if len(triangles) > max_triangles:  # an evenly thinned preview; the map itself is untouched
        triangles = triangles[:: -(-len(triangles) // max_triangles)]
    soup = vertices[triangles.reshape(-1)]
    return soup, labels[triangles.reshape(-1)] if instances is None else instances.instances_at(soup)
