"""One random stream per ``torch.distributed`` rank, from torch's default generator.

Distributed training usually calls ``torch.manual_seed(seed)`` with the same seed on every rank
and hands each rank its own items. Draws from torch's default generator are then the same on
every rank (and in every rank's DataLoader worker of the same id), so occlusions drawn from it
would be the same position by position on every rank. Where ``torch.distributed`` is
initialised, the transform and :func:`~occluders.torch.occlude_batch` therefore mix the rank
into what they draw from the default generator: each rank has a stream of its own, reproduced
by the same seed, and rank 0 draws exactly what a single process does. A generator passed
explicitly is used as it is.

DataLoader workers started by ``fork`` (Linux's default before Python 3.14) inherit the
process group; those started by ``spawn`` or ``forkserver`` have none, so the transform
carries the rank of the process that pickled it to them.
"""

from __future__ import annotations

import numpy as np
import torch

SEED_HIGH = 2**63 - 1
"""Seeds drawn from torch are in [0, SEED_HIGH): what an int64 holds."""


def distributed_rank(default: int = 0) -> int:
    """Return this process's rank in the default ``torch.distributed`` group, else ``default``."""
    dist = torch.distributed
    if dist.is_available() and dist.is_initialized():
        return int(dist.get_rank())
    return default


def rank_sequence(seed: int, rank: int) -> np.random.SeedSequence:
    """Return the seed sequence of ``rank`` for ``seed``: ``seed`` itself on rank 0."""
    if rank == 0:
        return np.random.SeedSequence(seed)
    return np.random.SeedSequence(seed, spawn_key=(rank,))


def rank_rng(seed: int, rank: int) -> np.random.Generator:
    """Return ``rank``'s numpy generator for a seed drawn from torch's default generator."""
    return np.random.default_rng(rank_sequence(seed, rank))


def rank_generator(device: torch.device) -> torch.Generator | None:
    """Return a generator for this rank on ``device``, or None (the default one) on rank 0.

    Off rank 0, one seed is drawn from ``device``'s default generator and mixed with the rank.
    """
    rank = distributed_rank()
    if rank == 0:
        return None
    seed = int(torch.randint(0, SEED_HIGH, (), device=device, dtype=torch.int64).item())
    state = rank_sequence(seed, rank).generate_state(1, np.uint64)
    generator = torch.Generator(device=device)
    generator.manual_seed(int(state[0]) & SEED_HIGH)
    return generator


__all__ = ["SEED_HIGH", "distributed_rank", "rank_generator", "rank_rng", "rank_sequence"]
