"""keypoints_occluded on a batch of masks: keypoints[b] are looked up in mask[b]."""

from __future__ import annotations

import numpy as np
import pytest

from occluders.core.occlusion import keypoints_occluded


def _masks():
    masks = np.zeros((3, 20, 30), np.bool_)
    masks[0, :10, :15] = True  # sample 0: top-left quarter
    masks[1, 10:, 15:] = True  # sample 1: bottom-right quarter
    return masks  # sample 2: nothing


KP = np.array([[2.5, 3.5], [20.0, 15.0], [14.99, 9.99], [15.0, 10.0], [np.nan, 1.0], [31, 1]])


def test_each_sample_s_keypoints_are_looked_up_in_its_own_mask():
    masks = _masks()
    kp = np.stack([KP, KP, KP])
    flags = keypoints_occluded(masks, kp)
    assert flags.shape == (3, 6) and flags.dtype == np.bool_
    assert flags.tolist() == [
        [True, False, True, False, False, False],
        [False, True, False, True, False, False],
        [False] * 6,
    ]
    for b in range(3):  # the same as one mask at a time
        assert (flags[b] == keypoints_occluded(masks[b], kp[b])).all()


def test_batched_masks_with_persons_and_extra_columns():
    masks = _masks().view(np.uint8)
    kp = np.concatenate([np.stack([KP, KP, KP]), np.full((3, 6, 1), 2.0)], axis=-1)
    kp = np.stack([kp, kp[:, ::-1]], axis=1)  # (B, persons, K, 3)
    flags = keypoints_occluded(masks, kp)
    assert flags.shape == (3, 2, 6)
    assert (flags[:, 1] == flags[:, 0, ::-1]).all()
    assert keypoints_occluded(masks, np.zeros((3, 0, 2))).shape == (3, 0)


@pytest.mark.parametrize("bad", [np.zeros((2, 6, 2)), np.zeros((6, 2)), np.zeros((3, 2))])
def test_batch_size_must_match(bad):
    message = r"or \(B, H, W\) with keypoints \(B, \.\.\., K, D\); got a batch of 3 masks"
    with pytest.raises(ValueError, match=message):
        keypoints_occluded(_masks(), bad)


def test_mask_must_be_2d_or_3d():
    with pytest.raises(ValueError, match=r"mask must have shape \(H, W\) or \(B, H, W\)"):
        keypoints_occluded(np.zeros((1, 2, 20, 30), np.bool_), np.zeros((1, 2, 5, 2)))
