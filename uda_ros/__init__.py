"""uda_ros: instance-guided unsupervised domain adaptation of semantic segmentation for ROS 2."""

__version__ = "0.1.0"
