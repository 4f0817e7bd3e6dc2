"""A PyTorch reproduction of Sárándi et al. (2018), "How Robust is 3D Human Pose Estimation to
Occlusion?", on Human3.6M, using :mod:`occluders` for the occlusion augmentation and the
robustness evaluation.

Modules: :mod:`~pose3d.skeleton` (the 17 joints), :mod:`~pose3d.cameras` (cameras and
Human3.6M's calibration files), :mod:`~pose3d.crops` (virtual-camera crops),
:mod:`~pose3d.h36m` (the release's layout and protocol), :mod:`~pose3d.prepared` (the prepared
format), :mod:`~pose3d.augment`, :mod:`~pose3d.data` (torch data sets), :mod:`~pose3d.model`
(network, soft-argmax, back-projection), :mod:`~pose3d.metrics` (MPJPE), :mod:`~pose3d.training`,
:mod:`~pose3d.evaluation`, :mod:`~pose3d.robust` (Figs. 4 and 5), :mod:`~pose3d.synthetic`
(a tiny fake release for tests). Scripts: ``prepare.py``, ``train.py``, ``evaluate.py``,
``robustness.py``, ``bench.py`` beside this package; see docs/pose3d.md.
"""
