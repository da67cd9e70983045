"""Distils a shipped model into a cheaper architecture (issue 30).

    python -m unrealnet_train.distill --teacher models/unrealnet-v1.onnx \\
        --data data/v2b data/v2c --out runs/distill --separable down1,up3,up4,heads \\
        --max-minutes 60

The student is a :class:`~unrealnet_train.model.UNRealNet` with some 3x3
convolutions depthwise-separable (`ModelConfig.separable`). It starts from
the teacher's weights: every unchanged layer copied, each separable layer the
least-squares rank-1 factors of the teacher's kernel
(:func:`~unrealnet_train.model.separable_state`). The PointNet is the
teacher's and stays frozen, so both nets see the same pillar grid and only
the UNet and heads learn. The loss is the teacher's output, not the labels:
per cell and feature, the squared difference of the means in units of the
feature's output scale (`model.OUTPUT_SCALE`) plus the squared difference of
the log-stddevs, averaged over all 140 x 140 cells (the teacher answers
everywhere, observed or not). The training samples are any simulated shards
(augmented by the 8 grid symmetries); their labels are not read.

Before that, a first phase (`--local-minutes`) fits each separable layer
alone: on the teacher's input to that layer (recorded by forward hooks), to
the teacher layer's output (before its ReLU; for the heads, both heads' raw
outputs), the squared error in units of each output channel's variance over
the batch (plus a tenth of the layer's mean variance, so that a channel
that barely varies does not dominate). It is cheap (one teacher forward, no backward through the UNet)
and starts the end-to-end phase much nearer the teacher than the rank-1
factors.

Each `--val-every` steps a fixed held-out set is scored: RMSE of the
student's means against the teacher's per feature (m / rad), over all cells
and over the cells with a valid label (what the test sets score), and of
the log-stddevs. `RUN/checkpoint.pt` is a train checkpoint
(`export --checkpoint` reads it); `RUN/log.txt` the progress.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from . import FEATURE_NAMES
from .data import SampleSet, collate, load_shards, split_indices
from .model import OUTPUT_SCALE, ModelConfig, UNRealNet, parameter_count, warm_start_state
from .pillars import PillarSpec
from .warmstart import model_from_onnx


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m unrealnet_train.distill", description=__doc__.split("\n\n")[0])
    p.add_argument("--teacher", required=True, help="the ONNX model to distil (its initializers hold its weights)")
    p.add_argument("--data", nargs="+", required=True, help="shard folders (or parents of them)")
    p.add_argument("--out", required=True, help="run folder")
    p.add_argument("--separable", default="down1,up3,up4,heads",
                   help="comma-separated layers of model.SEPARABLE_LAYERS made depthwise-separable")
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--weight-decay", type=float, default=0.0)
    p.add_argument("--warmup-steps", type=int, default=50)
    p.add_argument("--max-minutes", type=float, default=60.0, help="wall budget of the training loop")
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--local-minutes", type=float, default=10.0,
                   help="first phase: each separable layer fitted alone to the teacher layer's output")
    p.add_argument("--local-lr", type=float, default=1e-3)
    p.add_argument("--init-checkpoint", default=None,
                   help="continue from a distillation checkpoint (RUN/checkpoint.pt) instead of the teacher's "
                        "factors; the local phase is skipped")
    p.add_argument("--lattice-share", type=float, default=0.0,
                   help="share of training samples replaced by a synthetic dense lattice scene (flat ground and "
                        "boxes, camera-like, not a lidar scan): the teacher's outputs there are learned too")
    p.add_argument("--unlabelled-weight", type=float, default=1.0,
                   help="weight of the cells without a valid label (the labelled cells weigh 1): the teacher "
                        "answers everywhere, the test sets score the labelled cells")
    p.add_argument("--val-samples", type=int, default=48)
    p.add_argument("--val-every", type=int, default=200, help="steps between held-out scores")
    p.add_argument("--max-samples", type=int, default=None, help="load at most this many samples")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    if args.batch_size < 1 or args.lr <= 0 or args.max_minutes <= 0:
        p.error("--batch-size must be >= 1, --lr and --max-minutes > 0")
    if not 0.0 <= args.lattice_share <= 1.0:
        p.error(f"--lattice-share must lie in [0, 1], not {args.lattice_share}")
    if args.unlabelled_weight < 0 or args.local_minutes < 0 or args.local_lr <= 0:
        p.error("--unlabelled-weight and --local-minutes must be >= 0, --local-lr > 0")
    if args.val_samples < 1 or args.val_every < 1:
        p.error("--val-samples and --val-every must be >= 1")
    return args


def _scales() -> torch.Tensor:
    """[1, 7, 1, 1] output scales (model.OUTPUT_SCALE in FEATURE_NAMES order)."""
    return torch.tensor([OUTPUT_SCALE[n] for n in FEATURE_NAMES], dtype=torch.float32).view(1, -1, 1, 1)


def distill_loss(mean_s, std_s, mean_t, std_t, scale, weight=None) -> torch.Tensor:
    """mean over cells of sum_f ((mu_s - mu_t) / scale_f)^2 + (log s_s - log s_t)^2, / 7;
    with `weight` ([B, H, W]) the weighted mean over cells."""
    dm = (mean_s - mean_t) / scale
    dl = torch.log(std_s) - torch.log(std_t)
    per_cell = (dm.square() + dl.square()).mean(1)
    if weight is None:
        return per_cell.mean()
    return (per_cell * weight).sum() / weight.sum().clamp(min=1e-12)


def lattice_scene(rng: np.random.Generator) -> np.ndarray:
    """A dense camera-like cloud in G (float32 [n, 3], m): a square lattice
    of flat ground (spacing 2-6 cm, 5 mm noise) 0.3-2.0 m below the sensor
    within 3-7 m of it, and up to 3 boxes (0.3-1.0 m sides, 0.1-0.6 m high;
    tops and sides at the same spacing). No lidar pattern: inputs the
    shards do not hold, on which the student is to follow the teacher."""
    s, h, r = rng.uniform(0.02, 0.06), rng.uniform(0.3, 2.0), rng.uniform(3.0, 7.0)
    g = np.arange(-r, r + 1e-9, s)
    gx, gy = (a.ravel() for a in np.meshgrid(g, g))
    keep = np.hypot(gx, gy) <= r
    gx, gy = gx[keep], gy[keep]
    gz = np.zeros_like(gx)
    parts = []
    for _ in range(int(rng.integers(0, 4))):
        cx, cy = rng.uniform(-r * 0.7, r * 0.7, 2)
        hx, hy = rng.uniform(0.15, 0.5, 2)
        bh = rng.uniform(0.1, 0.6)
        inside = (np.abs(gx - cx) <= hx) & (np.abs(gy - cy) <= hy)
        gz[inside] = bh
        zs = np.arange(s, bh, s)
        for xs in np.arange(cx - hx, cx + hx + 1e-9, s):
            for yv in (cy - hy, cy + hy):
                parts.append(np.stack([np.full_like(zs, xs), np.full_like(zs, yv), zs], 1))
        for ys in np.arange(cy - hy, cy + hy + 1e-9, s):
            for xv in (cx - hx, cx + hx):
                parts.append(np.stack([np.full_like(zs, xv), np.full_like(zs, ys), zs], 1))
    pts = np.concatenate([np.stack([gx, gy, gz], 1), *parts])
    pts[:, 2] += rng.normal(0.0, 0.005, len(pts)) - h
    return pts.astype(np.float32)


def with_lattices(samples: list[dict], share: float, rng: np.random.Generator) -> list[dict]:
    """`samples` with each replaced, with probability `share`, by a
    :func:`lattice_scene` (no label: an all-invalid label mask)."""
    out = []
    for smp in samples:
        if share > 0 and rng.random() < share:
            smp = {**smp, "points": torch.from_numpy(lattice_scene(rng)),
                   "label_mask": torch.zeros_like(torch.as_tensor(smp["label_mask"]))}
        out.append(smp)
    return out


@torch.no_grad()
def teacher_outputs(teacher: UNRealNet, b: dict):
    """The pillar grid of batch `b` and the teacher's (mean, stddev) on it."""
    g = teacher.grid_features(b["features"], b["cell_index"], b["batch_size"])
    mt, st = teacher.heads(teacher.unet(g), g)
    return g, mt, st


def student_of(teacher: UNRealNet, separable: tuple[str, ...]) -> UNRealNet:
    """The student, its weights from `teacher` (see the module doc)."""
    cfg = ModelConfig.from_dict({**teacher.config.to_dict(), "separable": list(separable)})
    student = UNRealNet(cfg)
    student.load_state_dict(warm_start_state(teacher.state_dict(), student))
    for p in student.pointnet.parameters():
        p.requires_grad_(False)
    return student


def layer_pairs(student: UNRealNet, teacher: UNRealNet) -> list[tuple[str, list, callable]]:
    """(name, teacher modules whose outputs are the targets, the student's
    function of the recorded input) per separable layer."""
    pairs = []
    for name in student.config.separable:
        if name in teacher.config.separable:  # copied from the teacher as it is
            continue
        if name == "heads":
            def heads(x, s=student):
                h = s.heads_dw(x)
                return [s.mean_head(h), s.std_head(h)]
            pairs.append((name, [teacher.mean_head, teacher.std_head], heads))
        else:
            m = _conv_of(student, name)
            pairs.append((name, [_conv_of(teacher, name)], lambda x, m=m: [m(x)]))
    return pairs


def _conv_of(net: UNRealNet, name: str):
    """The convolution of layer `name` (`downK`: the first module of its
    Sequential; `upK`: its `conv`)."""
    layer = getattr(net, name)
    return layer[0] if name.startswith("down") else layer.conv


def local_phase(student, teacher, loader, minutes: float, lr: float, log) -> dict:
    """The first phase (see the module doc); returns the last normalised
    error per layer."""
    pairs = layer_pairs(student, teacher)
    if not pairs or minutes <= 0:
        return {}
    seen: dict = {}
    hooks = []
    for name, mods, _ in pairs:
        for j, mod in enumerate(mods):
            def hook(mod, inp, out, key=(name, j)):
                # a clone: the ReLU after it may work in place
                seen[key] = (inp[0].detach(), out.detach().clone())
            hooks.append(mod.register_forward_hook(hook))
    params = [p for n, p in student.named_parameters() if p.requires_grad and (
        ".dw." in n or ".pw." in n or n.startswith(("heads_dw", "mean_head", "std_head")))]
    opt = torch.optim.Adam(params, lr=lr)
    t0, step, last = time.time(), 0, {}
    try:
        while time.time() - t0 < minutes * 60:
            for b in loader:
                if time.time() - t0 >= minutes * 60:
                    break
                seen.clear()
                teacher_outputs(teacher, b)  # the hooks record each layer's input and output
                total = 0.0
                for name, mods, fn in pairs:
                    x = seen[(name, 0)][0]
                    outs = fn(x)
                    err = 0.0
                    for j, o in enumerate(outs):
                        y = seen[(name, j)][1]
                        # a channel that barely varies (dead or constant)
                        # must not dominate: its variance floored at a tenth
                        # of the layer's mean
                        var = y.var(dim=(0, 2, 3), keepdim=True)
                        var = var + 0.1 * var.mean() + 1e-12
                        err = err + ((o - y).square() / var).mean() / len(outs)
                    last[name] = round(float(err.detach()), 6)
                    total = total + err
                opt.zero_grad(set_to_none=True)
                total.backward()
                opt.step()
                step += 1
                if step % 50 == 0:
                    log(f"local step {step}: normalised error per layer {json.dumps(last)}")
    finally:
        for h in hooks:
            h.remove()
    log(f"local phase: {step} steps in {time.time() - t0:.0f} s, normalised error per layer {json.dumps(last)}")
    return last


@torch.no_grad()
def score(student, teacher, batches) -> dict:
    """RMSE of the student's means against the teacher's per feature (m /
    rad), of the log-stddevs (all features), and the loss, over `batches`."""
    student.eval()
    sq = torch.zeros(len(FEATURE_NAMES), dtype=torch.float64)
    sq_lab = torch.zeros(len(FEATURE_NAMES), dtype=torch.float64)
    sl, loss, n, n_lab = 0.0, 0.0, 0, 0
    scale = _scales()
    for b in batches:
        g, mt, st = teacher_outputs(teacher, b)
        ms, ss = student.heads(student.unet(g), g)
        d2 = (ms - mt).double().square()
        sq += d2.mean(dim=(0, 2, 3)) * b["batch_size"]
        lab = b["label_mask"].unsqueeze(1)
        sq_lab += (d2 * lab).sum(dim=(0, 2, 3))
        n_lab += int(lab.sum())
        sl += float((ss.log() - st.log()).double().square().mean()) * b["batch_size"]
        loss += float(distill_loss(ms, ss, mt, st, scale)) * b["batch_size"]
        n += b["batch_size"]
    student.train()
    student.pointnet.eval()
    return {"mean_rmse": {f: round(float(math.sqrt(v / n)), 6) for f, v in zip(FEATURE_NAMES, sq)},
            "mean_rmse_labelled": {f: round(float(math.sqrt(v / max(1, n_lab))), 6)
                                   for f, v in zip(FEATURE_NAMES, sq_lab)},
            "log_std_rmse": round(math.sqrt(sl / n), 6), "loss": round(loss / n, 8), "samples": n}


def main(argv=None) -> dict:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    logf = (out / "log.txt").open("a")

    def log(msg: str) -> None:
        line = f"{dt.datetime.now().strftime('%H:%M:%S')} {msg}"
        print(line, flush=True)
        logf.write(line + "\n")
        logf.flush()

    separable = tuple(s for s in args.separable.split(",") if s)
    teacher = model_from_onnx(args.teacher)
    for p in teacher.parameters():
        p.requires_grad_(False)
    student = student_of(teacher, separable)
    if args.init_checkpoint:
        ck = torch.load(args.init_checkpoint, map_location="cpu", weights_only=False)
        if tuple(ck["model_config"].get("separable", ())) != separable:
            raise SystemExit(f"--init-checkpoint has separable {ck['model_config'].get('separable')}, "
                             f"not {list(separable)}")
        student.load_state_dict(ck["model"])
        args.local_minutes = 0.0
    spec = PillarSpec()
    data = load_shards(args.data, max_samples=args.max_samples, progress=not args.no_progress)
    n_val = min(args.val_samples, max(1, len(data) // 10))
    train_idx, val_idx = split_indices(len(data), n_val / len(data), args.seed)
    log(f"teacher {args.teacher} ({parameter_count(teacher)} parameters); student separable {list(separable)} "
        f"({parameter_count(student)} parameters); {len(train_idx)} training and {len(val_idx)} held-out samples "
        f"of {args.data}")
    val_set = SampleSet(data, indices=val_idx, augment=False)
    val_batches = [collate([val_set[j] for j in range(i, min(i + args.batch_size, len(val_set)))], spec)
                   for i in range(0, len(val_set), args.batch_size)]
    start = score(student, teacher, val_batches)
    log(f"start (the rank-1 factors): {json.dumps(start)}")
    lat_rng = np.random.default_rng(args.seed + 1)
    loader = torch.utils.data.DataLoader(SampleSet(data, indices=train_idx, augment=True),
                                         batch_size=args.batch_size, shuffle=True, drop_last=True,
                                         collate_fn=lambda s: collate(with_lattices(s, args.lattice_share, lat_rng),
                                                                      spec), num_workers=0)
    local = local_phase(student, teacher, loader, args.local_minutes, args.local_lr, log)
    if local:
        s = score(student, teacher, val_batches)
        log(f"after the local phase: {json.dumps(s)}")
        start = {**start, "after_local": s, "local_error": local}
    params = [p for p in student.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=args.lr, weight_decay=args.weight_decay)
    scale = _scales()
    student.train()
    student.pointnet.eval()
    t0 = time.time()
    budget = args.max_minutes * 60
    step, history, best = 0, [{"step": 0, **start}], (start["loss"], None)
    bar = tqdm(total=args.max_steps, desc="distil", unit="step", disable=args.no_progress)
    stopped = "budget"
    while True:
        for b in loader:
            elapsed = time.time() - t0
            if elapsed > budget or (args.max_steps is not None and step >= args.max_steps):
                stopped = "budget" if elapsed > budget else "max_steps"
                break
            # warm-up, then cosine over the time budget
            frac = min(1.0, elapsed / budget)
            lr = args.lr * min(1.0, (step + 1) / args.warmup_steps) * 0.5 * (1 + math.cos(math.pi * frac))
            for gr in opt.param_groups:
                gr["lr"] = lr
            g, mt, st = teacher_outputs(teacher, b)
            ms, ss = student.heads(student.unet(g), g)
            w = None
            if args.unlabelled_weight != 1.0:
                w = torch.where(b["label_mask"], 1.0, args.unlabelled_weight)
            loss = distill_loss(ms, ss, mt, st, scale, w)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 5.0)
            opt.step()
            step += 1
            bar.update(1)
            if step % 20 == 0:
                log(f"step {step} loss {float(loss.detach()):.3e} lr {lr:.2e} {elapsed / step:.2f} s/step")
            if step % args.val_every == 0:
                s = score(student, teacher, val_batches)
                history.append({"step": step, **s})
                log(f"held out at step {step}: {json.dumps(s)}")
                if s["loss"] < best[0]:
                    best = (s["loss"], {k: v.detach().clone() for k, v in student.state_dict().items()})
        else:
            continue
        break
    bar.close()
    final = score(student, teacher, val_batches)
    history.append({"step": step, **final})
    if best[1] is not None and best[0] < final["loss"]:
        student.load_state_dict(best[1])
        final = score(student, teacher, val_batches)
        log("kept the best held-out weights")
    log(f"final after {step} steps, {time.time() - t0:.0f} s: {json.dumps(final)}")
    summary = {"distilled_from": str(args.teacher), "init_checkpoint": args.init_checkpoint,
               "lattice_share": args.lattice_share,
               "unlabelled_weight": args.unlabelled_weight, "separable": list(separable), "steps": step,
               "batch_size": args.batch_size, "lr": args.lr, "wall_time_s": round(time.time() - t0, 1),
               "start": start, "final": final, "history": history, "stopped": stopped,
               "model": {"name": "UNRealNet", "parameters": parameter_count(student),
                         "config": student.config.to_dict()},
               "data_dirs": [str(Path(d).resolve()) for d in args.data],
               "dataset_manifest_sha256": data.manifest_sha256,
               "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")}
    torch.save({"format": "unrealnet-train-checkpoint", "version": 1, "model_config": student.config.to_dict(),
                "pillar_spec": spec.to_json(), "args": vars(args), "model": student.state_dict(),
                "data_dirs": summary["data_dirs"], "dataset_manifest_sha256": data.manifest_sha256,
                "summary": summary}, out / "checkpoint.pt")
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


if __name__ == "__main__":
    main()
