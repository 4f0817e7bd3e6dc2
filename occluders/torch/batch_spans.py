"""Row spans: the union of a few column intervals per row, for many rows at once.

A batched layout describes its shapes on a set of rows as *spans*, per shape and row the
half-open column range ``[lo, hi)`` it covers (:mod:`occluders.torch.batch_layouts`). The
coverage of a row is the length of the union of its spans; these functions compute it for
every row of every sample with elementwise operations only, so it runs the same way on a CPU
and a GPU.
"""

from __future__ import annotations

import functools

import torch

NETWORK_MAX = 16
"""Largest shape count whose spans are sorted by a sorting network (above it, ``torch.sort``)."""


@functools.cache
def sorting_network(n: int) -> tuple[tuple[int, int], ...]:
    """Return the compare-exchange pairs ``(i, j)``, ``i < j``, that sort ``n`` values.

    Batcher's odd-even merge sort for the next power of two, less the comparators that touch
    the padding above ``n`` (padding with +inf, they would never exchange). Each pair puts the
    smaller value at ``i``. On short rows of values this is several times faster than
    ``torch.sort``: a handful of elementwise minima and maxima over whole slices.
    """
    size = 1 << max(n - 1, 0).bit_length()
    pairs = []
    p = 1
    while p < size:
        k = p
        while k >= 1:
            for j in range(k % p, size - k, 2 * k):
                for i in range(min(k, size - j - k)):
                    if (i + j) // (2 * p) == (i + j + k) // (2 * p) and i + j + k < n:
                        pairs.append((i + j, i + j + k))
            k //= 2
        p *= 2
    return tuple(pairs)


def network_sort(values: torch.Tensor) -> torch.Tensor:
    """Return ``values`` (N, ...) sorted along dim 0 by :func:`sorting_network`."""
    v = list(values.unbind(0))
    for i, j in sorting_network(values.shape[0]):
        v[i], v[j] = torch.minimum(v[i], v[j]), torch.maximum(v[i], v[j])
    return torch.stack(v)


def sort_shapes(values: torch.Tensor) -> torch.Tensor:
    """Return ``values`` (N, ...) sorted along dim 0.

    By the sorting network, except for more than :data:`NETWORK_MAX` shapes or for small
    tensors: there one ``torch.sort`` costs less than the network's two operations per
    comparator (on a CPU, about 250 elements sort in the time of one operation's overhead).
    """
    n = values.shape[0]
    pairs = len(sorting_network(n)) if n <= NETWORK_MAX else 0
    if pairs == 0 or values.numel() <= 250 * pairs:
        return values.sort(0).values
    return network_sort(values)


def row_unions(lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Return (B, R): the length of the union of each row's spans.

    ``lo, hi`` are (N, B, R) spans (shape, sample, row) with ``lo <= hi``, empty ones with
    ``lo == hi``. With the starts and the ends each sorted on its own, ``L_1 <= ... <= L_N``
    and ``H_1 <= ... <= H_N``, a row's union is ``H_N - L_1`` less the gaps
    ``L_(k+1) - H_k`` that are positive: a point is covered exactly where more starts than
    ends lie at or before it, and ``L_(k+1) > H_k`` is where the count of both is ``k``. No
    start needs to stay paired with its end, so the two sorts are independent, and no gather
    or running maximum is needed.
    """
    if lo.shape[0] == 1:
        return (hi - lo)[0]
    both = sort_shapes(torch.stack([lo, hi], 1))  # (N, 2, B, R): one network for both
    gaps = (both[1:, 0] - both[:-1, 1]).clamp_(min=0.0).sum(0)
    return both[-1, 1] - both[0, 0] - gaps


def union_length(lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Return (B,) float64: the total over all rows of :func:`row_unions`."""
    return row_unions(lo, hi).sum(1, dtype=torch.float64)
