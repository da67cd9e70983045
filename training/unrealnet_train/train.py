"""Training UNRealNet on `unrealnet datagen` shards.

    python -m unrealnet_train.train --data DIR [DIR ...] --out RUN_DIR \\
        [--epochs E] [--batch-size 8] [--lr 1e-3] [--threads 2] \\
        [--max-minutes M] [--resume] [--augment/--no-augment] \\
        [--val-fraction 0.05] [--seed 0] [--device auto|cpu|cuda]

DIR is a shard folder or a parent of several (e.g. `train/` with `env0/ ...`).
A random `--val-fraction` of the samples is held out for the validation loss.

Writes into RUN_DIR:

* `train.log`: the parameter count, one line per `--log-every` steps (step,
  epoch, loss, samples/s, lr) and one per epoch (train and validation loss,
  validation NLL and mean absolute error per feature).
* `checkpoint.pt`: model, optimiser, schedule, epoch, step, RNG states, the
  split; every `--checkpoint-minutes`, after each epoch and at the end.
  `--resume` continues from it: the checkpoint's data folders first and
  unchanged, then any added folders, whose samples join the training split
  (the validation split is kept; see `resume_split`).
* `summary.json`: samples, epochs (passes over the training split as it was
  at each step), steps, wall time, hardware, final losses,
  data folders and the sha256 of each folder's manifest.json.

Schedule: AdamW, linear warm-up then cosine decay to 1 % of `--lr`. The
decay's progress is the larger of step / (epochs * steps per epoch) and the
fraction of the `--max-minutes` budget used, so a time-limited run still
anneals before it stops. After `--resume` with `--max-minutes M`, the remaining
part of the schedule is spread over the new M minutes; `--resume --restart-lr
LR` instead starts a new warm-up + cosine cycle from LR (weights and optimiser
state kept) over the remaining epochs or this run's budget. `--max-minutes` counts
this process's wall time from the start (loading included) and stops early
enough for the final validation and checkpoint.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import functools
import json
import math
import os
import platform
import random
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from . import FEATURE_NAMES
from .data import SampleSet, collate, load_shards, split_indices
from .loss import gaussian_nll, per_feature_nll
from .model import ModelConfig, UNRealNet, parameter_count
from .pillars import PillarSpec

CHECKPOINT = "checkpoint.pt"


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m unrealnet_train.train", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", nargs="+", required=True, help="shard folders (or parents of them)")
    p.add_argument("--out", required=True, help="run folder")
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--weight-decay", type=float, default=1e-4)
    p.add_argument("--warmup-steps", type=int, default=100)
    p.add_argument("--clip-grad", type=float, default=5.0, help="max gradient norm (0 = off)")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    p.add_argument("--workers", type=int, default=0, help="DataLoader workers (pillarising runs there)")
    p.add_argument("--max-minutes", type=float, default=None, help="wall budget of this process")
    p.add_argument("--resume", action="store_true", help="continue from RUN_DIR/checkpoint.pt")
    p.add_argument("--init-onnx", default=None,
                   help="a fresh run starts from this exported model's weights (see unrealnet_train.warmstart)")
    p.add_argument("--restart-lr", type=float, default=None,
                   help="with --resume: a new warm-up + cosine cycle from this lr (weights and optimiser kept)")
    p.add_argument("--augment", action=argparse.BooleanOptionalAction, default=True,
                   help="random symmetry of the square per sample (exact labels)")
    p.add_argument("--val-fraction", type=float, default=0.05)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto")
    p.add_argument("--log-every", type=int, default=20, help="steps between log lines")
    p.add_argument("--checkpoint-minutes", type=float, default=5.0)
    p.add_argument("--max-samples", type=int, default=None, help="load at most this many samples")
    p.add_argument("--pointnet-layers", type=int, default=1, help="1 = the paper's table")
    p.add_argument("--no-progress", action="store_true", help="no tqdm bars")
    p.add_argument("--bf16", action="store_true",
                   help="train the UNet's convolutions in bfloat16 autocast (fast on CPUs with AMX or "
                        "AVX512-BF16 and on recent GPUs); the PointNet, the mean head and validation stay float32")
    return p.parse_args(argv)


class CosineSchedule:
    """Warm-up then cosine from lr to 0.01 lr; progress as in the module doc."""

    def __init__(self, base_lr: float, warmup_steps: int, total_steps: int):
        self.base_lr = base_lr
        self.warmup_steps = max(0, warmup_steps)
        self.total_steps = max(1, total_steps)
        self.time_progress0 = 0.0  # time progress reached by earlier runs
        self.time_progress = 0.0
        self.step0 = 0  # first step of the current cycle (> 0 after a warm restart)

    def restart(self, base_lr: float, step: int, total_steps: int) -> None:
        """Start a new cycle at `step`: warm-up and cosine from `base_lr` over
        `total_steps` more steps (or this process's time budget)."""
        self.base_lr = base_lr
        self.step0 = step
        self.total_steps = max(1, total_steps)
        self.time_progress0 = self.time_progress = 0.0

    def lr(self, step: int, run_seconds: float, budget_s: float | None) -> float:
        if budget_s:
            self.time_progress = self.time_progress0 + (1 - self.time_progress0) * min(1.0, run_seconds / budget_s)
        step -= self.step0
        progress = min(1.0, max(step / self.total_steps, self.time_progress))
        warm = min(1.0, (step + 1) / self.warmup_steps) if self.warmup_steps else 1.0
        return self.base_lr * warm * (0.01 + 0.99 * 0.5 * (1 + math.cos(math.pi * progress)))

    def state_dict(self) -> dict:
        return {"base_lr": self.base_lr, "warmup_steps": self.warmup_steps, "total_steps": self.total_steps,
                "time_progress": self.time_progress, "step0": self.step0}

    def load_state_dict(self, d: dict) -> None:
        self.time_progress0 = self.time_progress = float(d.get("time_progress", 0.0))
        self.base_lr = float(d.get("base_lr", self.base_lr))
        self.total_steps = int(d.get("total_steps", self.total_steps))
        self.step0 = int(d.get("step0", 0))


def hardware(device: torch.device, threads: int) -> dict:
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    hw = {
        "cpu_model": cpu,
        "cpu_count": os.cpu_count(),
        "torch_threads": threads,
        "torch_version": torch.__version__,
        "python": platform.python_version(),
        "device": device.type,
        "cuda_available": torch.cuda.is_available(),
    }
    if device.type == "cuda":
        hw["gpu"] = torch.cuda.get_device_name(device)
        hw["cuda_version"] = torch.version.cuda
    return hw


class Logger:
    def __init__(self, path: Path, quiet: bool):
        self.f = open(path, "a", buffering=1)
        self.quiet = quiet

    def __call__(self, msg: str) -> None:
        line = f"{dt.datetime.now().isoformat(timespec='seconds')} {msg}"
        self.f.write(line + "\n")
        (print if self.quiet else tqdm.write)(line, file=sys.stderr)


def to_device(batch: dict, device: torch.device) -> dict:
    nb = device.type == "cuda"
    return {k: (v.to(device, non_blocking=nb) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}


@torch.no_grad()
def evaluate(model, data, indices, batch_size, device, spec, workers=0, progress=False) -> dict:
    """Validation: NLL over all valid entries, per-feature NLL and MAE (m / rad)."""
    if len(indices) == 0:
        return {"loss": float("nan")}
    model.eval()
    batches = [list(indices[i : i + batch_size]) for i in range(0, len(indices), batch_size)]
    loader = torch.utils.data.DataLoader(SampleSet(data, indices=None, augment=False), batch_sampler=batches,
                                         collate_fn=functools.partial(collate, spec=spec), num_workers=workers)
    nll_sum = torch.zeros(len(FEATURE_NAMES), dtype=torch.float64)
    cnt = torch.zeros(len(FEATURE_NAMES), dtype=torch.float64)
    ae_sum = torch.zeros(len(FEATURE_NAMES), dtype=torch.float64)
    for b in tqdm(loader, desc="val", leave=False, disable=not progress):
        b = to_device(b, device)
        mean, std = model(b["features"], b["cell_index"], b["batch_size"])
        s, c = per_feature_nll(mean, std, b["label_mean"], b["label_mask"])
        nll_sum += s.double().cpu()
        cnt += c.double().cpu()
        valid = b["label_mask"].unsqueeze(1) & torch.isfinite(b["label_mean"])
        err = torch.where(valid, (mean - torch.nan_to_num(b["label_mean"])).abs(), torch.zeros_like(mean))
        ae_sum += err.sum(dim=(0, 2, 3)).double().cpu()
    model.train()
    c = cnt.clamp(min=1)
    return {
        "loss": float(nll_sum.sum() / cnt.sum().clamp(min=1)),
        "nll_per_feature": {n: float(v) for n, v in zip(FEATURE_NAMES, nll_sum / c)},
        "mae_per_feature": {n: float(v) for n, v in zip(FEATURE_NAMES, ae_sum / c)},
        "samples": int(len(indices)),
    }


def save_checkpoint(path: Path, obj: dict) -> None:
    tmp = path.with_suffix(".pt.tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def rng_state() -> dict:
    st = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available():
        st["cuda"] = torch.cuda.get_rng_state_all()
    return st


def set_rng_state(st: dict) -> None:
    torch.set_rng_state(st["torch"])
    np.random.set_state(st["numpy"])
    random.setstate(st["python"])
    if "cuda" in st and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(st["cuda"])


def resume_split(resume: dict, data, log) -> tuple[np.ndarray, np.ndarray]:
    """The checkpoint's train / validation split, grown by any data added since.

    The checkpoint's split covers samples 0 .. K-1 of the data it was trained
    on. When `--data` now holds more, those K samples must come first, from
    the same folders with unchanged manifests (list the old folders first);
    the samples after them join the training split and the validation split
    is kept, so validation losses stay comparable across the runs.
    """
    train_idx, val_idx = np.asarray(resume["train_idx"]), np.asarray(resume["val_idx"])
    old_total = len(train_idx) + len(val_idx)
    if max(train_idx.max(initial=0), val_idx.max(initial=0)) >= len(data):
        raise SystemExit("--resume: the checkpoint's split does not fit this data")
    if len(data) == old_total:
        return train_idx, val_idx
    if len(data) < old_total:
        raise SystemExit(f"--resume: the checkpoint was trained on {old_total} samples, --data holds {len(data)}")
    old_manifests = resume.get("dataset_manifest_sha256") or {}
    changed = sorted(k for k, v in old_manifests.items() if data.manifest_sha256.get(k) != v)
    if changed:
        raise SystemExit(f"--resume: data folders changed or missing since the checkpoint: {changed}")
    folder = np.array([str(p.parent) in old_manifests for p in data.shards])[data.shard_of]
    if not (folder[:old_total].all() and not folder[old_total:].any()):
        raise SystemExit("--resume: list the checkpoint's data folders first in --data, then the new ones")
    added = np.arange(old_total, len(data))
    log(f"--resume: {len(added)} samples added since the checkpoint join the training split "
        f"({len(train_idx)} -> {len(train_idx) + len(added)}); the {len(val_idx)} validation samples are kept")
    return np.concatenate([train_idx, added]), val_idx


def select_device(args: argparse.Namespace) -> torch.device:
    """`--device`, with `auto` meaning CUDA when there is one."""
    if args.device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(args.device)


def open_run(args: argparse.Namespace) -> tuple[Path, Logger, Path, dict | None]:
    """The run folder, its log, its checkpoint path and, with `--resume`, the checkpoint."""
    run = Path(args.out)
    run.mkdir(parents=True, exist_ok=True)
    log = Logger(run / "train.log", quiet=args.no_progress)
    ckpt_path = run / CHECKPOINT
    resume = torch.load(ckpt_path, map_location="cpu", weights_only=False) if args.resume and ckpt_path.exists() else None
    if args.resume and resume is None:
        log(f"--resume: no {ckpt_path}, starting afresh")
    return run, log, ckpt_path, resume


def load_data(args: argparse.Namespace, resume: dict | None, log, t_start: float):
    """Seeds the RNGs, loads the shards and splits them: (spec, data, train_idx, val_idx)."""
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    spec = PillarSpec()
    log(f"loading {args.data}")
    data = load_shards(args.data, max_samples=args.max_samples, progress=not args.no_progress)
    log(f"{len(data)} samples from {len(data.shards)} shards in {len(data.manifest_sha256)} folders, "
        f"{data.nbytes() / 1e9:.2f} GB in RAM, {time.time() - t_start:.1f} s")
    if resume is not None:
        train_idx, val_idx = resume_split(resume, data, log)
    else:
        train_idx, val_idx = split_indices(len(data), args.val_fraction, args.seed)
    if len(train_idx) == 0:
        raise SystemExit("no training samples")
    return spec, data, train_idx, val_idx


def build_model(args: argparse.Namespace, resume: dict | None, data, train_idx, spec, device, log):
    """The network (the checkpoint's config on resume), warm-started from `--init-onnx` on a
    fresh run: (cfg, model, parameter count)."""
    cfg = ModelConfig.from_dict(resume["model_config"]) if resume else ModelConfig(pointnet_layers=args.pointnet_layers)
    if args.init_onnx and resume is None:
        # the architecture of the model warm-started from (a distilled
        # student has separable layers: model_config in its metadata)
        from .export import read_metadata

        mc = read_metadata(args.init_onnx).get("model_config")
        if mc:
            cfg = ModelConfig.from_dict({**mc, "pointnet_layers": args.pointnet_layers})
    model = UNRealNet(cfg).to(device)
    nparams = parameter_count(model)
    log(f"model UNRealNet, {nparams} parameters ({nparams / 1e6:.2f} M), config {cfg.to_dict()}")
    if args.init_onnx and resume is None:
        from .warmstart import init_from_onnx, sample_features

        init_from_onnx(model, args.init_onnx, sample_features(data, train_idx, spec, seed=args.seed), log)
        model.to(device)
    return cfg, model, nparams


def make_optimizer(args: argparse.Namespace, model, n_train: int):
    """AdamW and the warm-up + cosine schedule: (opt, sched, steps per epoch)."""
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    steps_per_epoch = math.ceil(n_train / args.batch_size)
    sched = CosineSchedule(args.lr, args.warmup_steps, args.epochs * steps_per_epoch)
    return opt, sched, steps_per_epoch


def initial_state() -> dict:
    """The progress counters of a fresh run."""
    # `passes`: passes over the training split as it was at each step (it grows when data is added)
    return {"epoch": 0, "step_in_epoch": 0, "step": 0, "samples_seen": 0, "passes": 0.0, "train_seconds": 0.0,
            "wall_seconds": 0.0, "history": []}


def restore(resume: dict, args, model, opt, sched, state: dict, n_train: int, steps_per_epoch: int,
            ckpt_path: Path, log) -> None:
    """Loads the checkpoint's weights, optimiser, schedule, counters and RNG states; closes a part-done
    epoch when the training split grew; starts a new cycle with `--restart-lr`."""
    model.load_state_dict(resume["model"])
    opt.load_state_dict(resume["optimizer"])
    sched.load_state_dict(resume["scheduler"])
    state.update(resume["state"])
    set_rng_state(resume["rng"])
    log(f"resumed from {ckpt_path}: epoch {state['epoch']}, step {state['step']}")
    old_train = len(resume["train_idx"])
    if "passes" not in resume["state"]:
        # checkpoints before `passes`: each completed epoch was one pass over the split of its time,
        # the part-done one a fraction of the checkpoint's split
        state["passes"] = state["epoch"] + state["step_in_epoch"] / math.ceil(old_train / resume["args"]["batch_size"])
    if n_train != old_train and state["step_in_epoch"] > 0:
        log(f"--resume: the training split grew, so the part-done epoch {state['epoch']} "
            f"({state['step_in_epoch']} batches) is closed and epoch {state['epoch'] + 1} starts over all of it")
        state.update(epoch=state["epoch"] + 1, step_in_epoch=0, epoch_loss={"sum": 0.0, "n": 0})
    if args.restart_lr is not None:
        sched.restart(args.restart_lr, state["step"], max(1, args.epochs - state["epoch"]) * steps_per_epoch)
        log(f"warm restart: cosine from lr {args.restart_lr:g} over the remaining "
            f"{args.epochs - state['epoch']} epochs or this run's --max-minutes")


@dataclasses.dataclass
class Trainer:
    """One training process from its first step: the epoch loop, checkpoints and the summary."""

    args: argparse.Namespace
    t_start: float
    device: torch.device
    run: Path
    log: Logger
    ckpt_path: Path
    spec: PillarSpec
    data: object
    train_idx: np.ndarray
    val_idx: np.ndarray
    cfg: ModelConfig
    model: UNRealNet
    nparams: int
    hw: dict
    opt: torch.optim.Optimizer
    sched: CosineSchedule
    state: dict

    def __post_init__(self) -> None:
        args = self.args
        self.wall0 = self.state["wall_seconds"]
        self.budget_s = args.max_minutes * 60.0 if args.max_minutes else None
        self.load_s = time.time() - self.t_start
        self.train_budget_s = max(1.0, self.budget_s - self.load_s) if self.budget_s else None
        self.base = {"format": "unrealnet-train-checkpoint", "version": 1, "model_config": self.cfg.to_dict(),
                     "pillar_spec": self.spec.to_json(), "args": vars(args), "train_idx": self.train_idx.tolist(),
                     "val_idx": self.val_idx.tolist(), "data_dirs": [str(Path(d).resolve()) for d in args.data],
                     "dataset_manifest_sha256": self.data.manifest_sha256}
        self.train_set = SampleSet(self.data, indices=None, augment=args.augment)
        self.last_ckpt = time.time()

    def summary(self, final: dict, stopped: str) -> dict:
        args, state = self.args, self.state
        return {
            "samples": {"total": len(self.data), "train": int(len(self.train_idx)), "val": int(len(self.val_idx))},
            "epochs": round(state["passes"], 4),
            "epochs_completed": state["epoch"],
            "steps": state["step"],
            "batch_size": args.batch_size,
            "samples_seen": state["samples_seen"],
            "wall_time_s": round(self.wall0 + time.time() - self.t_start, 1),
            "train_time_s": round(state["train_seconds"], 1),
            "samples_per_s": round(state["samples_seen"] / max(1e-9, state["train_seconds"]), 2),
            "hardware": self.hw,
            "model": {"name": "UNRealNet", "parameters": self.nparams, "config": self.cfg.to_dict()},
            "final": final,
            "history": state["history"],
            "augment": bool(args.augment),
            "lr": args.lr,
            "optimizer": "AdamW, warm-up + cosine",
            "precision": "bfloat16 autocast (UNet convolutions, stddev head)" if args.bf16 else "float32",
            "seed": args.seed,
            "stopped": stopped,
            "data_dirs": [str(Path(d).resolve()) for d in args.data],
            "dataset_manifest_sha256": self.data.manifest_sha256,
            "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        }

    def checkpoint(self, final=None, stopped="running") -> None:
        self.state["wall_seconds"] = self.wall0 + time.time() - self.t_start
        save_checkpoint(self.ckpt_path, {**self.base, "model": self.model.state_dict(),
                                         "optimizer": self.opt.state_dict(), "scheduler": self.sched.state_dict(),
                                         "state": dict(self.state), "rng": rng_state(),
                                         "summary": self.summary(final or {}, stopped)})

    def validate(self) -> dict:
        args = self.args
        return evaluate(self.model, self.data, self.val_idx, args.batch_size, self.device, self.spec, args.workers,
                        not args.no_progress)

    def train(self) -> tuple[dict, str]:
        """Epochs until `--epochs` or the time budget: (the last epoch's loss tally, why it stopped)."""
        stopped = "epochs"
        epoch_loss = {"sum": 0.0, "n": 0}
        self.model.train()
        while self.state["epoch"] < self.args.epochs:
            epoch = self.state["epoch"]
            epoch_loss, out_of_time, n_batches = self.train_epoch()
            if out_of_time:
                stopped = "max_minutes"
                self.log(f"--max-minutes {self.args.max_minutes} reached at step {self.state['step']} (epoch {epoch}, "
                         f"batch {self.state['step_in_epoch']}/{n_batches})")
                break
            self.end_epoch(epoch, epoch_loss)
        return epoch_loss, stopped

    def train_epoch(self) -> tuple[dict, bool, int]:
        """The rest of the current epoch: (its loss tally, whether time ran out, its batch count)."""
        args, state = self.args, self.state
        epoch = state["epoch"]
        perm = np.random.default_rng([args.seed, epoch]).permutation(self.train_idx)
        batches = [list(perm[i : i + args.batch_size]) for i in range(0, len(perm), args.batch_size)]
        start = state["step_in_epoch"]
        if start == 0:
            epoch_loss = {"sum": 0.0, "n": 0}
        else:
            epoch_loss = state.get("epoch_loss", {"sum": 0.0, "n": 0})
        loader = torch.utils.data.DataLoader(self.train_set, batch_sampler=batches[start:],
                                             collate_fn=functools.partial(collate, spec=self.spec),
                                             num_workers=args.workers)
        bar = tqdm(loader, total=len(batches), initial=start, desc=f"epoch {epoch}", unit="batch",
                   disable=args.no_progress, dynamic_ncols=True)
        t_log, n_log, loss_log = time.time(), 0, 0.0
        out_of_time = False
        for batch in bar:
            lv, lr, nb = self.step(batch, epoch_loss)
            n_log += nb
            loss_log += lv * nb
            bar.set_postfix(loss=f"{lv:.3f}", lr=f"{lr:.1e}")
            if state["step"] % args.log_every == 0:
                sps = n_log / max(1e-9, time.time() - t_log)
                self.log(f"step={state['step']} epoch={epoch} loss={loss_log / n_log:.4f} samples_per_s={sps:.2f} "
                         f"lr={lr:.3e}")
                t_log, n_log, loss_log = time.time(), 0, 0.0
            if time.time() - self.last_ckpt > args.checkpoint_minutes * 60:
                self.checkpoint()
                self.last_ckpt = time.time()
            if self.out_of_time():
                out_of_time = True
                break
        bar.close()
        return epoch_loss, out_of_time, len(batches)

    def step(self, batch: dict, epoch_loss: dict) -> tuple[float, float, int]:
        """One optimiser step on `batch`, counted into the state and `epoch_loss`: (loss, lr, samples)."""
        args, state = self.args, self.state
        t_step = time.time()
        b = to_device(batch, self.device)
        lr = self.sched.lr(state["step"], time.time() - self.t_start - self.load_s, self.train_budget_s)
        for g in self.opt.param_groups:
            g["lr"] = lr
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=args.bf16):
            mean, std = self.model(b["features"], b["cell_index"], b["batch_size"])
        loss = gaussian_nll(mean, std, b["label_mean"], b["label_mask"])
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        if args.clip_grad > 0:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), args.clip_grad)
        self.opt.step()
        lv = float(loss.detach())
        if not math.isfinite(lv):
            self.checkpoint(stopped="non-finite loss")
            raise SystemExit(f"non-finite loss at step {state['step']}")
        nb = b["batch_size"]
        state["step"] += 1
        state["step_in_epoch"] += 1
        state["samples_seen"] += nb
        state["passes"] += nb / len(self.train_idx)
        state["train_seconds"] += time.time() - t_step
        epoch_loss["sum"] += lv * nb
        epoch_loss["n"] += nb
        state["epoch_loss"] = epoch_loss
        return lv, lr, nb

    def out_of_time(self) -> bool:
        """Whether the next step would leave too little of `--max-minutes` for the final validation."""
        if self.budget_s is None:
            return False
        state = self.state
        sps_all = state["samples_seen"] / max(1e-9, state["train_seconds"])
        est_val_s = len(self.val_idx) / max(1e-9, 2.0 * sps_all) + 10.0
        return time.time() - self.t_start + est_val_s >= self.budget_s

    def end_epoch(self, epoch: int, epoch_loss: dict) -> None:
        """Validation, the history and log lines, and a checkpoint after a completed epoch."""
        state = self.state
        val = self.validate()
        train_loss = epoch_loss["sum"] / max(1, epoch_loss["n"])
        state["history"].append({"epoch": epoch, "step": state["step"], "train_loss": train_loss,
                                 "val_loss": val["loss"], "bf16": bool(self.args.bf16)})
        self.log(f"epoch={epoch} train_loss={train_loss:.4f} val_loss={val['loss']:.4f} "
                 f"val_nll={json.dumps({k: round(v, 3) for k, v in val.get('nll_per_feature', {}).items()})} "
                 f"val_mae={json.dumps({k: round(v, 4) for k, v in val.get('mae_per_feature', {}).items()})}")
        state["epoch"] += 1
        state["step_in_epoch"] = 0
        state["epoch_loss"] = {"sum": 0.0, "n": 0}
        self.checkpoint()
        self.last_ckpt = time.time()

    def finish(self, epoch_loss: dict, stopped: str) -> dict:
        """The final validation, checkpoint and summary.json; returns the summary."""
        state = self.state
        val = self.validate()
        train_loss = epoch_loss["sum"] / max(1, epoch_loss["n"]) if epoch_loss["n"] else (
            state["history"][-1]["train_loss"] if state["history"] else float("nan"))
        final = {"train_loss": train_loss, "val_loss": val["loss"],
                 "val_nll_per_feature": val.get("nll_per_feature"), "val_mae_per_feature": val.get("mae_per_feature")}
        self.checkpoint(final, stopped)
        summ = self.summary(final, stopped)
        (self.run / "summary.json").write_text(json.dumps(summ, indent=2) + "\n")
        self.log(f"done ({stopped}): {state['step']} steps, {summ['epochs']} epochs, {summ['wall_time_s']} s, "
                 f"{summ['samples_per_s']} samples/s, train_loss={train_loss:.4f} val_loss={val['loss']:.4f}; "
                 f"{self.ckpt_path}, {self.run / 'summary.json'}")
        return summ


def main(argv=None) -> dict:
    args = parse_args(argv)
    t_start = time.time()
    torch.set_num_threads(args.threads)
    device = select_device(args)
    run, log, ckpt_path, resume = open_run(args)
    spec, data, train_idx, val_idx = load_data(args, resume, log, t_start)
    cfg, model, nparams = build_model(args, resume, data, train_idx, spec, device, log)
    hw = hardware(device, args.threads)
    log(f"hardware {json.dumps(hw)}")
    opt, sched, steps_per_epoch = make_optimizer(args, model, len(train_idx))
    state = initial_state()
    if resume is not None:
        restore(resume, args, model, opt, sched, state, len(train_idx), steps_per_epoch, ckpt_path, log)
    trainer = Trainer(args=args, t_start=t_start, device=device, run=run, log=log, ckpt_path=ckpt_path, spec=spec,
                      data=data, train_idx=train_idx, val_idx=val_idx, cfg=cfg, model=model, nparams=nparams, hw=hw,
                      opt=opt, sched=sched, state=state)
    epoch_loss, stopped = trainer.train()
    return trainer.finish(epoch_loss, stopped)


if __name__ == "__main__":
    main()
