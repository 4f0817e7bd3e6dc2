"""Aiming a batch at joints: :func:`occluders.core.aim.targets` and ``Targets.place`` on tensors.

An :class:`~occluders.Aim` is resolved for every sample of a batch at once
(:meth:`BatchTargets.of`): the chosen joints labelled inside each sample's box, and the prior
renormalised over them. :meth:`BatchTargets.place` then moves the centre columns (``"x"``,
``"y"``) of a batched layout's draws onto joints drawn from that prior, plus the jitter, as
:meth:`Targets.place <occluders.core.aim.Targets.place>` does for one person: the same
arithmetic on the same numbers, drawn from a ``torch.Generator`` instead of a numpy one
(``tests/test_parity_aim.py`` feeds both the same numbers). The layouts are then built with
``centred=True``, as the numpy kinds' ``layout_of`` builds an aimed layout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ..core.aim import Aim, check_joint_radius

_BELOW_ONE = math.nextafter(1.0, 0.0)  # the largest uniform a kind's draws may hold


def check_aim(aim: object, keypoints: object, joint_radius: object, region: object) -> None:
    """Check ``occlude_batch``'s ``aim``, ``joint_radius`` and that ``keypoints`` are given.

    Raises
    ------
    TypeError
        If ``aim`` is not an :class:`~occluders.Aim` or None, ``keypoints`` are missing with
        an aim, or ``joint_radius`` is not a number.
    ValueError
        If ``joint_radius`` is not positive and finite, or is given without ``aim`` or with
        ``region``.
    """
    if aim is not None and not isinstance(aim, Aim):
        raise TypeError(f"aim must be an occluders.Aim or None; got {aim!r}")
    if aim is not None and keypoints is None:
        raise TypeError(
            "aim= needs the keypoints: pass keypoints=, a (B, K, 2) or (B, K, 3) tensor or "
            "array of x, y[, visibility] in pixels per sample"
        )
    check_joint_radius(joint_radius, aim, region)


def check_keypoints(keypoints: object, b: int, device: torch.device) -> torch.Tensor:
    """Return ``keypoints`` as a float64 (B, K, D) tensor on ``device`` (never written to).

    Raises
    ------
    TypeError
        If they are not numbers.
    ValueError
        If their shape is not (B, K, 2) or (B, K, 3) (more columns are ignored) for the
        batch's B.
    """
    if isinstance(keypoints, torch.Tensor):
        if keypoints.dtype == torch.bool or keypoints.is_complex():
            raise TypeError(f"keypoints must be real numbers; got dtype {keypoints.dtype}")
        kp = keypoints.detach()
    else:
        try:
            kp = torch.from_numpy(np.asarray(keypoints, dtype=np.float64))
        except (TypeError, ValueError):
            raise TypeError(
                f"keypoints must be numbers, (B, K, 2) or (B, K, 3) x, y[, visibility] in "
                f"pixels; got {type(keypoints).__name__}"
            ) from None
    if kp.ndim != 3 or kp.shape[2] < 2:
        raise ValueError(
            f"keypoints must have shape (B, K, 2) or (B, K, 3): x, y[, visibility] in pixels, "
            f"one row per joint of each sample; got {tuple(kp.shape)}"
        )
    if kp.shape[0] != b:
        raise ValueError(
            f"keypoints must hold one person per image, (B, K, D) with B = {b}; got "
            f"{tuple(kp.shape)}"
        )
    return kp.to(device=device, dtype=torch.float64)


@dataclass(frozen=True)
class BatchTargets:
    """An aim resolved for each sample of a batch: the batched :class:`~occluders.core.aim.Targets`.

    Attributes
    ----------
    indices : torch.Tensor
        (J,) int64: the aim's chosen joints (:attr:`Aim.indices <occluders.Aim.indices>`).
    xy : torch.Tensor
        (B, J, 2) float64: their positions in pixels.
    usable : torch.Tensor
        (B, J) bool: the joints labelled (visibility above 0, finite) inside the sample's box.
    cumulative : torch.Tensor
        (B, J) float64: the prior renormalised over the usable joints and cumulated (1 from
        the last usable joint on), the unusable joints adding nothing.
    aimed : torch.Tensor
        (B,) bool: the samples with a usable joint of positive weight; the others are placed
        over their box.
    jitter : torch.Tensor
        (B,) float64: the standard deviation of a centre's shift, in pixels.
    """

    indices: torch.Tensor
    xy: torch.Tensor
    usable: torch.Tensor
    cumulative: torch.Tensor
    aimed: torch.Tensor
    jitter: torch.Tensor

    @classmethod
    def of(cls, aim: Aim, keypoints: torch.Tensor, boxes: torch.Tensor) -> BatchTargets:
        """Resolve ``aim`` on each sample's ``keypoints`` (B, K, D) in its clipped box (B, 4).

        Raises
        ------
        ValueError
            If the keypoints have fewer rows than the aim's joints need.
        """
        device = boxes.device
        k = keypoints.shape[1]
        top = aim.indices[-1]
        if top >= k:
            bad = [i for i in aim.indices if i >= k]
            raise ValueError(
                f"aim's joints go up to index {top}, but the keypoints have {k} rows "
                f"(joints {', '.join(map(str, bad))} are missing from them)"
            )
        indices = torch.tensor(aim.indices, dtype=torch.int64, device=device)
        rows = keypoints.index_select(1, indices)  # (B, J, D)
        x, y = rows[..., 0], rows[..., 1]
        x0, y0, x1, y1 = (t[:, None] for t in boxes.unbind(1))
        # NaN compares False, so an unlabelled coordinate is missing too.
        usable = (x0 <= x) & (x < x1) & (y0 <= y) & (y < y1)
        if rows.shape[2] >= 3:
            usable &= rows[..., 2] > 0
        weights = torch.tensor(aim.weights, dtype=torch.float64, device=device)
        partial = torch.cumsum(torch.where(usable, weights, 0.0), 1)
        total = partial[:, -1]
        aimed = total > 0
        cumulative = partial / torch.where(aimed, total, 1.0)[:, None]
        # From the last usable joint on, the cumulated prior is 1, as ``targets`` sets it.
        position = torch.arange(len(aim.indices), device=device)
        last = torch.where(usable, position, -1).amax(1, keepdim=True)
        cumulative = torch.where(position >= last, 1.0, cumulative)
        return cls(
            indices=indices,
            xy=rows[..., :2].contiguous(),
            usable=usable,
            cumulative=cumulative.contiguous(),
            aimed=aimed,
            jitter=aim.jitter * (boxes[:, 3] - boxes[:, 1]),
        )

    def select(self, index: torch.Tensor | None) -> BatchTargets:
        """Return the targets of the samples at ``index`` (None: all of them)."""
        if index is None:
            return self
        return BatchTargets(
            self.indices, self.xy[index], self.usable[index], self.cumulative[index],
            self.aimed[index], self.jitter[index],
        )  # fmt: skip

    def numbers(
        self, b: int, n: int, generator: torch.Generator | None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Draw the random numbers of :meth:`place` for ``b`` samples of ``n`` shapes.

        One uniform per shape, against the cumulated prior, then, with a jitter, a standard
        normal pair per shape (``Targets.place`` draws them in this order).
        """
        device = self.cumulative.device
        picks = torch.rand((b, n), generator=generator, device=device, dtype=torch.float64)
        if not bool((self.jitter > 0).any()):
            return picks, None
        normals = torch.randn((b, n, 2), generator=generator, device=device, dtype=torch.float64)
        return picks, normals

    def apply(
        self,
        draws: torch.Tensor,
        columns: tuple[int, int],
        boxes: torch.Tensor,
        picks: torch.Tensor,
        normals: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Return ``draws`` (B, N, K) with each shape's centre on a joint, and each shape's joint.

        The new centre columns are ``(joint + jitter * normal - box origin) / box side``,
        clipped to [0, 1), the joint the first whose cumulated prior exceeds the shape's
        uniform in ``picks``; samples not :attr:`aimed` keep their draws. ``draws`` is not
        modified. The joints are (B, N) int64 joint indices (meaningless where not aimed).
        """
        j = self.cumulative.shape[1]
        k = torch.searchsorted(self.cumulative, picks.contiguous(), right=True).clamp_(max=j - 1)
        bx0, by0, bx1, by1 = (t[:, None] for t in boxes.unbind(1))
        xs = self.xy[..., 0].gather(1, k) - bx0
        ys = self.xy[..., 1].gather(1, k) - by0
        if normals is not None:
            shift = self.jitter[:, None, None] * normals
            xs, ys = xs + shift[..., 0], ys + shift[..., 1]
        on = self.aimed[:, None]
        out = draws.clone()
        out[..., columns[0]] = torch.where(
            on, (xs / (bx1 - bx0)).clamp(0.0, _BELOW_ONE), draws[..., columns[0]]
        )
        out[..., columns[1]] = torch.where(
            on, (ys / (by1 - by0)).clamp(0.0, _BELOW_ONE), draws[..., columns[1]]
        )
        return out, self.indices[k]

    def place(
        self,
        draws: torch.Tensor,
        columns: tuple[int, int],
        boxes: torch.Tensor,
        generator: torch.Generator | None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`numbers`, then :meth:`apply`: the batched ``Targets.place``."""
        picks, normals = self.numbers(draws.shape[0], draws.shape[1], generator)
        return self.apply(draws, columns, boxes, picks, normals)


def joint_regions(
    aim: Aim,
    keypoints: torch.Tensor,
    boxes: torch.Tensor,
    usable: torch.Tensor,
    shape: tuple[int, int],
    radius: float,
) -> torch.Tensor:
    """Return each sample's joints' neighbourhood, (B, H, W) bool, on the boxes' device.

    :meth:`Aim.region <occluders.Aim.region>` of each sample with a usable joint (discs of
    ``radius`` box heights around them, clipped to the box); a sample without one gets its
    whole box, which it is not occluded in (its target is 0). The regions are built on the
    CPU and moved to the boxes' device.
    """
    has = usable.any(1)
    h, w = shape
    out = np.zeros((len(boxes), h, w), np.bool_)
    points = keypoints.cpu().numpy()
    for i, (box, ok) in enumerate(zip(boxes.to(torch.int64).tolist(), has.tolist(), strict=True)):
        if ok:
            out[i] = aim.region((h, w), points[i], tuple(box), radius=radius)
        else:
            x0, y0, x1, y1 = box
            out[i, y0:y1, x0:x1] = True
    return torch.from_numpy(out).to(boxes.device)


__all__ = ["BatchTargets", "check_aim", "check_keypoints", "joint_regions"]
