"""Training: Adam on the L1 camera-space loss, resumable, on one device or many (DDP).

Run it with ``python train.py`` (one process) or ``torchrun --nproc_per_node N train.py`` (one
process per GPU, or per CPU process with the gloo backend). ``--batch-size`` is the global batch;
each of the N processes gets ``batch_size / N``. A ``DistributedSampler`` (also used with one
process, so there is one code path) shuffles by ``(seed, epoch)``; items are seeded by
``(seed, epoch, index)`` (:mod:`pose3d.data`), so runs are reproducible and ranks and workers
draw distinct occlusions.

Checkpoints (``OUT/checkpoint.pt``) are written atomically every ``--checkpoint-every`` steps and
at the end of each epoch; a rerun with the same ``OUT`` resumes from the last one, skipping the
batches already seen in that epoch. ``OUT/log.csv`` logs the loss; ``OUT/model.pt`` is written
at the end.
"""

from __future__ import annotations

import contextlib
import csv
import itertools
import math
import os
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, DistributedSampler, Sampler
from tqdm.auto import tqdm

import occluders as occ
from occluders.atomic import atomic_path

from .augment import Augmentation
from .data import set_epoch, training_set, worker_init
from .model import (
    PoseConfig,
    VolumetricPose,
    back_project,
    build_model,
    pose_loss,
    soft_argmax3d,
    voxels_to_crop,
)
from .prepared import Annotations

GEOMETRIC_KINDS = ("circles", "rectangle", "rectangles", "bars")
OCCLUSION_KINDS = ("none", *GEOMETRIC_KINDS, "objects", "mixture")
CHECKPOINT = "checkpoint.pt"
FINAL = "model.pt"
LOG = "log.csv"
RESUME_CHECKED = ("data", "occlusion", "bank", "occlusion_p", "degree", "epochs", "lr", "side",
                  "seed", "pretrained", "augment")  # fmt: skip
"""Options that a resumed run should share with the run it continues (a warning otherwise)."""
LOG_COLUMNS = ("step", "epoch", "loss_m", "lr", "images_per_s", "elapsed_s")


def ensure_objects_kind() -> None:
    """Make sure the objects kind is registered (importing it), or say it is missing.

    Raises
    ------
    ValueError
        If this version of :mod:`occluders` has no objects kind.
    """
    with contextlib.suppress(ImportError):
        import occluders.kinds.objects  # noqa: F401  (registers the kind)
    if "objects" not in occ.kind_names():
        raise ValueError(
            "this version of occluders has no 'objects' kind; choose another occlusion kind"
        )


def objects_occluder(bank: str | os.PathLike[str], split: str) -> occ.Occluder:
    """The objects kind over one split of a segment bank (``"train"`` or ``"test"``).

    Raises
    ------
    ValueError
        If this version of :mod:`occluders` has no objects kind or the bank has no such split.
    """
    ensure_objects_kind()
    from occluders.bank import SegmentBank

    return occ.make_occluder("objects", bank=SegmentBank(bank, split=split))


def occluder_for(kind: str, bank: str | None, split: str) -> occ.Occluder | occ.Mixture | None:
    """Build the occluder of a kind name (see :data:`OCCLUSION_KINDS`); None for ``"none"``.

    ``"mixture"`` mixes the geometric kinds, plus objects when a bank is given. Objects come from
    the bank's ``split``: ``"train"`` for training, ``"test"`` for testing.
    """
    if kind not in OCCLUSION_KINDS:
        raise ValueError(
            f"occlusion kind must be one of {', '.join(OCCLUSION_KINDS)}; got {kind!r}"
        )
    if kind == "none":
        return None
    if kind == "objects":
        if bank is None:
            raise ValueError("the objects kind needs --bank PATH (a segment bank directory)")
        return objects_occluder(bank, split)
    if kind == "mixture":
        parts: list[Any] = [occ.make_occluder(k) for k in GEOMETRIC_KINDS]
        if bank is not None:
            parts.append(objects_occluder(bank, split))
        return occ.Mixture(parts)
    return occ.make_occluder(kind)


@dataclass
class TrainOptions:
    """Options of a training run (the command line of ``train.py``)."""

    data: str
    out: str
    occlusion: str = "none"
    bank: str | None = None
    occlusion_p: float = 0.5
    degree: tuple[float, float] = (0.0, 0.7)
    epochs: int = 40
    batch_size: int = 64
    lr: float = 1e-4
    side: int = 256
    workers: int = 4
    seed: int = 0
    pretrained: str | None = None
    device: str = "auto"
    amp: str = "auto"
    channels_last: str = "auto"
    augment: bool = True
    checkpoint_every: int = 1000
    log_every: int = 20
    max_steps: int | None = None
    progress: bool = True
    subjects: Sequence[str] | None = field(default=None)

    def __post_init__(self) -> None:
        if self.occlusion not in OCCLUSION_KINDS:
            raise ValueError(f"occlusion must be one of {', '.join(OCCLUSION_KINDS)}")
        if self.amp not in ("auto", "off", "bf16", "fp16"):
            raise ValueError(f"amp must be auto, off, bf16 or fp16; got {self.amp!r}")
        if self.channels_last not in ("auto", "on", "off"):
            raise ValueError(f"channels_last must be auto, on or off; got {self.channels_last!r}")
        for name in ("epochs", "batch_size", "side", "checkpoint_every", "log_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1; got {getattr(self, name)}")
        self.degree = tuple(self.degree)  # type: ignore[assignment]


class SkipSampler(Sampler):
    """Iterate another sampler, leaving out its first ``skip`` indices (to resume an epoch)."""

    def __init__(self, sampler: Sampler, skip: int = 0) -> None:
        self.sampler, self.skip = sampler, int(skip)

    def __iter__(self) -> Iterator[int]:
        return itertools.islice(iter(self.sampler), self.skip, None)

    def __len__(self) -> int:
        return max(0, len(self.sampler) - self.skip)  # type: ignore[arg-type]


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """``"auto"``: the local GPU when there is one, else the CPU."""
    if name == "auto":
        name = f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu"
    try:
        device = torch.device(name)
    except RuntimeError:
        raise ValueError(f"unknown device {name!r}; use auto, cpu, cuda or cuda:N") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {name!r} asked for, but PyTorch sees no CUDA GPU here")
    return device


def amp_dtype(mode: str, device: torch.device) -> torch.dtype | None:
    """The autocast dtype for ``--amp`` (auto: bf16 on a GPU that has it, else off)."""
    if mode == "off":
        return None
    if mode == "bf16":
        return torch.bfloat16
    if mode == "fp16":
        return torch.float16
    if device.type == "cuda" and torch.cuda.is_bf16_supported():
        return torch.bfloat16
    if device.type == "cuda":
        return torch.float16
    return None


def to_device(batch: dict[str, Any], device: torch.device, channels_last: bool) -> dict[str, Any]:
    """Move a collated batch to ``device``; images become ``(B, 3, S, S)`` uint8."""
    out = {k: v.to(device, non_blocking=True) for k, v in batch.items() if torch.is_tensor(v)}
    images = out["image"].permute(0, 3, 1, 2)  # NHWC storage = channels_last NCHW
    out["image"] = images if channels_last else images.contiguous()
    return out


def forward_loss(
    model: torch.nn.Module, config: PoseConfig, batch: dict[str, Any], dtype: torch.dtype | None
) -> torch.Tensor:
    """The L1 camera-space loss (metres) of a batch already on the device."""
    images = batch["image"]
    ctx = torch.autocast(images.device.type, dtype=dtype) if dtype else contextlib.nullcontext()
    with ctx:
        logits = model(images)
    stride = images.shape[-1] / logits.shape[-1]
    uvz = voxels_to_crop(soft_argmax3d(logits), stride, config.depth_bins, config.depth_range_mm)
    pred = back_project(uvz, batch["K"], batch["root_depth"])
    return pose_loss(pred, batch["joints"])


def _read_log(path: Path, upto: int) -> list[list[str]]:
    if not path.exists():
        return []
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))[1:]
    return [r for r in rows if r and int(r[0]) <= upto]


def _rewrite_log(path: Path, rows: list[list[str]]) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(LOG_COLUMNS)
        w.writerows(rows)


def _save(obj: dict[str, Any], path: Path) -> None:
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def train(options: TrainOptions) -> dict[str, Any]:
    """Train the pose model; see the module docstring. Returns a summary dict (rank 0)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    device = resolve_device(options.device, local_rank)
    distributed = world > 1
    if distributed:
        backend = "nccl" if device.type == "cuda" else "gloo"
        if device.type == "cuda":
            torch.cuda.set_device(device)
        dist.init_process_group(backend)
    try:
        return _train(options, rank, world, device)
    finally:
        if distributed:
            dist.destroy_process_group()


def _train(options: TrainOptions, rank: int, world: int, device: torch.device) -> dict[str, Any]:
    out = Path(options.out)
    main = rank == 0
    if main:
        out.mkdir(parents=True, exist_ok=True)
    if options.batch_size % world:
        raise ValueError(
            f"--batch-size {options.batch_size} must be divisible by {world} processes"
        )
    per_rank = options.batch_size // world
    torch.manual_seed(options.seed)  # the head's and backbone's initial weights
    annotations = Annotations(options.data, split="train", subjects=options.subjects)
    if len(annotations) < options.batch_size:
        raise ValueError(
            f"{len(annotations)} training examples in {options.data}: fewer than one batch "
            f"({options.batch_size})"
        )
    occluder = occluder_for(options.occlusion, options.bank, "train")
    policy = (
        None
        if occluder is None
        else occ.RandomOcclusion(occluder, degree=options.degree, p=options.occlusion_p)
    )
    augmentation = Augmentation() if options.augment else None
    dataset = training_set(annotations, options.side, augmentation, policy, options.seed)
    sampler = DistributedSampler(
        dataset, num_replicas=world, rank=rank, shuffle=True, seed=options.seed, drop_last=True
    )
    steps_per_epoch = len(sampler) // per_rank
    config = PoseConfig(side=options.side)
    if main or options.pretrained is not None:
        model = build_model(config, options.pretrained)
    else:
        model = VolumetricPose(config)  # the random-init warning is printed once, by rank 0
    channels_last = options.channels_last == "on" or (
        options.channels_last == "auto" and device.type == "cuda"
    )
    model = model.to(device)
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
    dtype = amp_dtype(options.amp, device)
    optimizer = torch.optim.Adam(model.parameters(), lr=options.lr)
    scaler = torch.amp.GradScaler(device.type, enabled=dtype == torch.float16)

    epoch, step_in_epoch, global_step = 0, 0, 0
    ckpt_path = out / CHECKPOINT
    if ckpt_path.exists():
        ckpt = torch.load(ckpt_path, map_location=device, weights_only=False)
        if ckpt["world_size"] != world or ckpt["per_rank_batch"] != per_rank:
            raise ValueError(
                f"{ckpt_path} was written by {ckpt['world_size']} processes with batch "
                f"{ckpt['per_rank_batch']} each; resume with the same setup"
            )
        changed = [
            k
            for k in RESUME_CHECKED
            if ckpt["options"].get(k) != asdict(options).get(k)
            and not (k == "degree" and tuple(ckpt["options"][k]) == tuple(options.degree))
        ]
        if changed and main:
            print(f"warning: resuming {ckpt_path} with other settings for {', '.join(changed)}",
                  file=sys.stderr)  # fmt: skip
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        scaler.load_state_dict(ckpt["scaler"])
        epoch, step_in_epoch, global_step = ckpt["epoch"], ckpt["step_in_epoch"], ckpt["step"]
        if main:
            print(f"resuming from {ckpt_path}: epoch {epoch}, step {global_step}", file=sys.stderr)
    log_path = out / LOG
    if main:
        _rewrite_log(log_path, _read_log(log_path, global_step))
    net: torch.nn.Module = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None
        )

    def checkpoint(e: int, k: int) -> None:
        if main:
            _save(
                {
                    "model": model.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "scaler": scaler.state_dict(),
                    "epoch": e,
                    "step_in_epoch": k,
                    "step": global_step,
                    "config": config.as_dict(),
                    "options": asdict(options),
                    "world_size": world,
                    "per_rank_batch": per_rank,
                },
                ckpt_path,
            )

    start = time.perf_counter()
    loss_sum, loss_count = torch.zeros((), device=device), 0
    first_loss = last_loss = math.nan
    stop = False
    net.train()
    while epoch < options.epochs and not stop:
        sampler.set_epoch(epoch)
        set_epoch(dataset, epoch)
        loader = DataLoader(
            dataset,
            batch_size=per_rank,
            sampler=SkipSampler(sampler, step_in_epoch * per_rank),
            num_workers=options.workers,
            worker_init_fn=worker_init,
            generator=torch.Generator().manual_seed(options.seed + epoch),
            drop_last=True,
            pin_memory=device.type == "cuda",
            persistent_workers=False,
        )
        bar = tqdm(
            total=steps_per_epoch,
            initial=step_in_epoch,
            desc=f"epoch {epoch + 1}",
            unit="step",
            disable=not (main and options.progress),
        )
        tick = time.perf_counter()
        with bar:
            for batch in loader:
                batch = to_device(batch, device, channels_last)
                loss = forward_loss(net, config, batch, dtype)
                optimizer.zero_grad(set_to_none=True)
                scaler.scale(loss).backward()
                scaler.step(optimizer)
                scaler.update()
                global_step += 1
                step_in_epoch += 1
                loss_sum += loss.detach()  # no host sync per step
                loss_count += 1
                bar.update()
                if global_step % options.log_every == 0 or step_in_epoch == steps_per_epoch:
                    mean = loss_sum / loss_count
                    if world > 1:
                        dist.all_reduce(mean)
                        mean /= world
                    now = time.perf_counter()
                    rate = loss_count * options.batch_size / max(now - tick, 1e-9)
                    tick = now
                    last_loss = float(mean)
                    if math.isnan(first_loss):
                        first_loss = last_loss
                    loss_sum, loss_count = torch.zeros((), device=device), 0
                    if main:
                        with open(log_path, "a", newline="", encoding="utf-8") as f:
                            csv.writer(f).writerow(
                                [
                                    global_step,
                                    epoch,
                                    repr(last_loss),
                                    options.lr,
                                    f"{rate:.2f}",
                                    f"{now - start:.1f}",
                                ]
                            )
                        bar.set_postfix(loss=f"{last_loss:.4f}")
                if global_step % options.checkpoint_every == 0:
                    checkpoint(epoch, step_in_epoch)
                if options.max_steps is not None and global_step >= options.max_steps:
                    stop = True
                    break
        if not stop:
            epoch, step_in_epoch = epoch + 1, 0
        checkpoint(epoch, step_in_epoch)
    if main:
        _save(
            {"model": model.state_dict(), "config": config.as_dict(), "options": asdict(options)},
            out / FINAL,
        )
    return {
        "steps": global_step,
        "epoch": epoch,
        "first_loss": first_loss,
        "last_loss": last_loss,
        "world_size": world,
        "rank": rank,
    }


def load_model(path: str | os.PathLike[str], device: torch.device | str = "cpu") -> VolumetricPose:
    """Load a model from ``model.pt`` or ``checkpoint.pt`` written by :func:`train`."""
    obj = torch.load(path, map_location=device, weights_only=False)
    if not isinstance(obj, dict) or "model" not in obj or "config" not in obj:
        raise ValueError(f"{path} is not a pose3d checkpoint (needs 'model' and 'config')")
    model = VolumetricPose(PoseConfig(**obj["config"]))
    model.load_state_dict(obj["model"])
    return model.to(device).eval()
