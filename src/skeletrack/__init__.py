"""skeletrack: tracked 3D skeletons of many people from calibrated multi-view 2D detections.

Implements Bridgeman et al., "Multi-Person 3D Pose Estimation and Tracking in Sports" (CVPR
Workshops 2019) and refines every track in a GTSAM factor graph.
"""

__version__ = "0.1.0"
