"""What the framework plug-ins (MMPose, Ultralytics) share: settings, policy and randomness.

Both are transforms of a framework's data pipeline that check the same settings
(:func:`check_settings`), build their occluder from kind names (:class:`PolicyOwner`,
:func:`build_policy`) and draw from one numpy generator per process (:class:`ProcessRng`):
DataLoader workers and distributed ranks each get their own stream, reproducibly, without the
global random states.
"""

from __future__ import annotations

import math
import numbers
import os
import sys
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .core.policy import RandomOcclusion, _kind_names, build_occluder

CHANNEL_ORDERS = ("bgr", "rgb")
"""Values of the plug-ins' ``channel_order`` option."""


def check_settings(
    channel_order: object, occluded_value: object, kind_params: object, seed: object
) -> tuple[float | None, int | np.random.Generator | None]:
    """Check the settings every plug-in takes; return ``occluded_value`` and ``seed`` as stored.

    Raises
    ------
    TypeError, ValueError
        Naming the argument and what it allows.
    """
    if not isinstance(channel_order, str) or channel_order not in CHANNEL_ORDERS:
        raise ValueError(
            f"channel_order must be one of {', '.join(map(repr, CHANNEL_ORDERS))}; "
            f"got {channel_order!r}"
        )
    if occluded_value is not None:
        if isinstance(occluded_value, bool) or not isinstance(occluded_value, numbers.Real):
            raise TypeError(f"occluded_value must be a number or None; got {occluded_value!r}")
        if not math.isfinite(occluded_value):
            raise ValueError(f"occluded_value must be finite; got {occluded_value!r}")
        occluded_value = float(occluded_value)
    if kind_params is not None and not isinstance(kind_params, dict):
        raise TypeError(f"kind_params must be a dict or None; got {kind_params!r}")
    if seed is not None and not isinstance(seed, np.random.Generator):
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
            raise TypeError(
                f"seed must be a non-negative int, a numpy.random.Generator or None; got {seed!r}"
            )
        if seed < 0:
            raise ValueError(f"seed must be a non-negative int; got {seed!r}")
        seed = int(seed)
    return occluded_value, seed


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


class PolicyOwner:
    """The occluder of a plug-in, built from its settings and rebuilt after unpickling.

    Pickling drops the built policy (an objects bank reopens in the worker instead of being
    copied). A subclass's ``__init__`` checks its own options, then calls :meth:`_configure`.
    """

    kind: str | Sequence[str]
    bank: str | None
    fill: Any
    kind_params: Mapping[str, Mapping[str, Any] | None] | None
    degree: Any
    channel_order: str
    seed: int | np.random.Generator | None

    def _configure(
        self,
        kind: str | Sequence[str],
        bank: str | os.PathLike[str] | None,
        fill: Any,
        kind_params: Mapping[str, Mapping[str, Any] | None] | None,
        degree: Any,
        channel_order: str,
        seed: int | np.random.Generator | None,
    ) -> None:
        """Store the shared settings (checked by :func:`check_settings`) and build the policy."""
        listed = isinstance(kind, Sequence) and not isinstance(kind, str)
        self.kind = tuple(kind) if listed else kind
        self.bank = None if bank is None else os.fspath(bank)
        self.fill = fill
        self.kind_params = kind_params
        self.channel_order = channel_order
        self.seed = seed
        self.degree = degree
        self._build()
        self.degree = self._policy.degree  # validated and normalised to (lo, hi)
        self._rng = ProcessRng(seed)

    def _build(self) -> None:
        # Only the policy's degree distribution is used; the plug-in draws its probability.
        self._policy = build_policy(
            self.kind, self.bank, self.fill, self.kind_params, self.degree, self.channel_order
        )

    @property
    def occluder(self) -> Any:
        """The occluder (an :class:`~occluders.Occluder` or :class:`~occluders.Mixture`)."""
        return self._policy.occluder

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("_policy", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._build()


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


__all__ = [
    "CHANNEL_ORDERS",
    "PolicyOwner",
    "ProcessRng",
    "build_policy",
    "check_settings",
    "torch_context",
]
