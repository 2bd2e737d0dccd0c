"""The training loop of Co-Win (§3.4, §4.1): data -> model -> set loss -> AdamW, with validation.

One optimiser step takes ``accumulate`` micro-batches of ``batch_size`` samples per process. A
step whose loss or gradients are not finite (on any rank) is skipped and counted; the schedule
moves on regardless, so a resumed run and an uninterrupted one stay in step. Rank 0 alone logs,
validates (the real post-processing and metrics, `cowin.inference.evaluate`) and writes checkpoints;
``last.pt`` every ``checkpoint_every`` steps and at the end, ``best.pt`` whenever the validation
metric ``best_metric`` improves. A wall-clock budget stops the run cleanly with a checkpoint.
A new run may start from another checkpoint's weights (`init_from`, ``cowin train --init``): the
optimiser, schedule and step start afresh.
"""

import json
import math
import os
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import nullcontext
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset

from cowin import checkpoint as ckpt
from cowin.config import to_plain
from cowin.data.collate import TrainBatch, collate
from cowin.data.dataset import build_dataset
from cowin.errors import CowinError
from cowin.experiment import ExperimentConfig
from cowin.inference.evaluate import first_frames, predict_and_score
from cowin.losses.criterion import SetCriterion
from cowin.model import bev_grid, build_model
from cowin.runtime import (
    autocast,
    compile_parts,
    default_threads,
    resolve_device,
    resolve_precision,
    run_line,
    use_threads,
)
from cowin.train.distributed import (
    World,
    all_reduce_sum,
    any_rank,
    barrier,
    close_world,
    join_world,
    world_from_env,
)
from cowin.train.logger import RunLogger, comparison_picture
from cowin.train.optim import build_optimizer, build_scheduler
from cowin.train.run_dir import BEST, LAST, prepare_run_dir
from cowin.train.sampler import ResumableSampler


@dataclass
class TrainState:
    """What a checkpoint must restore besides the weights and the optimiser."""

    step: int = 0  # optimiser steps taken (skipped ones included)
    skipped_steps: int = 0
    best_value: float = -math.inf
    best_step: int = -1
    seconds: float = 0.0  # wall time spent training, over all sessions of the run
    init: str = ""  # the checkpoint whose weights the run started from (--init), if any


@dataclass
class FitResult:
    state: TrainState
    stopped_by_budget: bool
    final_metrics: dict[str, float] = field(default_factory=dict)


class BatchStream:
    """Micro-batches forever, epoch after epoch, starting at global micro-batch ``start``."""

    def __init__(self, dataset: Dataset, cfg: ExperimentConfig, world: World, start: int) -> None:
        self.dataset, self.cfg = dataset, cfg
        self.sampler = ResumableSampler(
            dataset, rank=world.rank, size=world.size, seed=cfg.train.seed
        )
        self.per_epoch = self.sampler.num_samples // cfg.train.batch_size
        if self.per_epoch < 1:
            raise CowinError(
                f"the training split has {len(dataset)} samples: too few for batches of "
                f"{cfg.train.batch_size} on {world.size} process(es)"
            )
        self.epoch, position = divmod(start, self.per_epoch)
        self.batches = self._epoch_batches(position * cfg.train.batch_size)

    def _epoch_batches(self, skip: int) -> Iterator[TrainBatch]:
        self.sampler.start_at(self.epoch, skip)
        if hasattr(self.dataset, "set_epoch"):  # augmentation seeded by (seed, epoch, index)
            self.dataset.set_epoch(self.epoch)
        loader = DataLoader(
            self.dataset,
            batch_size=self.cfg.train.batch_size,
            sampler=self.sampler,
            drop_last=True,
            collate_fn=collate,
            num_workers=self.cfg.data.num_workers,
            generator=_generator(self.cfg.train.seed + self.epoch),
            worker_init_fn=partial(_start_worker, self.cfg.data.worker_nice),
        )
        return iter(loader)

    def next(self) -> TrainBatch:
        try:
            return next(self.batches)
        except StopIteration:
            self.epoch += 1
            self.batches = self._epoch_batches(0)
            return next(self.batches)


def _start_worker(nice: int, worker_id: int) -> None:
    """A loader worker's start: one thread for numpy's BLAS too (torch's loader sets torch's),
    and ``nice`` more niceness (the same batches, cast on idle cycles)."""
    use_threads(1)
    if nice:
        os.nice(nice)


def _generator(seed: int) -> torch.Generator:
    """A loader's own generator: creating an iterator must not draw from torch's global RNG,
    which the loss's point sampling uses (a resumed run would drift from an uninterrupted one)."""
    return torch.Generator().manual_seed(seed)


def count_masks(batches: list[TrainBatch], world: World, device: torch.device) -> float:
    """Mask2Former's normaliser: target masks per micro-batch and process, >= 1.

    Counted over all micro-batches of the step and all ranks, then divided by their number, so
    that ``accumulate`` micro-batches on one process and as many processes with one each give the
    same gradients as one batch of the same global size.
    """
    local = torch.tensor(
        float(sum(t.num_instances for batch in batches for t in batch.targets)), device=device
    )
    return max(float(all_reduce_sum(local, world).item()) / (world.size * len(batches)), 1.0)


class Trainer:
    """Builds everything a run needs from its config and steps it."""

    def __init__(
        self,
        cfg: ExperimentConfig,
        run_dir: Path,
        world: World,
        device: torch.device,
        compile: Sequence[str] = (),
        init: ckpt.InitWeights | None = None,
    ):
        self.cfg, self.run_dir, self.world, self.device = cfg, run_dir, world, device
        self.precision = resolve_precision(cfg.train.precision, device)
        use_threads(cfg.train.threads or default_threads(world.local_size))
        torch.manual_seed(cfg.train.seed)  # the same initial weights on every rank
        self.grid = bev_grid(cfg.model)
        self.model = build_model(cfg.model)
        if init is not None:  # checked by init_from: every tensor fits, the rest stays fresh
            self.model.load_state_dict(init.state, strict=False)
        self.model = self.model.to(device)
        compile_parts(self.model, compile, device)  # in place: the state dict's names stay
        self.criterion = SetCriterion(cfg.loss, cfg.model.num_classes)
        self.optimizer = build_optimizer(self.model, cfg.train)
        self.scheduler = build_scheduler(self.optimizer, cfg.train)
        self.state = TrainState(init="" if init is None else str(init.path))
        self.train_set = self._dataset("train")
        self.val_set = self._dataset("val") if world.is_main else None
        self.logger = RunLogger(run_dir, enabled=world.is_main)
        self.network: nn.Module = self.model
        if world.distributed:
            ids = [device.index] if device.type == "cuda" else None
            self.network = DistributedDataParallel(self.model, device_ids=ids)

    def _dataset(self, split: str) -> Dataset:
        cfg = self.cfg
        dataset = build_dataset(
            cfg.data,
            cfg.targets,
            cfg.augment,
            cfg.model.grid.roi,
            self.grid,
            split,
            seed=cfg.train.seed,
        )
        if split == "val":
            dataset = first_frames(dataset, cfg.data.val_frames)
        return dataset

    def describe(self) -> str:
        """The run in one line: how it uses the machine, then what it trains on, for how long."""
        cfg, data = self.cfg, self.cfg.data
        source = "the synthetic world" if data.format == "synthetic" else f"{data.root}"
        processes = f", {self.world.size} processes" if self.world.distributed else ""
        return (
            f"{run_line('train', self.device, self.precision, cfg.train.precision)}{processes}; "
            f"{len(self.train_set)} training samples from {source}, steps {self.state.step}"
            f"/{cfg.train.steps}, batch {cfg.train.batch_size}x{cfg.train.accumulate}, "
            f"seed {cfg.train.seed}; run folder {self.run_dir}"
        )

    # -- checkpoints ------------------------------------------------------------------------

    def checkpoint_payload(self) -> dict:
        return {
            "format": ckpt.FORMAT,
            "config": to_plain(self.cfg),
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "rng": ckpt.rng_state(),
            "step": self.state.step,
            "state": vars(self.state).copy(),
        }

    def save(self, name: str) -> None:
        if self.world.is_main:
            ckpt.atomic_save(self.checkpoint_payload(), self.run_dir / name)

    def restore(self, path: Path) -> None:
        payload = ckpt.load_checkpoint(path)
        self.model.load_state_dict(payload["model"])
        self.optimizer.load_state_dict(payload["optimizer"])
        self.scheduler.load_state_dict(payload["scheduler"])
        ckpt.set_rng_state(payload["rng"])
        self.state = TrainState(**payload["state"])

    # -- one step ---------------------------------------------------------------------------

    def micro_step(
        self, batch: TrainBatch, num_masks: float, last: bool
    ) -> dict[str, torch.Tensor]:
        """Forward, loss and backward of one micro-batch (no gradient sync until the last)."""
        batch = batch.to(self.device)
        sync = last or not isinstance(self.network, DistributedDataParallel)
        with nullcontext() if sync else self.network.no_sync():
            with autocast(self.device, self.precision):
                preds = self.network(batch.points, batch.targets)  # targets: denoising
            terms = self.criterion(preds, batch.targets, num_masks=num_masks)
            total = sum(terms.values())
            (total / self.cfg.train.accumulate).backward()
        return {"loss": total.detach(), **{k: v.detach() for k, v in terms.items()}}

    def optimiser_step(self, stream: BatchStream) -> tuple[dict[str, float], bool]:
        """One optimiser step; returns the averaged loss terms and whether it was skipped."""
        accumulate = self.cfg.train.accumulate
        batches = [stream.next() for _ in range(accumulate)]
        num_masks = count_masks(batches, self.world, self.device)
        sums: dict[str, torch.Tensor] = {}
        for k, batch in enumerate(batches):
            for name, value in self.micro_step(batch, num_masks, k + 1 == accumulate).items():
                sums[name] = sums.get(name, 0.0) + value / accumulate
        grad_norm = self._grad_norm()
        bad = not (torch.isfinite(sums["loss"]) and math.isfinite(grad_norm))
        skipped = any_rank(bad, self.world, self.device)
        if skipped:
            self.state.skipped_steps += 1
        else:
            self.optimizer.step()
        self.optimizer.zero_grad(set_to_none=True)
        with warnings.catch_warnings():  # a skipped first step: the schedule moves on regardless
            warnings.filterwarnings("ignore", "Detected call of `lr_scheduler.step", UserWarning)
            self.scheduler.step()
        self.state.step += 1
        values = {name: float(value) for name, value in sums.items()}
        return values | {"grad_norm": grad_norm}, skipped

    def _grad_norm(self) -> float:
        """Total gradient norm (after clipping to ``clip_grad_norm`` when set)."""
        params = [p for p in self.model.parameters() if p.grad is not None]
        if not params:
            return 0.0
        limit = self.cfg.train.clip_grad_norm or math.inf
        return float(torch.nn.utils.clip_grad_norm_(params, limit, error_if_nonfinite=False))

    # -- validation -------------------------------------------------------------------------

    def validate(self) -> dict[str, float]:
        """Validation metrics of the current weights (rank 0), with a picture in TensorBoard."""
        split, metrics = predict_and_score(
            self.model, self.val_set, self.cfg, self.device, self.precision
        )
        if split.gt:
            gt, pred = split.gt[0], split.pred[0]
            picture = comparison_picture(
                _union(pred.masks, self.grid.shape),
                _union(gt.masks, self.grid.shape),
                _union(gt.crowd, self.grid.shape),
                split.occupied[0],
            )
            self.logger.image(self.state.step, "val/first_frame", picture)
        return metrics

    def validate_and_keep_best(self) -> dict[str, float]:
        if not self.world.is_main:
            return {}
        metrics = self.validate()
        self.logger.scalars(self.state.step, metrics, kind="val")
        value = metrics.get(self.cfg.train.best_metric, -math.inf)
        if value > self.state.best_value:
            self.state.best_value, self.state.best_step = value, self.state.step
            self.save(BEST)
        return metrics


def _union(masks: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray:
    if masks is None or len(masks) == 0:
        return np.zeros(shape, dtype=bool)
    return masks.any(axis=0)


def _log_step(
    trainer: Trainer, values: dict[str, float], skipped: bool, samples_per_second: float
) -> None:
    lrs = trainer.scheduler.get_last_lr()
    extra = {"lr": lrs[-1], "lr_backbone": lrs[0], "samples_per_second": samples_per_second}
    extra |= {"skipped_steps": trainer.state.skipped_steps, "skipped": int(skipped)}
    trainer.logger.scalars(trainer.state.step, values | extra, kind="train")


def _write_summary(trainer: Trainer, result: FitResult) -> None:
    if not trainer.world.is_main:
        return
    from cowin.machine import describe

    summary = {
        **vars(result.state),
        "stopped_by_budget": result.stopped_by_budget,
        "final_metrics": result.final_metrics,
        "seed": trainer.cfg.train.seed,
        "world_size": trainer.world.size,
        "device": str(trainer.device),
        "precision": trainer.precision,
        "machine": describe(),
    }
    summary["best_value"] = None if summary["best_step"] < 0 else summary["best_value"]
    path = trainer.run_dir / "summary.json"
    path.write_text(json.dumps(summary, indent=2) + "\n")


def init_from(path: Path, payload: dict, cfg: ExperimentConfig) -> ckpt.InitWeights:
    """The weights of checkpoint ``path`` (its loaded ``payload``) that the model of ``cfg``
    takes (`cowin.checkpoint.init_weights`): checked before the run folder is made."""
    torch.manual_seed(cfg.train.seed)  # building draws initial weights; the Trainer seeds again
    return ckpt.init_weights(path, payload, build_model(cfg.model).state_dict())


def fit(
    cfg: ExperimentConfig,
    run_dir: Path,
    *,
    resume: bool = False,
    init: ckpt.InitWeights | None = None,
    max_minutes: float | None = None,
    device: str = "auto",
    progress: bool = True,
    stop_after: int | None = None,
    compile: Sequence[str] = (),
    announce: Callable[[str], object] | None = None,
) -> FitResult:
    """Train (or resume) the run in ``run_dir`` until ``train.steps`` or the wall-clock budget.

    ``compile``: the model parts to compile with ``torch.compile`` (`cowin.runtime.PARTS`).

    ``stop_after`` ends this session after that step as the budget would (a checkpoint, no final
    validation): an interruption at a known step, for resume tests and notebooks.

    ``announce`` (rank 0) receives one line before the first step: device, precision, threads
    and what is trained on (`Trainer.describe`).

    ``init``: the weights a new run starts from (`init_from`); not with ``resume``.
    """
    from cowin.progress import progress_bar  # tqdm's bar, cleared when the loop raises

    if init is not None and resume:
        raise CowinError("a resumed run continues from its own weights: no init weights")
    world = world_from_env()
    torch_device = resolve_device(device, world.local_rank)
    join_world(world, torch_device)
    try:
        _prepare_on_main(run_dir, cfg, resume, world, torch_device)
        trainer = Trainer(cfg, run_dir, world, torch_device, compile, init)
        try:  # the logger's files close on any error too (a split too small for a batch)
            if resume:
                trainer.restore(run_dir / LAST)
            if announce is not None and world.is_main:
                announce(trainer.describe())
            result = _loop(trainer, max_minutes, stop_after, progress_bar, progress)
            _write_summary(trainer, result)
        finally:
            trainer.logger.close()
        return result
    finally:
        close_world(world)


def _prepare_on_main(
    run_dir: Path, cfg: ExperimentConfig, resume: bool, world: World, device: torch.device
) -> None:
    """Rank 0 checks and sets up the run folder; every rank stops when it refuses."""
    problem = None
    if world.is_main:
        try:
            prepare_run_dir(run_dir, cfg, resume=resume)
        except CowinError as err:
            problem = err
    if any_rank(problem is not None, world, device):
        raise problem or CowinError(f"{run_dir}: rank 0 refused the run folder")


def _loop(
    trainer: Trainer,
    max_minutes: float | None,
    stop_after: int | None,
    tqdm: Callable,
    progress: bool,
) -> FitResult:
    cfg, state, world = trainer.cfg.train, trainer.state, trainer.world
    stream = BatchStream(trainer.train_set, trainer.cfg, world, start=state.step * cfg.accumulate)
    started, seconds_before = time.monotonic(), state.seconds
    window = (time.monotonic(), state.step)
    stopped = False
    if trainer.cfg.train.validate_first and state.step == 0:
        trainer.validate_and_keep_best()
        barrier(world)
    with tqdm(
        total=cfg.steps,
        initial=state.step,
        unit="step",
        desc="train",
        disable=not (progress and world.is_main),
    ) as bar:
        while state.step < cfg.steps:
            values, skipped = trainer.optimiser_step(stream)
            state.seconds = seconds_before + time.monotonic() - started
            bar.update(1)
            bar.set_postfix(loss=f"{values['loss']:.3f}", refresh=False)
            if cfg.log_every and state.step % cfg.log_every == 0:
                elapsed = max(time.monotonic() - window[0], 1e-9)
                rate = (state.step - window[1]) * cfg.batch_size * cfg.accumulate * world.size
                _log_step(trainer, values, skipped, rate / elapsed)
                window = (time.monotonic(), state.step)
            if cfg.val_every and state.step % cfg.val_every == 0 and state.step < cfg.steps:
                trainer.validate_and_keep_best()
                barrier(world)
            if cfg.checkpoint_every and state.step % cfg.checkpoint_every == 0:
                trainer.save(LAST)
            over = max_minutes is not None and time.monotonic() - started > 60.0 * max_minutes
            over = over or (stop_after is not None and state.step >= stop_after)
            if any_rank(over, world, trainer.device) and state.step < cfg.steps:
                stopped = True
                break
    final = {} if stopped else trainer.validate_and_keep_best()
    barrier(world)
    trainer.save(LAST)
    return FitResult(state=state, stopped_by_budget=stopped, final_metrics=final)
