"""Geometry, decoding and metrics of the Human3.6M pose example (examples/pose3d)."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples" / "pose3d"))

from pose3d import cameras as cams  # noqa: E402
from pose3d.cameras import Camera, euler_rxyz, intrinsics  # noqa: E402
from pose3d.crops import crop_camera, person_box, reproject_image  # noqa: E402
from pose3d.h36m import action_of, adaptive_subsample, select_test_frames  # noqa: E402
from pose3d.metrics import action_table, format_table, mpjpe, mpjpe_per_joint  # noqa: E402
from pose3d.model import (  # noqa: E402
    PoseConfig,
    VolumetricPose,
    back_project,
    build_model,
    crop_to_voxels,
    soft_argmax3d,
    voxels_to_crop,
)
from pose3d.skeleton import FLIP_PAIRS, H36M_SUBSET, flip_permutation  # noqa: E402

DIST = np.array([-0.207, 0.247, -0.0009, -0.0012, -0.003])


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """One intra-op thread: OpenMP with 2 threads on 2 shared cores can be 10x slower."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def h36m_like_camera(dist=DIST) -> Camera:
    R = euler_rxyz(1.75, 0.12, -0.62)
    return Camera(
        R, np.array([1800.0, -2000.0, 1500.0]), intrinsics(1145.05, 1143.78, 512.54, 515.45), dist
    )


def blob_centroid(image: np.ndarray) -> np.ndarray:
    yy, xx = np.mgrid[0 : image.shape[0], 0 : image.shape[1]] + 0.5
    return np.array([(image * xx).sum(), (image * yy).sum()]) / image.sum()


def blob_at(uv: np.ndarray, shape: tuple[int, int], sigma: float = 2.5) -> np.ndarray:
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]] + 0.5
    return np.exp(-((xx - uv[0]) ** 2 + (yy - uv[1]) ** 2) / (2 * sigma**2)).astype(np.float32)


# --- skeleton --------------------------------------------------------------------------------


def test_joint_subset_and_flip_permutation():
    assert H36M_SUBSET == (0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27)
    perm = flip_permutation()
    assert sorted(perm.tolist()) == list(range(17))
    assert (perm[perm] == np.arange(17)).all()
    for a, b in FLIP_PAIRS:
        assert perm[a] == b and perm[b] == a
    assert perm[0] == 0 and perm[10] == 10  # pelvis and head stay


# --- soft-argmax and decoding ----------------------------------------------------------------


def test_soft_argmax_of_a_one_hot_volume_is_its_voxel():
    logits = torch.full((2, 3, 16, 16, 16), -60.0)
    logits[0, 1, 12, 5, 9] = 60.0  # (d, h, w) -> x = 9, y = 5, z = 12
    logits[1, 2, 0, 15, 0] = 60.0
    idx = soft_argmax3d(logits)
    assert idx.shape == (2, 3, 3) and idx.dtype == torch.float32
    assert torch.allclose(idx[0, 1], torch.tensor([9.0, 5.0, 12.0]), atol=1e-4)
    assert torch.allclose(idx[1, 2], torch.tensor([0.0, 15.0, 0.0]), atol=1e-4)
    assert torch.allclose(idx[0, 0], torch.full((3,), 7.5), atol=1e-4)  # uniform: the centre


def test_soft_argmax_of_smooth_volumes_matches_a_float64_reference():
    rng = np.random.default_rng(0)
    logits = rng.normal(0, 2, (2, 4, 16, 8, 12))
    got = soft_argmax3d(torch.from_numpy(logits)).numpy()
    for b in range(2):
        for j in range(4):
            p = np.exp(logits[b, j] - logits[b, j].max())
            p /= p.sum()
            d, h, w = np.meshgrid(np.arange(16), np.arange(8), np.arange(12), indexing="ij")
            ref = [(p * w).sum(), (p * h).sum(), (p * d).sum()]
            np.testing.assert_allclose(got[b, j], ref, atol=1e-5)
    # A Gaussian blob away from the borders: the expectation is its (sub-voxel) centre.
    d, h, w = np.meshgrid(np.arange(16), np.arange(16), np.arange(16), indexing="ij")
    blob = -((w - 6.3) ** 2 + (h - 9.7) ** 2 + (d - 7.25) ** 2) / (2 * 1.5**2)
    got = soft_argmax3d(torch.from_numpy(blob)[None, None].float())[0, 0].numpy()
    np.testing.assert_allclose(got, [6.3, 9.7, 7.25], atol=1e-3)


def test_voxel_decoding_conventions():
    idx = torch.tensor([[[0.0, 0.0, 0.0], [15.0, 15.0, 15.0], [7.5, 7.5, 7.5]]])
    uvz = voxels_to_crop(idx, 16.0, 16, 2000.0)[0]
    torch.testing.assert_close(uvz[0], torch.tensor([8.0, 8.0, -937.5]))  # cell centres
    torch.testing.assert_close(uvz[1], torch.tensor([248.0, 248.0, 937.5]))
    torch.testing.assert_close(uvz[2], torch.tensor([128.0, 128.0, 0.0]))  # crop centre, root
    torch.testing.assert_close(crop_to_voxels(uvz[None], 16.0, 16, 2000.0), idx)


def test_decoding_and_back_projection_round_trip_against_float64_reference():
    rng = np.random.default_rng(1)
    B, J = 3, 17
    joints = np.concatenate(
        [rng.uniform(-500, 500, (B, J, 2)), rng.uniform(3500, 5500, (B, J, 1))], axis=-1
    )
    K = np.stack([intrinsics(f, f, 128, 128) for f in (420.0, 510.0, 380.0)])
    root_depth = joints[:, 0, 2]
    # float64 reference projection into the crop, root-relative depth
    uv = (
        np.einsum("bij,bkj->bki", K[:, :2, :2], joints[..., :2] / joints[..., 2:])
        + K[:, None, :2, 2]
    )
    uvz = np.concatenate([uv, joints[..., 2:] - root_depth[:, None, None]], axis=-1)
    for dtype, tol in ((torch.float64, 1e-9), (torch.float32, 0.05)):
        t = torch.as_tensor(uvz, dtype=dtype)
        through_voxels = voxels_to_crop(crop_to_voxels(t, 16.0, 16, 2000.0), 16.0, 16, 2000.0)
        cam = back_project(through_voxels, torch.as_tensor(K), torch.as_tensor(root_depth))
        assert cam.dtype == dtype
        np.testing.assert_allclose(cam.numpy(), joints, atol=tol)


def test_back_projection_is_differentiable():
    uvz = torch.tensor([[[100.0, 90.0, 50.0]]], requires_grad=True)
    K = torch.as_tensor(intrinsics(400, 400, 128, 128))[None]
    back_project(uvz, K, torch.tensor([4000.0])).sum().backward()
    assert uvz.grad is not None and torch.isfinite(uvz.grad).all()
    assert uvz.grad[0, 0, 0] == pytest.approx(4050.0 / 400)  # dX/du = Z / f


def test_model_output_stride_and_channel_layout():
    torch.manual_seed(0)
    model = VolumetricPose(PoseConfig(side=128)).eval()
    with torch.no_grad():
        model.head.weight.zero_()
        model.head.bias.fill_(-30.0)
        J = 17
        model.head.bias[11 * J + 4] = 30.0  # channel c = d * J + j: depth bin 11 of joint 4
        logits = model(torch.zeros(1, 3, 128, 128, dtype=torch.uint8))
    assert logits.shape == (1, 17, 16, 8, 8)  # 128 px / output stride 16 (dilated layer4)
    assert (logits[0, 4, 11] == 30.0).all() and (logits[0, 4, :11] == -30.0).all()
    assert (logits[0, 3] == -30.0).all()
    with torch.no_grad():
        uvz = model.predict_crop(torch.zeros(1, 3, 128, 128, dtype=torch.uint8))
    z = ((11 + 0.5) / 16 - 0.5) * 2000
    torch.testing.assert_close(uvz[0, 4], torch.tensor([64.0, 64.0, z]), atol=1e-3, rtol=0)


# --- MPJPE and the two averages ----------------------------------------------------------------


def test_mpjpe_is_root_aligned_and_averages_all_joints():
    rng = np.random.default_rng(2)
    true = rng.normal(0, 300, (4, 17, 3))
    pred = true + np.array(
        [100.0, -50.0, 20.0]
    )  # a translation only: no error after root alignment
    np.testing.assert_allclose(mpjpe(pred, true), 0, atol=1e-9)
    pred = true.copy()
    pred[:, 5] += [30.0, 40.0, 0.0]  # one joint 50 mm off
    per_joint = mpjpe_per_joint(pred, true)
    assert per_joint.shape == (4, 17)
    np.testing.assert_allclose(per_joint[:, 5], 50.0)
    np.testing.assert_allclose(np.delete(per_joint, 5, axis=1), 0, atol=1e-9)
    np.testing.assert_allclose(mpjpe(pred, true), 50.0 / 17)  # root (error 0) included
    with pytest.raises(ValueError, match="same shape"):
        mpjpe(pred[:, :16], true)


def test_the_two_averaging_conventions():
    table = action_table([10.0, 20.0, 40.0], ["Directions", "Directions", "Walking"])
    assert table.actions == ("Directions", "Walking")
    assert table.means == (15.0, 40.0) and table.counts == (2, 1)
    assert table.mean_all == pytest.approx(70 / 3)  # over poses
    assert table.mean_of_actions == pytest.approx(27.5)  # over action means
    text = format_table({"run": table, "paper": {"Walking": 50.0}})
    lines = text.splitlines()
    assert lines[0].split()[:2] == ["Dir", "Disc"] and lines[0].split()[-2:] == ["Avg", "AvgA"]
    assert lines[1].split() == ["run", "15.0", *["-"] * 11, "40.0", "-", "-", "23.3", "27.5"]
    assert lines[2].split()[0] == "paper" and lines[2].split().count("50.0") == 1
    with pytest.raises(ValueError, match="unknown actions"):
        action_table([1.0], ["Dancing"])


def test_action_names():
    assert action_of("Directions 1") == "Directions"
    assert action_of("TakingPhoto 1") == "Photo" and action_of("Photo") == "Photo"
    assert action_of("WalkingDog") == "WalkDog" and action_of("WalkTogether 1") == "WalkTogether"
    with pytest.raises(ValueError, match=r"unknown Human3\.6M action"):
        action_of("Juggling 1")


# --- frame selection -------------------------------------------------------------------------


def test_adaptive_subsampling_keeps_a_frame_when_some_joint_moved_enough():
    x = np.array([0, 10, 20, 30, 35, 61, 62, 95], float)
    poses = np.zeros((8, 2, 3))
    poses[:, 1, 0] = x  # joint 1 moves along x; joint 0 stays
    np.testing.assert_array_equal(adaptive_subsample(poses, 30.0), [0, 3, 5, 7])
    np.testing.assert_array_equal(adaptive_subsample(poses, 0.0), np.arange(8))
    np.testing.assert_array_equal(adaptive_subsample(np.zeros((5, 17, 3)), 30.0), [0])
    # Motion is measured from the last *kept* frame, so slow drift is kept eventually.
    drift = np.zeros((40, 1, 3))
    drift[:, 0, 2] = np.arange(40) * 4.0
    np.testing.assert_array_equal(adaptive_subsample(drift, 30.0), [0, 8, 16, 24, 32])
    np.testing.assert_array_equal(select_test_frames(130, 64), [0, 64, 128])


# --- cameras ---------------------------------------------------------------------------------


def test_projection_matches_opencv_and_rays_invert_it():
    cam = h36m_like_camera()
    rng = np.random.default_rng(3)
    world = cam.camera_to_world(rng.uniform([-800, -800, 3000], [800, 800, 6000], (20, 3)))
    rvec, _ = cv2.Rodrigues(cam.R)
    ref, _ = cv2.projectPoints(world, rvec, -cam.R @ cam.t, cam.K, cam.dist)
    uv = cam.project(world)
    np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-6)
    rays = cam.pixel_rays(uv)
    cam_pts = cam.world_to_camera(world)
    np.testing.assert_allclose(rays * cam_pts[:, 2:], cam_pts, atol=1e-3)
    np.testing.assert_allclose(cam.camera_to_world(cam.world_to_camera(world)), world)
    small = cam.scaled(0.25, (100.0, 50.0))
    np.testing.assert_allclose(small.project(world), (uv - [100.0, 50.0]) * 0.25, atol=1e-9)


def test_metadata_xml_layout(tmp_path):
    extrinsic = np.zeros((4, 11, 6))
    for c in range(4):
        for s in range(11):
            extrinsic[c, s, 3:] = [100 * c + s, -1.0, 2.0]
    extrinsic[1, 4, :3] = [0.3, -0.2, 0.1]  # camera 55011271, subject S5
    intrinsic = np.zeros((4, 9))
    # camera 54138969 as published by VideoPose3D: f, c, k1 k2 k3, p1 p2
    intrinsic[0] = [
        1145.0494,
        1143.7811,
        512.5415,
        515.4515,
        -0.2071,
        0.2476,
        -0.0031,
        -0.0009,
        -0.0012,
    ]
    intrinsic[1:] = [1000, 1000, 500, 500, 0, 0, 0, 0, 0]
    numbers = " ".join(str(v) for v in np.concatenate([extrinsic.ravel(), intrinsic.ravel()]))
    path = tmp_path / "metadata.xml"
    path.write_text(f"<mocap><w0>[{numbers}]</w0></mocap>")
    table = cams.read_cameras(path)
    assert len(table) == 44
    c = table[("S9", "58860488")]
    np.testing.assert_allclose(c.t, [208.0, -1.0, 2.0])
    np.testing.assert_allclose(c.R, np.eye(3))
    first = table[("S1", "54138969")]
    np.testing.assert_allclose(first.K, intrinsics(1145.0494, 1143.7811, 512.5415, 515.4515))
    np.testing.assert_allclose(first.dist, [-0.2071, 0.2476, -0.0009, -0.0012, -0.0031])
    np.testing.assert_allclose(table[("S5", "55011271")].R, euler_rxyz(0.3, -0.2, 0.1))
    a, b, g = 0.3, -0.2, 0.1  # Rx(a) @ Ry(b) @ Rz(g), written out
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(g), -np.sin(g), 0], [np.sin(g), np.cos(g), 0], [0, 0, 1]])
    np.testing.assert_allclose(euler_rxyz(a, b, g), rx @ ry @ rz)
    path.write_text("<mocap><w0>[1 2 3]</w0></mocap>")
    with pytest.raises(ValueError, match="300 numbers"):
        cams.read_cameras(path)


def test_camera_json_uses_x_cam_equals_r_x_plus_t(tmp_path):
    import json

    R = euler_rxyz(0.4, 0.2, -1.0)
    t = np.array([10.0, -300.0, 5000.0])
    data = {
        "intrinsics": {"54138969": {"calibration_matrix": intrinsics(1100, 1100, 500, 500).tolist(),
                                    "distortion": [0.1, 0, 0, 0, 0]}},
        "extrinsics": {"S1": {"54138969": {"R": R.tolist(), "t": t.reshape(3, 1).tolist()}}},
    }  # fmt: skip
    path = tmp_path / "camera-parameters.json"
    path.write_text(json.dumps(data))
    cam = cams.read_cameras(path)[("S1", "54138969")]
    X = np.array([[120.0, 40.0, 900.0]])
    np.testing.assert_allclose(cam.world_to_camera(X)[0], R @ X[0] + t)
    path.write_text(json.dumps({"intrinsics": {}}))
    with pytest.raises(ValueError, match="camera-parameters JSON"):
        cams.read_cameras(path)
    with pytest.raises(ValueError, match=r"metadata.xml or a .json"):
        cams.read_cameras(tmp_path / "cameras.txt")


# --- virtual-camera crops --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("zoom", "roll", "shift", "flip"),
    [
        (1.0, 0.0, (0.0, 0.0), False),
        (1.2, 17.0, (0.06, -0.04), False),
        (0.8, -25.0, (0.0, 0.05), True),
    ],
)
def test_a_point_lands_on_the_same_crop_pixel_through_the_warp_and_the_crop_intrinsics(
    zoom, roll, shift, flip
):
    cam = h36m_like_camera()
    point = cam.camera_to_world(np.array([[350.0, 420.0, 4200.0]]))
    uv = cam.project(point)[0]
    box = (uv[0] - 60, uv[1] - 160, uv[0] + 70, uv[1] + 120)
    crop = crop_camera(cam, box, 256, 0.8, zoom=zoom, roll=roll, shift=shift, flip=flip)
    assert crop.K[0, 2] == crop.K[1, 2] == 128 and crop.K[0, 0] == crop.K[1, 1]
    assert not crop.distorted and np.allclose(crop.t, cam.t)
    assert np.linalg.det(crop.R) == pytest.approx(-1.0 if flip else 1.0)
    warped = reproject_image(blob_at(uv, (1002, 1000)), cam, crop, (256, 256))
    np.testing.assert_allclose(blob_centroid(warped), crop.project(point)[0], atol=0.02)


def test_crop_geometry_box_fraction_centre_and_flip():
    cam = h36m_like_camera()
    centre = cam.camera_to_world(np.array([[-300.0, 200.0, 5000.0]]))
    u, v = cam.project(centre)[0]
    box = (u - 50, v - 110, u + 50, v + 110)  # taller than wide: the vertical side counts
    crop = crop_camera(cam, box, 200, 0.8)
    ends = cam.pixel_rays(np.array([[u, v - 110], [u, v + 110]])) @ cam.R  # world directions
    p = ends @ crop.R.T
    ends_crop = p[:, :2] / p[:, 2:] * crop.K[0, 0] + 100
    assert np.linalg.norm(ends_crop[1] - ends_crop[0]) == pytest.approx(0.8 * 200)
    ray = cam.pixel_rays(np.array([[u, v]]))[0] @ cam.R
    np.testing.assert_allclose(crop.R[2], ray / np.linalg.norm(ray), atol=1e-12)  # looks at centre
    # The mirrored crop is the plain crop flipped left-right, joints swapped by the permutation.
    image = np.random.default_rng(4).integers(0, 255, (1002, 1000), dtype=np.uint8)
    image = cv2.GaussianBlur(image, (0, 0), 3)
    plain = reproject_image(image, cam, crop, (200, 200)).astype(float)
    mirrored = reproject_image(image, cam, crop_camera(cam, box, 200, 0.8, flip=True), (200, 200))
    assert np.abs(mirrored[:, ::-1] - plain).max() <= 1.0
    joints_world = cam.camera_to_world(np.random.default_rng(5).normal([0, 0, 4500], 300, (17, 3)))
    kp = crop.project(joints_world)
    flipped_cam = crop_camera(cam, box, 200, 0.8, flip=True)
    kp_flip = flipped_cam.project_camera(
        flipped_cam.world_to_camera(joints_world)[flip_permutation()]
    )
    np.testing.assert_allclose(kp_flip[:, 0], 200 - kp[flip_permutation(), 0], atol=1e-9)
    np.testing.assert_allclose(kp_flip[:, 1], kp[flip_permutation(), 1], atol=1e-9)


def test_downscaled_warp_is_antialiased():
    cam = Camera.create(K=intrinsics(2000, 2000, 1000, 1000))
    stripes = np.zeros((2000, 2000), np.float32)
    stripes[:, ::2] = 1.0  # a 1-pixel pattern that aliases if point-sampled
    crop = crop_camera(cam, (500, 500, 1500, 1500), 100, 1.0)  # 10x smaller
    out = reproject_image(stripes, cam, crop, (100, 100))
    assert np.abs(out[10:-10, 10:-10] - 0.5).max() < 0.05


def test_person_box_pads_each_joint_by_its_projected_radius():
    cam = Camera.create(K=intrinsics(500, 500, 320, 240))
    joints = np.array([[0.0, 0.0, 5000.0], [200.0, -400.0, 4000.0], [-100.0, 600.0, 2500.0]])
    box = person_box(joints, cam, pad_mm=100)
    uv = cam.project_camera(joints)
    r = 500 * 100 / joints[:, 2]
    np.testing.assert_allclose(
        box, [min(uv[:, 0] - r), min(uv[:, 1] - r), max(uv[:, 0] + r), max(uv[:, 1] + r)]
    )
    with pytest.raises(ValueError, match="in front"):
        person_box(joints * [1, 1, -1], cam)
    with pytest.raises(ValueError, match="x1 > x0"):
        crop_camera(cam, (10, 10, 5, 20))


def test_pretrained_backbone_weights_load_from_a_torchvision_state_dict(tmp_path):
    import torchvision

    torch.manual_seed(1)
    resnet = torchvision.models.resnet50(weights=None)  # what torchvision's file holds
    path = tmp_path / "resnet50.pth"
    torch.save(resnet.state_dict(), path)
    model = build_model(PoseConfig(side=64), str(path))
    torch.testing.assert_close(model.backbone.layer4[0].conv2.weight, resnet.layer4[0].conv2.weight)
    torch.testing.assert_close(model.backbone.bn1.running_var, resnet.bn1.running_var)
    assert model.backbone.layer4[0].conv2.dilation == (1, 1)  # the dilated stage
    assert model.backbone.layer4[1].conv2.dilation == (2, 2)
    torch.save({"state_dict": {"module." + k: v for k, v in resnet.state_dict().items()}}, path)
    build_model(PoseConfig(side=64), str(path))  # wrapped and prefixed state dicts load too
    torch.save({"conv1.weight": resnet.conv1.weight}, path)
    with pytest.raises(ValueError, match="not a torchvision ResNet-50"):
        build_model(PoseConfig(side=64), str(path))
    with pytest.warns(UserWarning, match="randomly initialised"):
        build_model(PoseConfig(side=64), None)
