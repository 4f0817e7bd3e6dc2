"""A tiny stand-in for the Human3.6M release, in the official layout (for tests and smoke runs).

:func:`write_release` fabricates ``S*/Videos/*.mp4`` (OpenCV), ``S*/MyPoseFeatures/
D3_Positions/*.cdf`` (cdflib) and a ``metadata.xml`` (and the equivalent camera JSON): a stick
figure walking in front of four calibrated, slightly distorted cameras. Each joint is drawn as a
disc, the head in red, so tests can check that labels and pixels agree after every step. It is
not Human3.6M: it checks the plumbing, not accuracy.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np

from .cameras import CAMERA_IDS, Camera, euler_rxyz, intrinsics
from .crops import _unit
from .skeleton import BONES, H36M_SUBSET

# A standing person, 17 joints (pelvis first), world mm, z up, facing +y.
REST_POSE = np.array([
    [0, 0, 950], [-130, 0, 950], [-130, 0, 520], [-130, 0, 90], [130, 0, 950], [130, 0, 520],
    [130, 0, 90], [0, 0, 1180], [0, 0, 1420], [0, 0, 1530], [0, 0, 1680], [180, 0, 1400],
    [200, 0, 1130], [210, 0, 880], [-180, 0, 1400], [-200, 0, 1130], [-210, 0, 880],
], np.float64)  # fmt: skip
HEAD = 10
DISTORTION = np.array([-0.2, 0.24, -0.0009, -0.0005, -0.002])  # k1 k2 p1 p2 k3, H36M-like


def pose_sequence(n: int, speed: float = 1.0, still: int = 0) -> np.ndarray:
    """``(n, 17, 3)`` world poses: walking along a small circle, arms and legs swinging.

    ``still`` leading frames repeat the first pose (for adaptive subsampling tests).
    """
    poses = []
    for i in range(n):
        t = max(0, i - still) * 0.04 * speed
        p = REST_POSE.copy()
        swing = 250 * np.sin(2 * np.pi * t)
        for j, s in ((3, 1), (6, -1), (13, -1), (16, 1), (2, 0.5), (5, -0.5)):
            p[j, 1] += s * swing
        a = 0.3 * t
        rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        p = p @ rot.T + [400 * np.sin(a), 300 * np.cos(a) - 300, 0]
        poses.append(p)
    return np.asarray(poses)


def to_32_joints(poses17: np.ndarray) -> np.ndarray:
    """Embed 17-joint poses in the 32-joint mocap layout (unused joints copy the pelvis)."""
    out = np.repeat(poses17[:, :1], 32, axis=1)
    out[:, list(H36M_SUBSET)] = poses17
    return out


def look_at(centre: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World-to-camera rotation of a camera at ``centre`` looking at ``target`` (z up)."""
    z = _unit(target - centre)
    x = _unit(np.cross(z, [0.0, 0.0, 1.0]))
    return np.stack([x, np.cross(z, x), z])


def rxyz_angles(R: np.ndarray) -> tuple[float, float, float]:
    """Angles ``(a, b, c)`` with ``euler_rxyz(a, b, c) == R`` (away from gimbal lock)."""
    return (
        float(np.arctan2(-R[1, 2], R[2, 2])),
        float(np.arcsin(np.clip(R[0, 2], -1, 1))),
        float(np.arctan2(-R[0, 1], R[0, 0])),
    )


def frame_size(camera_id: str, scale: float) -> tuple[int, int]:
    """``(width, height)``: Human3.6M's 1000 x 1002 or 1000 x 1000, scaled, rounded up to even
    numbers (video encoders want even sizes)."""
    h = 1002 if camera_id in ("54138969", "60457274") else 1000
    return 2 * math.ceil(500 * scale), 2 * math.ceil(h * scale / 2)


def make_cameras(scale: float = 0.3) -> dict[str, Camera]:
    """Four cameras around the origin at 4.5 m, 1.6 m high (the same for every subject)."""
    cams = {}
    for k, cam_id in enumerate(CAMERA_IDS):
        a = np.deg2rad(45 + 90 * k)
        centre = np.array([4500 * np.cos(a), 4500 * np.sin(a), 1600.0])
        R = euler_rxyz(*rxyz_angles(look_at(centre, np.array([0.0, 0.0, 900.0]))))
        w, h = frame_size(cam_id, scale)
        K = intrinsics(1145.0 * scale, 1144.0 * scale, w / 2 + 3 * scale, h / 2 - 2 * scale)
        cams[cam_id] = Camera(R, centre, K, DISTORTION)
    return cams


def metadata_xml(cameras: Mapping[str, Camera]) -> str:
    """A ``metadata.xml`` with a ``<w0>`` element for these cameras (the same for all subjects)."""
    extrinsic = np.zeros((4, 11, 6))
    intrinsic = np.zeros((4, 9))
    for c, cam_id in enumerate(CAMERA_IDS):
        cam = cameras[cam_id]
        extrinsic[c, :, :3] = rxyz_angles(cam.R)
        extrinsic[c, :, 3:] = cam.t
        k1, k2, p1, p2, k3 = cam.dist
        K = cam.K
        intrinsic[c] = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], k1, k2, k3, p1, p2]
    numbers = " ".join(
        repr(float(v)) for v in np.concatenate([extrinsic.ravel(), intrinsic.ravel()])
    )
    return f'<?xml version="1.0"?>\n<mocap>\n  <w0>[{numbers}]</w0>\n</mocap>\n'


def camera_json(cameras: Mapping[str, Camera], subjects: Sequence[str]) -> dict:
    """The same cameras as a karfly-style ``camera-parameters.json`` (``X_cam = R X + t``)."""
    return {
        "intrinsics": {
            c: {"calibration_matrix": cam.K.tolist(), "distortion": cam.dist.tolist()}
            for c, cam in cameras.items()
        },
        "extrinsics": {
            s: {
                c: {"R": cam.R.tolist(), "t": (-cam.R @ cam.t).reshape(3, 1).tolist()}
                for c, cam in cameras.items()
            }
            for s in subjects
        },
    }


def render(camera: Camera, pose17: np.ndarray, size: tuple[int, int], seed: int) -> np.ndarray:
    """A BGR frame: textured background, the skeleton's bones, joints as discs, head red."""
    w, h = size
    rng = np.random.default_rng(seed)
    base = rng.integers(40, 90, (h // 8 + 1, w // 8 + 1, 3), dtype=np.uint8)
    frame = cv2.resize(base, (w, h), interpolation=cv2.INTER_LINEAR)
    uv = camera.project(pose17)
    pts = np.round(uv * 16).astype(np.int32)  # 4 bits of sub-pixel precision
    for a, b in BONES:
        cv2.line(frame, tuple(pts[a]), tuple(pts[b]), (140, 140, 140), 2, cv2.LINE_AA, shift=4)
    for j in range(len(pose17)):
        colour = (40, 40, 255) if j == HEAD else (60, 220, 60)
        cv2.circle(frame, tuple(pts[j]), 3 * 16, colour, -1, cv2.LINE_AA, shift=4)
    return frame


def write_cdf(path: Path, poses32: np.ndarray) -> None:
    """Write a ``D3_Positions``-style CDF: variable ``Pose`` of shape (1, N, 96), float64."""
    from cdflib.cdfwrite import CDF

    path.unlink(missing_ok=True)
    data = poses32.reshape(1, len(poses32), 96).astype(np.float64)
    spec = {
        "Variable": "Pose",
        "Data_Type": CDF.CDF_DOUBLE,
        "Num_Elements": 1,
        "Rec_Vary": True,
        "Dim_Sizes": [len(poses32), 96],
    }
    cdf = CDF(str(path), cdf_spec={"Majority": "row_major"}, delete=True)
    try:
        cdf.write_var(spec, var_data=data)
    finally:
        cdf.close()


DEFAULT_SEQUENCES = {
    "S1": {"Directions 1": (40, 0.5, 12), "WalkingDog": (30, 1.0, 0)},
    "S9": {"Walking 1": (130, 1.0, 0)},
    "S11": {"Directions": (70, 1.0, 0)},
}
"""subject -> sequence -> (frames, speed, still frames). S11 "Directions" of camera 54138969 is
written as a broken file, as in the release, and must be skipped."""


def write_release(
    root: str | os.PathLike[str],
    sequences: Mapping[str, Mapping[str, tuple[int, float, int]]] = DEFAULT_SEQUENCES,
    cameras: Sequence[str] = CAMERA_IDS,
    scale: float = 0.3,
) -> dict[str, Camera]:
    """Write a fake release under ``root``; return its cameras by id.

    Writes ``root/S*/...`` and ``root/metadata.xml`` and ``root/camera-parameters.json``.
    """
    root = Path(root)
    cams = make_cameras(scale)
    for subject, seqs in sequences.items():
        (root / subject / "Videos").mkdir(parents=True, exist_ok=True)
        pose_dir = root / subject / "MyPoseFeatures" / "D3_Positions"
        pose_dir.mkdir(parents=True, exist_ok=True)
        for s, (name, (n, speed, still)) in enumerate(seqs.items()):
            poses = pose_sequence(n, speed, still)
            write_cdf(pose_dir / f"{name}.cdf", to_32_joints(poses))
            for cam_id in cameras:
                path = root / subject / "Videos" / f"{name}.{cam_id}.mp4"
                if (subject, name, cam_id) == ("S11", "Directions", "54138969"):
                    path.write_bytes(b"not a video: corrupt, as in the release")
                    continue
                size = frame_size(cam_id, scale)
                writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 50, size)
                if not writer.isOpened():
                    raise OSError(f"OpenCV cannot write {path}")
                for i, pose in enumerate(poses):
                    writer.write(render(cams[cam_id], pose, size, seed=s * 1000 + i))
                writer.release()
    (root / "metadata.xml").write_text(metadata_xml(cams), encoding="utf-8")
    (root / "camera-parameters.json").write_text(
        json.dumps(camera_json(cams, [f"S{i}" for i in range(1, 12)])), encoding="utf-8"
    )
    return cams
