"""What the framework plug-ins (MMPose, Ultralytics) share: their policy and their randomness.

Both are transforms of a framework's data pipeline that build their occluder from kind names
(:func:`build_policy`) and draw from one numpy generator per process (:class:`ProcessRng`):
DataLoader workers and distributed ranks each get their own stream, reproducibly, without the
global random states.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .policy import RandomOcclusion, _kind_names, build_occluder


def build_policy(
    kind: str | Sequence[str],
    bank: str | None,
    fill: Any,
    kind_params: Mapping[str, Mapping[str, Any] | None] | None,
    degree: Any,
    channel_order: str,
) -> RandomOcclusion:
    """Return the policy of a plug-in: its occluder and degree distribution (``p`` is 1).

    The objects kind gets ``bgr=True`` for a ``"bgr"`` pipeline unless ``kind_params`` says
    otherwise. The plug-in draws its own probability.
    """
    params = {k: dict(v or {}) for k, v in (kind_params or {}).items()}
    names = _kind_names(kind)
    if "objects" in names or (names == ("mixture",) and bank is not None):
        params.setdefault("objects", {}).setdefault("bgr", channel_order == "bgr")
    occluder = build_occluder(kind, bank, fill, params or None)
    return RandomOcclusion(occluder, degree=degree, p=1.0)


def torch_context() -> tuple[int, int, int | None]:
    """Return (DataLoader worker id, distributed rank, torch's initial seed) where torch is loaded.

    torch is never imported here: without it in ``sys.modules`` this is ``(0, rank, None)``.
    The rank is ``torch.distributed``'s where a process group is initialised, else the ``RANK``
    environment variable that launchers set (0 without it).
    """
    try:
        rank = int(os.environ.get("RANK", "0"))
    except ValueError:
        rank = 0
    torch = sys.modules.get("torch")
    if torch is None:
        return 0, rank, None
    data = sys.modules.get("torch.utils.data")
    info = None if data is None else data.get_worker_info()
    dist = sys.modules.get("torch.distributed")
    if dist is not None and dist.is_available() and dist.is_initialized():
        rank = int(dist.get_rank())
    return (0 if info is None else int(info.id)), max(rank, 0), int(torch.initial_seed())


class ProcessRng:
    """One numpy generator per process, made on first use (and again after a fork).

    Parameters
    ----------
    seed : int, numpy.random.Generator or None
        An int: each process's stream is ``SeedSequence(seed, spawn_key=(rank, worker))``, so
        every DataLoader worker and distributed rank draws its own, reproducibly. A Generator:
        used as it is, in every process it is copied to. None: torch's initial seed where torch
        is loaded (the DataLoader gives each worker its own, from ``torch.manual_seed`` and the
        trainer's seed), mixed with the rank; else fresh entropy from the OS.
    """

    def __init__(self, seed: int | np.random.Generator | None) -> None:
        self.seed = seed
        self._rng: np.random.Generator | None = (
            seed if isinstance(seed, np.random.Generator) else None
        )
        self._pid = os.getpid()

    def __call__(self) -> np.random.Generator:
        """Return this process's generator."""
        if isinstance(self.seed, np.random.Generator):
            return self.seed
        pid = os.getpid()
        if self._rng is None or self._pid != pid:
            worker, rank, torch_seed = torch_context()
            if self.seed is not None:
                sequence = np.random.SeedSequence(self.seed, spawn_key=(rank, worker))
            elif torch_seed is not None:
                # Each DataLoader worker has its own torch seed already (base seed + worker id).
                sequence = np.random.SeedSequence(torch_seed, spawn_key=(rank,))
            else:
                sequence = np.random.SeedSequence()
            self._rng, self._pid = np.random.default_rng(sequence), pid
        return self._rng

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        if not isinstance(self.seed, np.random.Generator):
            state["_rng"] = None  # each process derives its own generator
        return state


__all__ = ["ProcessRng", "build_policy", "torch_context"]
