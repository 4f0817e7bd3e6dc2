"""A CPU-sized synthetic reproduction of Sárándi et al. (2018), "How Robust is 3D Human Pose
Estimation to Occlusion?": procedural people-like figures with known 3D joints (Human3.6M
17-joint layout), a small volumetric-heatmap pose model, and a study that trains it with and
without occlusion augmentation and measures its robustness with :mod:`occluders.robustness`.

Run the study with ``python examples/synthetic_pose/study.py`` (see docs/robustness.md).
"""
