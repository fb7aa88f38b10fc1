"""Training the uncertainty renderer on rendered multi-view data (``arm-nbv train``).

Each step draws ``objects_per_batch`` objects; for each, one target view and 3–5
reference views (``min_references``–``max_references``; half of the time among the
target's nearest views by direction, as a planner picks them, else anywhere), and
``rays_per_object`` random pixels of the target. The loss is the logistic-normal NLL
(paper Eq. 2) averaged over the rays, plus (``depth_weight``) an auxiliary L1 loss on
the marcher's final distance against the rendered depth and, if ``view_weight`` > 0, a
view-level calibration term on each target view's mean uncertainty. Adam with a linear
warm-up and a cosine decay of the learning rate over ``steps`` (see the model card for
why not the paper's 1e-5).

The run folder ``--out`` holds ``train_config.json`` (the resolved settings),
``log.csv`` (step, time, lr, loss, PSNR of the mean colour, depth L1), ``last.pt`` (weights,
optimizer and generator states: ``--resume`` continues from it exactly) and
``model.pt`` (weights only, what ``load_model`` reads), both written every
``checkpoint_minutes`` and at the end. ``--minutes`` stops early (the schedule does not
change, so a run cut by time is a prefix of the full run); same seed and settings, same
result for the same number of steps on the same machine.

``--processes N`` trains data-parallel on the CPU: N spawned processes (gloo) draw the
same batches from one seed, each builds and differentiates its N-th of the step's objects,
and one all-reduce per step averages their gradients, so every process takes the step one
process would have taken (to float rounding; the view term's random draws differ). The
first process logs and writes the checkpoints; a run resumes with any number of processes.
``arm-nbv bench train`` measures what it buys against ``--threads``.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from . import config as config_io
from .camera import Intrinsics
from .errors import ArmNbvError, CheckpointError
from .nn.checkpoint import model_from_checkpoint, read_checkpoint, save_checkpoint
from .nn.config import ModelConfig
from .nn.methods import METHODS, build_model, check_method, read_method_checkpoint, save_method_checkpoint
from .nn.methods import training_loss as method_training_loss
from .nn.loss import logistic_normal_nll, view_log_means, view_pair_ranking_loss, view_ranking_loss
from .nn.network import GROWN_INPUTS, References, UncertaintyNetwork, initialise_from
from .nn.runtime import set_threads
from .nn.render import normalise_poses

log = logging.getLogger(__name__)

__all__ = ["TrainConfig", "TrainingData", "Trainer", "train"]


@dataclass(frozen=True)
class TrainConfig:
    """Settings of one training run (written to ``train_config.json``)."""

    model: ModelConfig = field(default_factory=ModelConfig)
    """The architecture (stored in every checkpoint)."""
    steps: int = 10_000
    """Optimisation steps; the learning-rate schedule spans them."""
    lr: float = 5e-4
    """Peak learning rate of Adam."""
    lr_min: float = 2e-5
    """Learning rate at the end of the cosine decay."""
    warmup_steps: int = 200
    """Linear warm-up from 0 to ``lr``."""
    weight_decay: float = 0.0
    """Adam weight decay."""
    grad_clip: float = 1.0
    """Gradient norm clip."""
    objects_per_batch: int = 4
    """Objects (each with its own target and references) per step."""
    rays_per_object: int = 256
    """Random target pixels per object per step."""
    min_references: int = 3
    """Fewest references per sample."""
    max_references: int = 5
    """Most references per sample (the number is drawn per step)."""
    depth_weight: float = 1.0
    """Weight of an auxiliary L1 loss between the marcher's final t and the rendered depth
    along the ray (normalised units). Not in the paper (its Eq. 2 alone: set 0); with it
    the LSTM marcher learns where surfaces are within a CPU budget instead of days."""
    nll_beta: float = 0.0
    """β of the β-NLL weighting of Eq. 2 (:func:`arm_nbv.nn.loss.logistic_normal_nll`); 0 is
    the paper's loss."""
    view_weight: float = 0.0
    """Weight of a view-level calibration term (:func:`arm_nbv.nn.loss.view_calibration_loss`):
    each target view's mean uncertainty over its rays against their mean squared error, on
    a log scale, training the variance only. Not in the paper (0: Eq. 2 alone); it asks
    for what a planner reads, a view's mean uncertainty that ranks as its error does."""
    view_samples: int = 64
    """Logit-normal draws per channel for that term."""
    views_per_object: int = 1
    """Target views drawn per object of a step, each with its own references: the step's
    ``objects_per_batch`` entries are ``objects_per_batch / views_per_object`` objects,
    each ``views_per_object`` times."""
    rank_weight: float = 0.0
    """Weight of a term on how an object's views rank (:func:`arm_nbv.nn.loss.view_ranking_loss`:
    the spread of their log ratios of mean uncertainty to error about the object's own
    mean), training the variance only; needs ``views_per_object`` ≥ 2. 0: off."""
    rank_loss: str = "spread"
    """Which ranking term ``rank_weight`` weighs: ``"spread"`` (:func:`arm_nbv.nn.loss.view_ranking_loss`)
    or ``"pairs"`` (:func:`arm_nbv.nn.loss.view_pair_ranking_loss`: only the order of each
    pair of an object's views, by their errors)."""
    rank_scale: float = 0.1
    """The log-uncertainty margin of the ``"pairs"`` term."""
    object_rays: float = 0.0
    """Fraction of each object's rays drawn among the pixels where the target view sees the
    object (its mask), the rest uniformly over the image; 0 draws all uniformly. The object
    is a small part of most views; this gives it more of the gradient without changing the
    per-pixel optimum of Eq. 2."""
    nearest_probability: float = 0.5
    """Probability to draw the references among the target's ``nearest_pool`` nearest views."""
    nearest_pool: int = 10
    """Size of that pool."""
    train_only: tuple[str, ...] = ()
    """Train only these modules of the network (names as in ``UncertaintyNetwork``, e.g.
    ``("mlp_out",)``), the rest frozen; empty trains everything. With ``mlp_out`` alone
    the march, and so the depth, stays as it was: a stage that retunes the colour and the
    uncertainty read at the final point, and costs a forward pass of the march per step."""
    seed: int = 0
    """Seeds the initial weights and every draw."""
    log_every: int = 25
    """Steps between CSV rows (averages since the previous row)."""
    checkpoint_minutes: float = 5.0
    """Minutes between checkpoints."""

    def __post_init__(self):
        if not 1 <= self.min_references <= self.max_references:
            raise ValueError(f"need 1 ≤ min_references ≤ max_references, got {self.min_references}, "
                             f"{self.max_references}")
        if self.steps < 1 or self.objects_per_batch < 1 or self.rays_per_object < 1:
            raise ValueError("steps, objects_per_batch and rays_per_object must be ≥ 1")
        if not 0.0 <= self.nearest_probability <= 1.0:
            raise ValueError(f"nearest_probability is a probability in [0, 1], got {self.nearest_probability}")
        if not 0.0 <= self.object_rays <= 1.0:
            raise ValueError(f"object_rays is a fraction in [0, 1], got {self.object_rays}")
        if any(not isinstance(m, str) or not m for m in self.train_only):
            raise ValueError(f"train_only names modules of the network, got {self.train_only!r}")
        if self.view_weight < 0 or self.view_samples < 2:
            raise ValueError(f"need view_weight ≥ 0 and view_samples ≥ 2, got {self.view_weight}, {self.view_samples}")
        if self.views_per_object < 1 or self.objects_per_batch % self.views_per_object:
            raise ValueError(f"views_per_object must be ≥ 1 and divide objects_per_batch ({self.objects_per_batch}), "
                             f"got {self.views_per_object}")
        if self.rank_weight < 0 or (self.rank_weight > 0 and self.views_per_object < 2):
            raise ValueError(f"rank_weight ≥ 0 ranks the views of one object: it needs views_per_object ≥ 2, "
                             f"got rank_weight {self.rank_weight} with views_per_object {self.views_per_object}")
        if self.rank_loss not in ("spread", "pairs") or self.rank_scale <= 0:
            raise ValueError(f"rank_loss is 'spread' or 'pairs' and rank_scale > 0, got {self.rank_loss!r}, "
                             f"{self.rank_scale}")
        if self.depth_weight < 0 or not 0.0 <= self.nll_beta <= 1.0:
            raise ValueError(f"need depth_weight ≥ 0 and 0 ≤ nll_beta ≤ 1, got {self.depth_weight}, {self.nll_beta}")


class TrainingData:
    """Every object folder of a data directory in memory at the model's input size.

    Attributes:
        images: per object ``(V, 3, H, W)`` uint8 tensors.
        poses: per object ``(V, 4, 4)`` float32 camera_to_world in the normalised frame.
        object_pixels: per object, per view, the flat indices of the pixels that see the
            object (None unless loaded with ``masks``).
        intrinsics: the (shared) intrinsics at ``(H, W)``.
        names: object names.
    """

    def __init__(self, folders: list[Path], height: int, width: int, progress: bool = True, masks: bool = False):
        from tqdm import tqdm

        from .data import load_object

        if not folders:
            raise ArmNbvError("no rendered objects found: run `arm-nbv data --out DIR` first and pass --data DIR")
        if height != width:
            raise ArmNbvError(f"training data is square; the model input is {height}×{width}")
        self.images, self.poses, self.directions, self.names, self.ray_depth = [], [], [], [], []
        self.object_pixels: list[list[torch.Tensor]] | None = [] if masks else None
        intr = None
        for folder in tqdm(folders, desc="loading data", unit="obj", disable=not progress):
            ob = load_object(folder, size=height, depth=True, mask=masks)
            if intr is None:
                intr = ob.intrinsics
            elif not np.allclose([intr.fx, intr.fy, intr.cx, intr.cy],
                                 [ob.intrinsics.fx, ob.intrinsics.fy, ob.intrinsics.cx, ob.intrinsics.cy]):
                raise ArmNbvError(f"{folder}: its camera differs from the first object's; "
                                  "render all training data with one camera")
            T = normalise_poses(ob.camera_to_world, ob.scene_center, ob.scene_radius)
            self.images.append(torch.from_numpy(ob.rgb).permute(0, 3, 1, 2).contiguous())
            self.poses.append(torch.as_tensor(T, dtype=torch.float32))
            d = T[:, :3, 3] / np.linalg.norm(T[:, :3, 3], axis=1, keepdims=True)
            self.directions.append(d)
            self.names.append(ob.name)
            if masks:
                self.object_pixels.append([torch.from_numpy(np.flatnonzero(m).astype(np.int32)) for m in ob.mask])
            self.ray_depth.append(ob.depth.reshape(len(ob.depth), -1) / ob.scene_radius)  # z-depth, normalised
        self.intrinsics: Intrinsics = intr
        u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
        d_cam = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1).reshape(-1, 3)
        ray_scale = np.linalg.norm(d_cam, axis=1).astype(np.float32)  # distance along the ray per unit z-depth
        self.ray_depth = [torch.from_numpy((d * ray_scale).astype(np.float16)) for d in self.ray_depth]
        self.pixel_directions = torch.as_tensor(d_cam, dtype=torch.float32)  # (H*W, 3) camera frame

    def __len__(self) -> int:
        return len(self.images)

    @property
    def views(self) -> int:
        return sum(len(x) for x in self.images)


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
        self.method = check_method(method)  # ours, or a baseline of Table I (arm_nbv.nn.methods)
        if (cfg.view_weight > 0 or cfg.rank_weight > 0) and self.method != "ours":
            raise ArmNbvError(f"--view-weight calibrates the logit-normal uncertainty of --method ours; "
                              f"{self.method} has its own loss (use --view-weight 0)")
        self.model = (model or build_model(method, cfg.model)).to(device).train()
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

    def forward(self, batch) -> tuple[torch.Tensor, torch.Tensor]:
        refs = self.references(batch)
        if self.method == "ours":
            mu, logvar, t = self.model(batch["origins"], batch["dirs"], refs)
            loss = logistic_normal_nll(mu, logvar, batch["target"], beta=self.cfg.nll_beta).mean()
            mse = ((torch.sigmoid(mu) - batch["target"]) ** 2).mean()
            if self.cfg.view_weight > 0 or self.cfg.rank_weight > 0:
                log_unc, log_err = view_log_means(mu, logvar, batch["target"], self.cfg.view_samples)
                ratio = log_unc - log_err
                loss = loss + self.cfg.view_weight * (ratio ** 2).mean()
                if self.cfg.rank_weight > 0:
                    group = self.cfg.views_per_object
                    rank = (view_pair_ranking_loss(log_unc, log_err, group, self.cfg.rank_scale)
                            if self.cfg.rank_loss == "pairs" else view_ranking_loss(ratio, group))
                    loss = loss + self.cfg.rank_weight * rank
        else:  # a baseline: its own network or loss, everything else alike
            loss, mse, t = method_training_loss(self.method, self.model, batch["origins"], batch["dirs"], refs,
                                                batch["target"])
        depth_l1 = (t - batch["depth"]).abs().mean()
        if self.cfg.depth_weight > 0:
            loss = loss + self.cfg.depth_weight * depth_l1
        self._last_depth_l1 = depth_l1.item()
        return loss, mse

    def train_step(self) -> tuple[float, float]:
        lr = self.lr_at(self.step)
        for g in self.optimizer.param_groups:
            g["lr"] = lr
        batch = self.sample_batch()
        loss, mse = self.forward(batch)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        loss, mse = loss.item(), mse.item()
        if self.world > 1:
            loss, mse = self._average_over_processes(loss, mse)
        if self.cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self._trainable, self.cfg.grad_clip)
        self.optimizer.step()
        self.step += 1
        return loss, mse

    def _average_over_processes(self, loss: float, mse: float) -> tuple[float, float]:
        """Average the gradients and the step's figures over the processes, in one message.

        Each process's loss is the mean over its equal share of the step's objects, so the
        average is the gradient of the whole step's mean: what one process would compute."""
        import torch.distributed as dist

        grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in self._trainable]
        figures = torch.tensor([loss, mse, self._last_depth_l1], dtype=grads[0].dtype, device=grads[0].device)
        flat = torch.cat([g.reshape(-1) for g in grads] + [figures])
        dist.all_reduce(flat)
        flat /= self.world
        offset = 0
        for p, g in zip(self._trainable, grads):
            p.grad = flat[offset:offset + g.numel()].view_as(p)
            offset += g.numel()
        loss, mse, self._last_depth_l1 = flat[offset:].tolist()
        return loss, mse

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
    m = trainer.method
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
    from .data import list_objects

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
    return _spawn(job, processes)


def _spawn(job: dict, processes: int) -> dict:
    """Run ``_train_process`` in ``processes`` fresh processes; the first one's summary."""
    import tempfile

    import torch.multiprocessing as mp
    from torch.multiprocessing.spawn import ProcessException

    logging.getLogger("torch.multiprocessing.spawn").setLevel(logging.ERROR)  # "terminating process …" on a failure
    ctx = mp.get_context("spawn")
    results = ctx.SimpleQueue()
    with tempfile.TemporaryDirectory(prefix="arm-nbv-train-") as tmp:
        job = {**job, "rendezvous": f"file://{Path(tmp) / 'rendezvous'}", "log_level": logging.getLogger().level}
        failure = None
        try:
            mp.start_processes(_spawned, args=(processes, job, results), nprocs=processes, start_method="spawn")
        except ProcessException as exc:
            failure = exc
    messages = {}
    while not results.empty():
        kind, value = results.get()
        messages.setdefault(kind, value)  # the first error, the summary
    if failure is not None:
        raise ArmNbvError(messages.get("error", f"a training process failed: {failure}")) from None
    return messages["summary"]


def _spawned(rank: int, world: int, job: dict, results) -> None:
    import datetime

    import torch.distributed as dist

    logging.basicConfig(level=job["log_level"], format="%(levelname)s %(name)s: %(message)s")
    dist.init_process_group("gloo", init_method=job["rendezvous"], rank=rank, world_size=world,
                            timeout=datetime.timedelta(minutes=30))
    try:
        summary = _train_process(rank, world, job)
        if rank == 0:
            results.put(("summary", summary))
    except ArmNbvError as exc:
        results.put(("error", str(exc)))
        raise
    finally:
        dist.destroy_process_group()


def _control(world: int, flags: list[bool]) -> list[bool]:
    """The first process's decisions (stop, checkpoint), the same in every process."""
    if world == 1:
        return flags
    import torch.distributed as dist

    t = torch.tensor([float(f) for f in flags])
    dist.broadcast(t, 0)
    return [bool(v) for v in t.tolist()]


def _train_process(rank: int, world: int, job: dict) -> dict:
    """One process of a run (the only one, or ``rank`` of ``world`` data-parallel ones)."""
    from tqdm import tqdm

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
        import torch.distributed as dist

        for t in trainer.model.state_dict().values():
            dist.broadcast(t, 0)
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
            stop, checkpoint = _control(world, [minutes is not None and (now - start) / 60.0 >= minutes,
                                                (now - last_ckpt) / 60.0 >= cfg.checkpoint_minutes])
            if stop:
                stopped_by_time = True
                break
            if checkpoint:
                if lead:
                    _write_checkpoints(trainer, out, {**meta_base, "wall_s": elapsed_before + now - start,
                                                      "steps": trainer.step})
                last_ckpt = now
            loss, mse = trainer.train_step()
            if not math.isfinite(loss):
                raise ArmNbvError(f"the loss became {loss} at step {trainer.step}; lower --lr")
            acc_loss, acc_mse, acc_n = acc_loss + loss, acc_mse + mse, acc_n + 1
            acc_depth += trainer._last_depth_l1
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
            _control(world, [False, False])
    return {"steps": trainer.step, "wall_s": wall, "stopped_by_time": stopped_by_time, "objects": len(data),
            "out": str(out)}


# ---------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = TrainConfig()
    parser.add_argument("--data", required=True, help="folder made by `arm-nbv data` (its train split is used)")
    parser.add_argument("--out", required=True, help="run folder: checkpoints, log.csv, train_config.json")
    parser.add_argument("--steps", type=int, default=d.steps, help=f"optimisation steps (default: {d.steps})")
    parser.add_argument("--minutes", type=float, default=None, help="stop after this wall time [min]")
    parser.add_argument("--lr", type=float, default=d.lr, help=f"peak learning rate (default: {d.lr})")
    parser.add_argument("--lr-min", type=float, default=d.lr_min, help=f"final learning rate (default: {d.lr_min})")
    parser.add_argument("--batch-objects", type=int, default=d.objects_per_batch,
                        help=f"objects per step (default: {d.objects_per_batch})")
    parser.add_argument("--rays", type=int, default=d.rays_per_object,
                        help=f"rays per object per step (default: {d.rays_per_object})")
    parser.add_argument("--depth-weight", type=float, default=d.depth_weight,
                        help=f"weight of the auxiliary depth L1 loss (default: {d.depth_weight}; 0: colour only)")
    parser.add_argument("--nll-beta", type=float, default=d.nll_beta,
                        help=f"β-NLL exponent on Eq. 2 (default: {d.nll_beta}, the paper's loss)")
    parser.add_argument("--view-weight", type=float, default=d.view_weight,
                        help="weight of a view-level calibration term: each target view's mean uncertainty against "
                             f"its mean squared error, on a log scale (default: {d.view_weight}: Eq. 2 alone)")
    parser.add_argument("--views-per-object", type=int, default=d.views_per_object,
                        help="target views drawn per object of a step, each with its own references "
                             f"(divides --batch-objects; default: {d.views_per_object})")
    parser.add_argument("--rank-weight", type=float, default=d.rank_weight,
                        help="weight of a term on how each object's views rank: the spread of their log ratios of "
                             "mean uncertainty to error (needs --views-per-object ≥ 2; default: "
                             f"{d.rank_weight}: off)")
    parser.add_argument("--rank-loss", choices=("spread", "pairs"), default=d.rank_loss,
                        help="the ranking term: 'spread' of the log ratios, or 'pairs' (only the order of each pair of "
                             f"an object's views; default: {d.rank_loss})")
    parser.add_argument("--rank-scale", type=float, default=d.rank_scale,
                        help=f"log-uncertainty margin of the 'pairs' term (default: {d.rank_scale})")
    parser.add_argument("--object-rays", type=float, default=d.object_rays,
                        help=f"fraction of the rays drawn on the object's pixels (default: {d.object_rays}: all uniform)")
    parser.add_argument("--nearest-probability", type=float, default=d.nearest_probability,
                        help=f"probability to draw the references among the target's {d.nearest_pool} nearest views, "
                             f"else anywhere (default: {d.nearest_probability})")
    parser.add_argument("--train-only", default="",
                        help="comma-separated modules of the network to train, the rest frozen "
                             "(e.g. mlp_out: a stage that keeps the march and its depth; default: all)")
    parser.add_argument("--model-config", default=None,
                        help="YAML file of ModelConfig fields overriding the default architecture")
    parser.add_argument("--max-objects", type=int, default=None, help="use only the first N training objects")
    parser.add_argument("--seed", type=int, default=d.seed, help=f"seed (default: {d.seed})")
    parser.add_argument("--method", choices=METHODS, default="ours",
                        help="uncertainty method: ours (Eq. 2), or the baselines of Table I: entropy (volume "
                             "rendering, Lee et al.), confidence (Rosu et al.'s loss) (default: ours)")
    parser.add_argument("--device", default=None, help="torch device (default: cuda if present, else cpu)")
    parser.add_argument("--threads", type=int, default=1, help="CPU threads for torch, per process (default: 1)")
    parser.add_argument("--processes", type=int, default=1,
                        help="CPU processes sharing each step's objects (data-parallel; the same run up to float "
                             "rounding; faster where the cores are free: see arm-nbv bench train; default: 1)")
    parser.add_argument("--checkpoint-minutes", type=float, default=d.checkpoint_minutes,
                        help=f"minutes between checkpoints (default: {d.checkpoint_minutes})")
    parser.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    parser.add_argument("--init", default=None,
                        help="start from the weights of this checkpoint (a second schedule after a first run)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    import shlex
    import sys

    set_threads(args.threads)
    model_cfg = ModelConfig()
    if args.model_config:
        model_cfg = config_io.load(ModelConfig, args.model_config)
    try:
        cfg = TrainConfig(model=model_cfg, steps=args.steps, lr=args.lr, lr_min=args.lr_min,
                          objects_per_batch=args.batch_objects, rays_per_object=args.rays, seed=args.seed,
                          checkpoint_minutes=args.checkpoint_minutes, depth_weight=args.depth_weight,
                          nll_beta=args.nll_beta, object_rays=args.object_rays, view_weight=args.view_weight,
                          views_per_object=args.views_per_object, rank_weight=args.rank_weight,
                          rank_loss=args.rank_loss, rank_scale=args.rank_scale,
                          nearest_probability=args.nearest_probability,
                          train_only=tuple(m.strip() for m in args.train_only.split(",") if m.strip()))
    except ValueError as exc:
        raise ArmNbvError(f"invalid training settings: {exc}") from None
    command = "arm-nbv " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    summary = train(cfg, args.data, args.out, minutes=args.minutes, device=args.device, resume=args.resume,
                    progress=not args.no_progress, command=command, max_objects=args.max_objects,
                    method=args.method, init=args.init, processes=args.processes)
    print(f"trained {summary['steps']} steps in {summary['wall_s'] / 60:.1f} min on {summary['objects']} objects; "
          f"model: {Path(args.out) / 'model.pt'}")
    return 0
