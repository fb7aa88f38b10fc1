"""One training run: the step (:class:`Trainer`) and the run folder (:func:`train`).

Each step draws ``objects_per_batch`` objects; for each, one target view and 3–5
reference views (``min_references``–``max_references``; half of the time among the
target's nearest views by direction, as a planner picks them, else anywhere), and
``rays_per_object`` random pixels of the target. The loss is the logistic-normal NLL
(paper Eq. 2) averaged over the rays, plus (``depth_weight``) an auxiliary L1 loss on
the marcher's final distance against the rendered depth and, if ``view_weight`` > 0, a
view-level calibration term on each target view's mean uncertainty. Adam with a linear
warm-up and a cosine decay of the learning rate over ``steps`` (see the model card for
why not the paper's 1e-5).

The run folder ``out`` holds ``train_config.json`` (the resolved settings),
``log.csv`` (step, time, lr, loss, PSNR of the mean colour, depth L1), ``last.pt`` (weights,
optimizer and generator states: ``resume`` continues from it exactly) and
``model.pt`` (weights only, what ``load_model`` reads), both written every
``checkpoint_minutes`` and at the end. ``minutes`` stops early (the schedule does not
change, so a run cut by time is a prefix of the full run); same seed and settings, same
result for the same number of steps on the same machine. ``processes`` > 1 shares each
step over CPU processes (:mod:`arm_nbv.train.parallel`).
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from .. import config as config_io
from ..data import list_objects
from ..errors import ArmNbvError, CheckpointError
from ..nn.checkpoint import model_from_checkpoint
from ..nn.methods import LossSettings, get_method, read_method_checkpoint, save_method_checkpoint
from ..nn.network import GROWN_INPUTS, References, UncertaintyNetwork, initialise_from
from ..nn.runtime import set_threads
from .config import TrainConfig
from .data import TrainingData
from .parallel import average_over_processes, decide_together, share_weights, spawn

log = logging.getLogger(__name__)

__all__ = ["StepLoss", "Trainer", "train"]


@dataclass(frozen=True)
class StepLoss:
    """One step's loss and the figures ``log.csv`` reads of it: tensors from
    :meth:`Trainer.forward`, floats (averaged over the processes) from :meth:`Trainer.train_step`."""

    loss: torch.Tensor | float
    """What is minimised: the method's loss plus ``depth_weight`` × ``depth_l1``."""
    mse: torch.Tensor | float
    """Mean squared error of the colour (the log's ``psnr``)."""
    depth_l1: torch.Tensor | float
    """Mean absolute error of the distance along the rays against the rendered depth
    (normalised units; the log's ``depth_l1``)."""


def _check_split(cfg: TrainConfig, processes: int) -> None:
    if cfg.objects_per_batch % processes:
        raise ArmNbvError(f"{processes} processes split a step's {cfg.objects_per_batch} objects evenly: "
                          f"choose --batch-objects a multiple of --processes")
    if (cfg.objects_per_batch // processes) % cfg.views_per_object:
        raise ArmNbvError(f"each of {processes} processes must hold whole objects of "
                          f"--views-per-object {cfg.views_per_object}: choose --batch-objects a multiple of "
                          f"{processes * cfg.views_per_object}")


class Trainer:
    """One training run: model, optimizer, generator state, the step counter."""

    def __init__(self, cfg: TrainConfig, data: TrainingData, device: torch.device, model: UncertaintyNetwork | None = None,
                 method: str = "ours", rank: int = 0, world: int = 1):
        self.cfg = cfg
        self.data = data
        self.device = device
        if world < 1 or not 0 <= rank < world:
            raise ValueError(f"need 0 ≤ rank < world, got rank {rank} of {world}")
        _check_split(cfg, world)
        self.rank, self.world = rank, world
        per = cfg.objects_per_batch // world
        self._mine = range(rank * per, (rank + 1) * per)  # this process's objects of every step
        torch.manual_seed(cfg.seed)
        self.method = get_method(method)  # ours, or a baseline of Table I (arm_nbv.nn.methods)
        self.loss_settings = LossSettings.of(cfg)
        self.method.check_settings(self.loss_settings)
        self.model = (model or self.method.build_model(cfg.model)).to(device).train()
        if cfg.train_only:
            modules = dict(self.model.named_children())
            unknown = [m for m in cfg.train_only if m not in modules]
            if unknown:
                raise ArmNbvError(f"--train-only: the network has no module {', '.join(unknown)}; "
                                  f"its modules are {', '.join(modules)}")
            for name, p in self.model.named_parameters():
                p.requires_grad_(name.split(".")[0] in cfg.train_only)
        self._trainable = [p for p in self.model.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(self._trainable, lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.rng = np.random.default_rng(cfg.seed)  # the same stream in every process: the same batches
        self.step = 0
        self._seed_own_draws()
        k = data.intrinsics
        self._k = torch.tensor([k.fx, k.fy, k.cx, k.cy], dtype=torch.float32, device=device)

    def _seed_own_draws(self) -> None:
        """Processes after the first give torch's generator (the view term's draws) a seed
        of their own, from the run's seed and the step they start at."""
        if self.rank:
            torch.manual_seed(self.cfg.seed + 7919 * self.rank + self.step)

    def lr_at(self, step: int) -> float:
        cfg = self.cfg
        if step < cfg.warmup_steps:
            return cfg.lr * (step + 1) / cfg.warmup_steps
        frac = min(1.0, (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps))
        return cfg.lr_min + 0.5 * (cfg.lr - cfg.lr_min) * (1.0 + math.cos(math.pi * frac))

    def sample_batch(self):
        """References, rays and target colours of one step (drawn from ``self.rng``).

        Every process of a data-parallel run draws the whole step, so their generators stay
        in step, and builds the tensors of its own share of the objects only."""
        cfg, data, rng = self.cfg, self.data, self.rng
        K = int(rng.integers(cfg.min_references, cfg.max_references + 1))
        G = cfg.views_per_object
        objs = rng.integers(0, len(data), cfg.objects_per_batch // G)
        if G > 1:
            objs = np.repeat(objs, G)
        ref_imgs, ref_w2c, origins, dirs, targets, depths, drawn = [], [], [], [], [], [], []
        H, W = data.images[0].shape[-2:]
        n_on = round(cfg.object_rays * cfg.rays_per_object)  # rays per object drawn on its mask
        for i, o in enumerate(objs):
            V = len(data.images[o])
            tgt = int(rng.integers(V))
            others = np.delete(np.arange(V), tgt)
            if rng.random() < cfg.nearest_probability:
                ang = np.arccos(np.clip(data.directions[o][others] @ data.directions[o][tgt], -1, 1))
                pool = others[np.argsort(ang, kind="stable")[: max(K, cfg.nearest_pool)]]
            else:
                pool = others
            refs = rng.choice(pool, size=min(K, len(pool)), replace=False)
            if len(refs) < K:  # objects with very few views: repeat (weights stay normalised)
                refs = np.resize(refs, K)
            pix = torch.as_tensor(rng.integers(0, H * W, cfg.rays_per_object))
            on = data.object_pixels[o][tgt] if n_on else ()
            if len(on):  # a view that misses the object keeps its uniform draw
                pix[:n_on] = on[torch.as_tensor(rng.integers(0, len(on), n_on))].long()
            if i not in self._mine:  # another process's object: drawn, not built
                continue
            ref_imgs.append(data.images[o][refs])
            ref_w2c.append(torch.linalg.inv(data.poses[o][refs]))
            T = data.poses[o][tgt]
            d = data.pixel_directions[pix] @ T[:3, :3].T
            dirs.append(d / d.norm(dim=-1, keepdim=True))
            origins.append(T[:3, 3].expand(len(pix), 3))
            img = data.images[o][tgt].reshape(3, -1)[:, pix].T
            targets.append(img)
            depths.append(data.ray_depth[o][tgt][pix].float())
            drawn.append((int(o), tgt, pix, refs))
        dev = self.device
        imgs = torch.stack(ref_imgs).to(dev).float().div_(255.0)  # (S, K, 3, H, W)
        w2c = torch.stack(ref_w2c).to(dev)
        S = len(ref_w2c)
        return dict(
            images=imgs.reshape(S * K, 3, H, W), w2c=w2c, K=K,
            origins=torch.stack(origins).to(dev), dirs=torch.stack(dirs).to(dev),
            target=torch.stack(targets).to(dev).float().div_(255.0),
            depth=torch.stack(depths).to(dev).clamp_(self.cfg.model.near, self.cfg.model.far),
            drawn=drawn,  # per object: (object, target view, pixel indices, reference views)
        )

    def references(self, batch) -> References:
        """The encoded references of a batch (:meth:`sample_batch`), as the network reads them."""
        S, K = batch["w2c"].shape[:2]
        return References(
            maps=self.model.sampling_map(batch["images"]),
            rgb=batch["images"] if self.model.config.use_reference_rgb else None,
            image_size=tuple(batch["images"].shape[-2:]), rotation=batch["w2c"][..., :3, :3],
            translation=batch["w2c"][..., :3, 3], intrinsics=self._k.expand(S, K, 4),
            mask=torch.ones(S, K, dtype=torch.bool, device=self.device),
        )

    def forward(self, batch) -> StepLoss:
        """The loss of a batch (:meth:`sample_batch`): the method's, plus the depth term."""
        terms = self.method.loss_terms(self.model, batch["origins"], batch["dirs"], self.references(batch),
                                       batch["target"], self.loss_settings)
        depth_l1 = (terms.depth - batch["depth"]).abs().mean()
        loss = terms.loss
        if self.cfg.depth_weight > 0:
            loss = loss + self.cfg.depth_weight * depth_l1
        return StepLoss(loss, terms.mse, depth_l1)

    def train_step(self) -> StepLoss:
        """One optimisation step; its figures as floats (averaged over the processes)."""
        lr = self.lr_at(self.step)
        for g in self.optimizer.param_groups:
            g["lr"] = lr
        batch = self.sample_batch()
        step = self.forward(batch)
        self.optimizer.zero_grad(set_to_none=True)
        step.loss.backward()
        figures = (step.loss.item(), step.mse.item(), step.depth_l1.item())
        if self.world > 1:
            figures = average_over_processes(self._trainable, figures, self.world)
        if self.cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self._trainable, self.cfg.grad_clip)
        self.optimizer.step()
        self.step += 1
        return StepLoss(*figures)

    def state(self) -> dict:
        return {"optimizer": self.optimizer.state_dict(), "rng": json.dumps(self.rng.bit_generator.state),
                "torch_rng": torch.get_rng_state()}

    def load_state(self, blob: dict) -> None:
        self.model.load_state_dict(blob["state_dict"])
        opt = blob.get("optimizer") or {}
        if "optimizer" in opt:
            self.optimizer.load_state_dict(opt["optimizer"])
            self.rng.bit_generator.state = json.loads(opt["rng"])
            torch.set_rng_state(opt["torch_rng"])  # the first process's
        self.step = int(blob.get("step", 0))
        self._seed_own_draws()


def _write_checkpoints(trainer: Trainer, out: Path, meta: dict) -> None:
    m = trainer.method.name
    save_method_checkpoint(m, out / "last.pt", trainer.model, meta, optimizer=trainer.state(), step=trainer.step)
    save_method_checkpoint(m, out / "model.pt", trainer.model, meta, step=trainer.step)


def train(cfg: TrainConfig, data_dir: str | os.PathLike, out: str | os.PathLike, minutes: float | None = None,
          device: str | None = None, resume: bool = False, progress: bool = True, command: str = "",
          max_objects: int | None = None, method: str = "ours", init: str | os.PathLike | None = None,
          processes: int = 1) -> dict:
    """Run (or resume) training; returns a summary (steps, wall time, final losses).

    ``init``: start from the weights of this checkpoint (same architecture) instead of a
    random initialisation (a second schedule after a first run); the optimizer starts fresh.

    ``processes`` > 1 trains data-parallel on the CPU: that many processes (each with
    torch's current thread count) share every step's objects, average their gradients and
    take the same step; the run is the one-process run up to float rounding and the view
    term's draws, in less time where the cores are free (``arm-nbv bench train``). The
    processes are spawned, so a script that calls this needs the usual
    ``if __name__ == "__main__":`` guard.
    """
    if processes < 1:
        raise ArmNbvError(f"--processes must be at least 1, got {processes}")
    dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    if processes > 1 and dev.type != "cpu":
        raise ArmNbvError(f"--processes {processes} splits a step over CPU processes; on {dev} train with one")
    _check_split(cfg, processes)  # here too, before any process loads the data
    folders = list_objects(data_dir, "train") or [f for f in list_objects(data_dir) if "/test/" not in str(f)]
    test_folders = [f for f in folders if json.loads((f / "cameras.json").read_text()).get("split") == "test"]
    if test_folders:
        raise ArmNbvError(f"{test_folders[0]} belongs to the test split; train only on train objects")
    if max_objects is not None:
        folders = folders[:max_objects]
    job = dict(cfg=cfg, folders=folders, data_dir=str(data_dir), out=str(out), minutes=minutes, device=str(dev),
               resume=resume, progress=progress, command=command, method=method,
               init=None if init is None else str(init), threads=torch.get_num_threads())
    if processes == 1:
        return _train_process(0, 1, job)
    return spawn(_train_process, job, processes)


def _train_process(rank: int, world: int, job: dict) -> dict:
    """One process of a run (the only one, or ``rank`` of ``world`` data-parallel ones)."""
    set_threads(job["threads"])
    cfg, method, init, data_dir = job["cfg"], job["method"], job["init"], job["data_dir"]
    lead = rank == 0
    progress = job["progress"] and lead
    out = Path(job["out"])
    out.mkdir(parents=True, exist_ok=True)
    dev = torch.device(job["device"])
    data = TrainingData(job["folders"], cfg.model.input_height, cfg.model.input_width, progress=progress,
                        masks=cfg.object_rays > 0)
    if lead:
        log.info("training on %d objects, %d views, device %s, %d process(es)", len(data), data.views, dev, world)
    trainer = Trainer(cfg, data, dev, method=method, rank=rank, world=world)
    resume = job["resume"] and (out / "last.pt").is_file()
    elapsed_before = 0.0
    init_meta = None
    if init is not None and not resume:
        blob = read_method_checkpoint(init)
        start_model = model_from_checkpoint(blob, str(init))
        try:
            initialise_from(trainer.model, start_model)
        except ValueError:
            raise CheckpointError(f"{init}: its architecture differs from this run's; pass the same --model-config "
                                  f"(or one that only switches on some of {' / '.join(GROWN_INPUTS)})") from None
        init_meta = {"init": str(init), "init_steps": int(blob.get("step", 0)),
                     "init_wall_s": float(blob.get("meta", {}).get("wall_s", 0.0)),
                     "init_command": blob.get("meta", {}).get("command", "")}
        if lead:
            log.info("initialised from %s (%d steps)", init, init_meta["init_steps"])
    if resume:
        blob = read_method_checkpoint(out / "last.pt")
        if blob.get("meta", {}).get("method", "ours") != method:
            raise CheckpointError(f"{out / 'last.pt'} was trained with --method {blob['meta'].get('method', 'ours')}; "
                                  f"resume it with that method or choose another --out")
        saved = blob.get("meta", {}).get("train_config")
        if saved is not None:  # settings added since that run was started count at their defaults
            defaults = config_io.to_dict(TrainConfig(model=cfg.model))
            saved = {**{k: v for k, v in defaults.items() if k not in saved}, **saved}
        if saved is not None and saved != config_io.to_dict(cfg):
            raise CheckpointError(f"{out / 'last.pt'} was trained with other settings; resume with the same "
                                  "options or choose another --out")
        trainer.load_state(blob)
        elapsed_before = float(blob.get("meta", {}).get("wall_s", 0.0))
        init_meta = {k: v for k, v in blob.get("meta", {}).items() if k.startswith("init")} or None  # provenance
        if lead:
            log.info("resumed at step %d", trainer.step)
    if world > 1:  # one set of weights everywhere, whatever each process read
        share_weights(trainer.model)
    meta_base = {"method": method, "command": job["command"], "data": data_dir, "objects": len(data),
                 "views": data.views, "train_config": config_io.to_dict(cfg), "device": str(dev),
                 "threads": torch.get_num_threads(), "processes": world}
    if init_meta is not None:
        meta_base.update(init_meta)
    log_file = writer = None
    if lead:
        (out / "train_config.json").write_text(json.dumps(config_io.to_dict(cfg), indent=1))
        log_path = out / "log.csv"
        new_log = not log_path.is_file() or trainer.step == 0
        log_file = open(log_path, "w" if new_log else "a", newline="")
        writer = csv.writer(log_file)
        if new_log:
            writer.writerow(["step", "wall_s", "lr", "loss", "psnr", "depth_l1"])
    minutes = job["minutes"]
    start = time.monotonic()
    last_ckpt = start
    acc_loss, acc_mse, acc_depth, acc_n = 0.0, 0.0, 0.0, 0
    bar = tqdm(total=cfg.steps, initial=trainer.step, desc="training", unit="step", disable=not progress)
    stopped_by_time = False
    finished = False
    try:
        while trainer.step < cfg.steps:
            now = time.monotonic()
            stop, checkpoint = decide_together(world, [minutes is not None and (now - start) / 60.0 >= minutes,
                                                (now - last_ckpt) / 60.0 >= cfg.checkpoint_minutes])
            if stop:
                stopped_by_time = True
                break
            if checkpoint:
                if lead:
                    _write_checkpoints(trainer, out, {**meta_base, "wall_s": elapsed_before + now - start,
                                                      "steps": trainer.step})
                last_ckpt = now
            figures = trainer.train_step()
            if not math.isfinite(figures.loss):
                raise ArmNbvError(f"the loss became {figures.loss} at step {trainer.step}; lower --lr")
            acc_loss, acc_mse, acc_n = acc_loss + figures.loss, acc_mse + figures.mse, acc_n + 1
            acc_depth += figures.depth_l1
            bar.update(1)
            if trainer.step % cfg.log_every == 0:
                psnr = -10.0 * math.log10(max(acc_mse / acc_n, 1e-10))
                if lead:
                    writer.writerow([trainer.step, round(elapsed_before + time.monotonic() - start, 2),
                                     f"{trainer.lr_at(trainer.step - 1):.3e}", round(acc_loss / acc_n, 5),
                                     round(psnr, 3), round(acc_depth / acc_n, 4)])
                    log_file.flush()
                bar.set_postfix(loss=f"{acc_loss / acc_n:.3f}", psnr=f"{psnr:.2f}")
                acc_loss, acc_mse, acc_depth, acc_n = 0.0, 0.0, 0.0, 0
        finished = True
    finally:
        bar.close()
        wall = elapsed_before + time.monotonic() - start
        if lead:  # also when stopped by an error or Ctrl-C: the run so far is kept
            _write_checkpoints(trainer, out, {**meta_base, "wall_s": wall, "steps": trainer.step})
            log_file.close()
        if finished and world > 1:  # nobody leaves while the first process still writes
            decide_together(world, [False, False])
    return {"steps": trainer.step, "wall_s": wall, "stopped_by_time": stopped_by_time, "objects": len(data),
            "out": str(out)}
