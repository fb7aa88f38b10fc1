"""Data-parallel training on the CPU (``train(..., processes=N)``, ``arm-nbv train --processes N``).

N spawned processes (gloo) draw the same batches from one seed, each builds and
differentiates its N-th of the step's objects, and one all-reduce per step averages their
gradients, so every process takes the step one process would have taken (to float
rounding; the view term's random draws differ). The first process logs and writes the
checkpoints, and decides for all when to stop and when to checkpoint; a run resumes with
any number of processes. ``arm-nbv bench train`` measures what it buys against
``--threads``.
"""

from __future__ import annotations

import datetime
import logging
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from torch.multiprocessing.spawn import ProcessException

from ..errors import ArmNbvError

__all__ = ["spawn", "average_over_processes", "decide_together", "share_weights"]


def spawn(run: Callable[[int, int, dict], dict], job: dict, processes: int) -> dict:
    """Run ``run(rank, processes, job)`` in ``processes`` fresh processes; the first one's summary.

    ``run`` is a module-level function (the processes are spawned: it is imported by
    name); an :class:`~arm_nbv.errors.ArmNbvError` in any process ends the run with the
    first such message."""
    logging.getLogger("torch.multiprocessing.spawn").setLevel(logging.ERROR)  # "terminating process …" on a failure
    ctx = mp.get_context("spawn")
    results = ctx.SimpleQueue()
    with tempfile.TemporaryDirectory(prefix="arm-nbv-train-") as tmp:
        job = {**job, "rendezvous": f"file://{Path(tmp) / 'rendezvous'}", "log_level": logging.getLogger().level}
        failure = None
        try:
            mp.start_processes(_spawned, args=(processes, run, job, results), nprocs=processes,
                               start_method="spawn")
        except ProcessException as exc:
            failure = exc
    messages = {}
    while not results.empty():
        kind, value = results.get()
        messages.setdefault(kind, value)  # the first error, the summary
    if failure is not None:
        raise ArmNbvError(messages.get("error", f"a training process failed: {failure}")) from None
    return messages["summary"]


def _spawned(rank: int, world: int, run: Callable[[int, int, dict], dict], job: dict, results) -> None:
    logging.basicConfig(level=job["log_level"], format="%(levelname)s %(name)s: %(message)s")
    dist.init_process_group("gloo", init_method=job["rendezvous"], rank=rank, world_size=world,
                            timeout=datetime.timedelta(minutes=30))
    try:
        summary = run(rank, world, job)
        if rank == 0:
            results.put(("summary", summary))
        # leave together: a process that tears its gloo pairs down while the other still
        # uses them can abort ("terminate called without an active exception"); after a
        # failure there is no barrier, the spawner ends the others
        dist.barrier()
    except ArmNbvError as exc:
        results.put(("error", str(exc)))
        raise
    finally:
        dist.destroy_process_group()


def average_over_processes(params: Sequence[torch.Tensor], figures: Sequence[float], world: int) -> list[float]:
    """Average the gradients of ``params`` and the step's ``figures`` over the processes, in
    one message; the gradients are replaced by their averages, the averaged figures returned.

    Each process's loss is the mean over its equal share of the step's objects, so the
    average is the gradient of the whole step's mean: what one process would compute."""
    grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in params]
    values = torch.tensor(list(figures), dtype=grads[0].dtype, device=grads[0].device)
    flat = torch.cat([g.reshape(-1) for g in grads] + [values])
    dist.all_reduce(flat)
    flat /= world
    offset = 0
    for p, g in zip(params, grads):
        p.grad = flat[offset:offset + g.numel()].view_as(p)
        offset += g.numel()
    return flat[offset:].tolist()


def decide_together(world: int, flags: list[bool]) -> list[bool]:
    """The first process's decisions (stop, checkpoint), the same in every process."""
    if world == 1:
        return flags
    t = torch.tensor([float(f) for f in flags])
    dist.broadcast(t, 0)
    return [bool(v) for v in t.tolist()]


def share_weights(model: torch.nn.Module) -> None:
    """The first process's weights in every process, whatever each one read."""
    for t in model.state_dict().values():
        dist.broadcast(t, 0)
