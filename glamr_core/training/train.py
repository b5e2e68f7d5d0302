"""The training loop for the infiller and the trajectory predictors (CPU, background-friendly).

- One process trains one model; ``torch.set_num_threads(threads)`` (1 by default: the machine
  is shared), denormals flushed.
- Learning rate: linear warm-up, then cosine decay to ``lr * lr_final_frac``; progress is the
  larger of ``step / steps`` and ``elapsed / max_minutes`` so a wall-clock budget ends the
  schedule properly. Adam, gradient-norm clipping.
- A checkpoint (network, optimiser, data generator, step, elapsed time, history) is written
  atomically to ``<out>/ckpt.pt`` every ``ckpt_every_s`` seconds and at the end; a new run in
  the same ``out`` resumes from it. ``<out>/log.jsonl`` has one line per log interval and per
  validation. At the end the weights (config + state_dict, fp16 or fp32) and metadata go to
  ``<out>/<model>.pt``, loadable by :func:`glamr_core.infiller.load_infiller` /
  :func:`glamr_core.trajectory.load_trajectory_net`.
"""

from __future__ import annotations

import functools
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol

import torch
from torch import Tensor, nn

from glamr_core import geometry as geo
from glamr_core.corpus import SPLIT_SCHEMES, MotionDataset, load_split
from glamr_core.errors import ConfigError
from glamr_core.infiller import InfillerConfig, MotionInfillerNet, interpolation_base, kl_divergence
from glamr_core.training.data import (
    AugmentConfig,
    ClipBank,
    InfillerBatch,
    InfillerSampler,
    TrajectoryBatch,
    TrajectorySampler,
)
from glamr_core.trajectory import TrajectoryConfig, TrajectoryNet, target_features

Loader = Callable[[str], MotionDataset]

MODELS: dict[str, str] = {
    "infiller": "CVAE Transformer motion infiller (stage II)",
    "trajectory": "CVAE bidirectional LSTM, egocentric output (stage III, paper)",
    "traj-causal": "CVAE unidirectional LSTM with output delay = lag (stage III, streaming)",
    "traj-transformer": "ablation: Transformer instead of LSTMs, egocentric output",
    "traj-global": "ablation: bidirectional LSTM, direct global 6-DoF output",
}
WEIGHT_FILES: dict[str, str] = {
    "infiller": "infiller.pt",
    "trajectory": "trajectory.pt",
    "traj-causal": "traj_causal.pt",
    "traj-transformer": "traj_transformer.pt",
    "traj-global": "traj_global.pt",
}


@dataclass(frozen=True)
class TrainConfig:
    """One training run."""

    model: str
    """One of :data:`MODELS`."""
    out: Path
    """Folder for ckpt.pt, log.jsonl and the exported weights."""
    steps: int = 3000
    """Optimiser steps (the schedule's length)."""
    batch: int = 64
    """Windows per step."""
    lr: float = 1e-3
    """Peak learning rate (Adam)."""
    lr_final_frac: float = 0.05
    """Final learning rate as a fraction of the peak (cosine decay)."""
    warmup: int = 100
    """Linear warm-up steps."""
    grad_clip: float = 5.0
    """Gradient-norm clip."""
    kl_weight: float = 1e-3
    """Weight of the KL term (the paper's 1e-3)."""
    kl_warmup: tuple[float, float] = (0.0, 0.2)
    """KL weight ramp: 0 until this fraction of the schedule, linear to ``kl_weight`` at the
    second (against posterior collapse: the decoder first learns to use z)."""
    seed: int = 0
    """Seed of the initialisation and of the data sampling."""
    max_minutes: float = 0.0
    """Wall-clock budget (0: none); the schedule ends when it is used up."""
    ckpt_every_s: float = 180.0
    """Seconds between checkpoints."""
    log_every: int = 25
    """Steps between log lines."""
    val_every: int = 500
    """Steps between validations (and at the end)."""
    val_windows: int = 512
    """Fixed validation windows (val split, no augmentation, seeded)."""
    threads: int = 1
    """torch threads."""
    fp16_export: bool = True
    """Store the exported weights as fp16 (loaded back as fp32)."""
    seq_len: int = 100
    """Trajectory training window (frames)."""
    bf16: bool = False
    """Run the network's training passes under bf16 autocast (CPU AMX); the geometry, losses
    and validation stay fp32."""
    split_scheme: str = "file"
    """Corpus split scheme of the default loader (glamr_core.corpus.SPLIT_SCHEMES): ``file``
    (the product weights) or ``kinds`` (held-out kinds removed from train and val)."""

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ConfigError(f"unknown model {self.model!r}: use one of {', '.join(MODELS)}")
        if self.steps < 1 or self.batch < 1 or self.lr <= 0:
            raise ConfigError("steps, batch and lr must be positive")
        if self.split_scheme not in SPLIT_SCHEMES:
            raise ConfigError(f"unknown split scheme {self.split_scheme!r}: use one of "
                              f"{', '.join(SPLIT_SCHEMES)}")  # fmt: skip


class Task(Protocol):
    """A model with its training loss and validation."""

    @property
    def net(self) -> nn.Module: ...

    @property
    def frames_per_window(self) -> int: ...

    def train_loss(
        self, gen: torch.Generator, kl_weight: float
    ) -> tuple[Tensor, dict[str, float]]: ...

    def validate(self) -> dict[str, float]: ...


STD_FLOOR = 0.05
"""Smallest per-dimension std (rad) of the infiller's input normalisation (some joints of the
corpus never move)."""


class InfillerTask:
    """CVAE loss: sum over pose dims of the squared error on invisible frames + KL."""

    def __init__(self, cfg: TrainConfig, load: Loader) -> None:
        self.cfg = cfg
        self.net = MotionInfillerNet(InfillerConfig())
        icfg = self.net.cfg
        self.frames_per_window = icfg.window
        self.sampler = InfillerSampler(
            ClipBank(load("train"), with_joints=False, min_len=icfg.window),
            icfg.window, icfg.context, AugmentConfig(),
        )  # fmt: skip
        val = InfillerSampler(
            ClipBank(load("val"), with_joints=False, min_len=icfg.window),
            icfg.window, icfg.context, AugmentConfig(max_warp=1.0, mirror=False),
        )  # fmt: skip
        g = torch.Generator().manual_seed(12345)
        self.val_batch = val.sample(cfg.val_windows, g)
        # input normalisation from the training windows (stored in the weights; a resumed run
        # gets the same values back from its checkpoint)
        stats = self.sampler.sample(4096, torch.Generator().manual_seed(777)).gt.reshape(-1, 69)
        self.net.set_pose_normalisation(stats.mean(0), stats.std(0).clamp(min=STD_FLOOR))

    def _loss(
        self, b: InfillerBatch, eps: Tensor | None, post: bool, bf16: bool = False
    ) -> tuple[Tensor, Tensor]:
        # bf16 autocast covers the network only (AMX matmuls, ~1.7x less CPU per step here);
        # the interpolation base, the loss and the KL stay fp32.
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            out = self.net(b.gt, b.visible, gt_pose=b.gt if post else None, eps=eps)
        inv = ~b.visible
        se = ((out.pose.float() - b.gt) ** 2).sum(-1)  # (B, T)
        rec = (se * inv).sum() / inv.sum().clamp(min=1)
        if out.post_mu is None or out.post_logvar is None:
            return rec, torch.zeros(())
        kl = kl_divergence(
            out.post_mu.float(), out.post_logvar.float(), out.prior_mu.float(),
            out.prior_logvar.float(),
        ).mean()  # fmt: skip
        return rec, kl

    def train_loss(self, gen: torch.Generator, kl_weight: float) -> tuple[Tensor, dict[str, float]]:
        b = self.sampler.sample(self.cfg.batch, gen)
        eps = torch.randn(self.cfg.batch, self.net.cfg.latent, generator=gen)
        rec, kl = self._loss(b, eps, post=True, bf16=self.cfg.bf16)
        loss = rec + kl_weight * kl
        return loss, {"rec": float(rec.detach()), "kl": float(kl.detach())}

    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        b = self.val_batch
        inv = ~b.visible
        res: dict[str, float] = {}
        for name, post in (("prior_mean", False), ("posterior_mean", True)):
            rec = []
            for i in range(0, len(b.gt), 128):
                bb = InfillerBatch(b.gt[i : i + 128], b.visible[i : i + 128])
                rec.append(self._loss(bb, None, post)[0] * (~bb.visible).sum())
            res[f"val_sse_{name}"] = float(sum(rec) / inv.sum())
        base = interpolation_base(b.gt, b.visible)
        res["val_sse_linear"] = float((((base - b.gt) ** 2).sum(-1) * inv).sum() / inv.sum())
        res["val_ratio_prior_to_linear"] = res["val_sse_prior_mean"] / res["val_sse_linear"]
        return res


class TrajectoryTask:
    """Loss: root translation MSE + root rotation angle^2 + KL (both in the trajectory frame)."""

    def __init__(self, cfg: TrainConfig, load: Loader) -> None:
        self.cfg = cfg
        tcfg = {
            "trajectory": TrajectoryConfig(),
            "traj-causal": TrajectoryConfig(causal=True),
            "traj-transformer": TrajectoryConfig(context="transformer"),
            "traj-global": TrajectoryConfig(output="global"),
        }[cfg.model]
        self.net = TrajectoryNet(tcfg)
        delay = tcfg.delay if tcfg.causal else 0
        self.frames_per_window = cfg.seq_len
        n_in = cfg.seq_len + delay
        self.sampler = TrajectorySampler(
            ClipBank(load("train"), with_joints=True, min_len=n_in), cfg.seq_len, delay,
            AugmentConfig(),
        )  # fmt: skip
        val = TrajectorySampler(
            ClipBank(load("val"), with_joints=True, min_len=n_in), cfg.seq_len, delay,
            AugmentConfig(max_warp=1.0, mirror=False, bone_scale=0.0),
        )  # fmt: skip
        g = torch.Generator().manual_seed(12345)
        self.val_batch = val.sample(cfg.val_windows, g)

    def _terms(
        self, b: TrajectoryBatch, eps: Tensor | None, post: bool, bf16: bool = False
    ) -> tuple[Tensor, Tensor, Tensor]:
        tgt = target_features(b.position, b.rotation, self.net.cfg.output) if post else None
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            out = self.net(b.joints, target=tgt, eps=eps)
        trans = ((out.position - b.position) ** 2).sum(-1).mean()
        ang = geo.relative_angle(out.rotation, b.rotation)
        rot = (ang**2).mean()
        if out.post_mu is None or out.post_logvar is None:
            return trans, rot, torch.zeros(())
        kl = kl_divergence(
            out.post_mu.float(), out.post_logvar.float(), out.prior_mu.float(),
            out.prior_logvar.float(),
        ).mean()  # fmt: skip
        return trans, rot, kl

    def train_loss(self, gen: torch.Generator, kl_weight: float) -> tuple[Tensor, dict[str, float]]:
        b = self.sampler.sample(self.cfg.batch, gen)
        eps = torch.randn(self.cfg.batch, self.net.cfg.latent, generator=gen)
        trans, rot, kl = self._terms(b, eps, post=True, bf16=self.cfg.bf16)
        loss = trans + rot + kl_weight * kl
        return loss, {
            "trans": float(trans.detach()),
            "rot": float(rot.detach()),
            "kl": float(kl.detach()),
        }

    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        b = self.val_batch
        errs, angs = [], []
        for i in range(0, len(b.joints), 128):
            out = self.net(b.joints[i : i + 128])
            errs.append((out.position - b.position[i : i + 128]).norm(dim=-1))
            angs.append(geo.relative_angle(out.rotation, b.rotation[i : i + 128]))
        e, a = torch.cat(errs), torch.cat(angs)
        return {
            "val_root_err_mm": float(e.mean() * 1000),
            "val_root_err_last_mm": float(e[:, -1].mean() * 1000),
            "val_rot_err_deg": float(torch.rad2deg(a).mean()),
        }


def make_task(cfg: TrainConfig, load: Loader = load_split) -> Task:
    """The task for ``cfg.model`` on the splits ``load`` gives (default: the cached corpus)."""
    if cfg.model == "infiller":
        return InfillerTask(cfg, load)
    return TrajectoryTask(cfg, load)


def _lr_at(cfg: TrainConfig, progress: float, step: int) -> float:
    warm = min(1.0, (step + 1) / max(cfg.warmup, 1))
    p = min(max(progress, 0.0), 1.0)
    final = cfg.lr * cfg.lr_final_frac
    return warm * (final + 0.5 * (cfg.lr - final) * (1.0 + math.cos(math.pi * p)))


def _atomic_save(obj: dict[str, Any], path: Path) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def export_weights(net: nn.Module, path: Path, fp16: bool, meta: dict[str, Any]) -> None:
    """Write ``{"config", "state_dict", "meta"}`` for the strict loaders."""
    state = {k: (v.half() if fp16 and v.is_floating_point() else v) for k, v in
             net.state_dict().items()}  # fmt: skip
    cfg = asdict(net.cfg)  # type: ignore[call-overload]
    _atomic_save({"config": cfg, "state_dict": state, "meta": meta}, path)


LICENCE_NOTE = (
    "trained on the Bandai Namco Research Motion Dataset (CC BY-NC 4.0, Bandai Namco Research "
    "Inc., arXiv 2306.08861): the weights inherit the non-commercial licence"
)


def publish_weights(src: Path, dst: Path) -> Path:
    """Copy exported weights ``src`` to ``dst`` (e.g. glamr_core/weights/), checking that they
    load strictly and adding the data licence to their metadata."""
    blob = torch.load(src, map_location="cpu", weights_only=True)
    blob["meta"] = {**dict(blob.get("meta", {})), "licence": LICENCE_NOTE}
    dst.parent.mkdir(parents=True, exist_ok=True)
    _atomic_save(blob, dst)
    if blob["config"].get("pose_dim") is not None:
        from glamr_core.infiller import load_infiller

        load_infiller(dst)
    else:
        from glamr_core.trajectory import load_trajectory_net

        load_trajectory_net(dst)
    return dst


def evaluate(cfg: TrainConfig, weights: Sequence[Path], split: str = "val",
             load: Loader | None = None) -> dict[str, dict[str, float]]:  # fmt: skip
    """Training's validation (the same fixed, unaugmented windows, seed and metrics) of
    exported weight files of ``cfg.model`` on ``split`` of ``cfg.split_scheme`` (e.g. "val",
    or "heldout" with the ``kinds`` scheme: the held-out kinds); per file, its metrics.
    ``load(split)``: default :func:`load_split` with ``cfg.split_scheme``."""
    ds = (load or functools.partial(load_split, scheme=cfg.split_scheme))(split)
    # the task's training sampler is not used: a few clips keep its set-up cheap (the input
    # normalisation it computes is replaced by the weights' own buffers)
    task = make_task(cfg, lambda s: ds if s == "val" else ds.subset(range(min(len(ds), 40))))
    out = {}
    for w in weights:
        blob = torch.load(w, map_location="cpu", weights_only=True)
        state = {k: v.float() if v.is_floating_point() else v for k, v in
                 blob["state_dict"].items()}  # fmt: skip
        task.net.load_state_dict(state, strict=True)
        task.net.eval()
        out[str(w)] = task.validate()
    return out


def train(cfg: TrainConfig, load: Loader | None = None) -> Path:
    """Run (or resume) one training; returns the exported weight file.

    ``load(split)`` gives the "train" and "val" splits (default: :func:`load_split` with
    ``cfg.split_scheme``).
    """
    if load is None:
        load = functools.partial(load_split, scheme=cfg.split_scheme)
    torch.set_num_threads(cfg.threads)
    torch.set_flush_denormal(True)
    torch.manual_seed(cfg.seed)
    cfg.out.mkdir(parents=True, exist_ok=True)
    log_path = cfg.out / "log.jsonl"
    ckpt_path = cfg.out / "ckpt.pt"
    task = make_task(cfg, load)
    net = task.net
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed + 1)
    step, elapsed = 0, 0.0
    history: list[dict[str, float]] = []
    if ckpt_path.is_file():
        ck = torch.load(ckpt_path, weights_only=False)
        net.load_state_dict(ck["net"], strict=True)
        opt.load_state_dict(ck["opt"])
        gen.set_state(ck["gen"])
        step, elapsed, history = int(ck["step"]), float(ck["elapsed"]), list(ck["history"])
        print(f"resumed {cfg.model} from {ckpt_path} at step {step}", flush=True)

    def checkpoint() -> None:
        _atomic_save(
            {"net": net.state_dict(), "opt": opt.state_dict(), "gen": gen.get_state(),
             "step": step, "elapsed": elapsed, "history": history, "config": asdict(cfg)},
            ckpt_path,
        )  # fmt: skip

    def log(rec: dict[str, Any]) -> None:
        rec = {"step": step, "elapsed_s": round(elapsed, 1), **rec}
        with log_path.open("a") as f:
            f.write(json.dumps(rec, default=str) + "\n")
        print(json.dumps(rec, default=str), flush=True)

    t_start = time.monotonic() - elapsed
    last_ckpt = time.monotonic()
    budget = cfg.max_minutes * 60.0
    net.train()
    run_loss: dict[str, float] = {}
    n_acc = 0
    t_log = time.monotonic()
    while True:
        elapsed = time.monotonic() - t_start
        progress = max(step / cfg.steps, elapsed / budget if budget > 0 else 0.0)
        if progress >= 1.0:
            break
        lr = _lr_at(cfg, progress, step)
        for grp in opt.param_groups:
            grp["lr"] = lr
        kl_w = cfg.kl_weight * min(1.0, max(0.0, (progress - cfg.kl_warmup[0]) / max(
            cfg.kl_warmup[1] - cfg.kl_warmup[0], 1e-9)))  # fmt: skip
        loss, parts = task.train_loss(gen, kl_w)
        opt.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]
        gnorm = float(torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip))
        opt.step()
        step += 1
        for k, v in {"loss": float(loss.detach()), "gnorm": gnorm, "kl_w": kl_w, **parts}.items():
            run_loss[k] = run_loss.get(k, 0.0) + v
        n_acc += 1
        if step % cfg.log_every == 0:
            dt = time.monotonic() - t_log
            fps = n_acc * cfg.batch * task.frames_per_window / max(dt, 1e-9)
            log({**{k: v / n_acc for k, v in run_loss.items()}, "lr": lr,
                 "frames_per_s": round(fps)})  # fmt: skip
            run_loss, n_acc, t_log = {}, 0, time.monotonic()
        if step % cfg.val_every == 0:
            net.eval()
            val = task.validate()
            net.train()
            history.append({"step": step, **val})
            log({"val": val})
        if time.monotonic() - last_ckpt > cfg.ckpt_every_s:
            elapsed = time.monotonic() - t_start
            checkpoint()
            last_ckpt = time.monotonic()
    elapsed = time.monotonic() - t_start
    net.eval()
    final_val = task.validate()
    history.append({"step": step, **final_val})
    log({"val": final_val, "final": True})
    checkpoint()
    meta = {
        "model": cfg.model,
        "steps": step,
        "batch": cfg.batch,
        "windows_seen": step * cfg.batch,
        "frames_seen": step * cfg.batch * task.frames_per_window,
        "train_minutes": round(elapsed / 60.0, 1),
        "val": final_val,
        "train_config": {k: str(x) for k, x in asdict(cfg).items()},
        "licence": LICENCE_NOTE,
    }
    out_path = cfg.out / WEIGHT_FILES[cfg.model]
    export_weights(net, out_path, cfg.fp16_export, meta)
    print(f"wrote {out_path}", flush=True)
    return out_path
