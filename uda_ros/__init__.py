"""uda_ros: instance-guided unsupervised domain adaptation of semantic segmentation for ROS 2."""

__version__ = "0.1.0"

import os as _os

# With OpenMP's default spinning workers, torch on a shared 2-core CPU (nodes, trainer and tests
# side by side) slowed down ~20x in our measurements; passive waiting costs nothing when alone.
# Set here, before any module of the package imports torch.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
