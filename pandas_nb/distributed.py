"""Distributed data parallel for training: the process group, this process's place in it, and the
few collective steps the training loop takes.

Training runs unchanged under ``torchrun --nproc_per_node N``: :func:`start_process_group` opens
the group from torchrun's environment (gloo on CPU, nccl on CUDA), every process draws its own
targets, ``DistributedDataParallel`` averages the gradients (:func:`wrap`), and rank 0 validates
and writes checkpoints. Outside a process group every function here is the one-process case:
rank 0 of 1, and the collectives do nothing.

>>> rank_and_world()
(0, 1)
>>> barrier()  # nothing to wait for in one process
"""

from __future__ import annotations

import os

import torch
import torch.distributed as dist
import torch.nn as nn

__all__ = ["rank_and_world", "world_from_env", "start_process_group", "stop_process_group", "device_for_rank",
           "barrier", "all_mean", "from_rank0", "wrap", "replica_max_abs_diff"]


def rank_and_world() -> tuple[int, int]:
    """(rank, world_size) of the default process group, (0, 1) when not distributed."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def world_from_env(environ=None) -> tuple[int, int]:
    """(rank, world_size) that torchrun gives this process (``RANK``, ``WORLD_SIZE``), (0, 1) without it.

    >>> world_from_env({"RANK": "1", "WORLD_SIZE": "2"}), world_from_env({})
    ((1, 2), (0, 1))
    """
    env = os.environ if environ is None else environ
    return int(env.get("RANK", "0")), int(env.get("WORLD_SIZE", "1"))


def start_process_group(device: str = "cpu") -> bool:
    """Open the default process group when torchrun started several processes and none is open.

    The backend is nccl for ``device="cuda"`` (each process on the GPU ``LOCAL_RANK``), gloo
    otherwise. Returns True when this call opened the group (close it with
    :func:`stop_process_group`), False when there is one process or a group was already open.
    """
    if world_from_env()[1] <= 1 or dist.is_initialized():
        return False
    if device == "cuda":
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    dist.init_process_group(backend="nccl" if device == "cuda" else "gloo")
    return True


def stop_process_group() -> None:
    """Close the default process group (when one is open)."""
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def device_for_rank(device: str) -> torch.device:
    """The torch device of this process: ``device`` ("cpu" or "cuda"), under DDP on CUDA the GPU of
    its local rank.

    Raises:
        ValueError: ``"cuda"`` asked for and torch sees no CUDA device.
    """
    out = torch.device(device)
    if out.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("train: device 'cuda' requested but torch sees no CUDA device")
    rank, world = rank_and_world()
    if out.type == "cuda" and world > 1:
        out = torch.device("cuda", int(os.environ.get("LOCAL_RANK", rank)) % torch.cuda.device_count())
    return out


def barrier() -> None:
    """Wait for every process of the group (nothing in one process)."""
    if rank_and_world()[1] > 1:
        dist.barrier()


def all_mean(values: torch.Tensor) -> torch.Tensor:
    """The mean of ``values`` (a tensor of any shape) over the processes: a new tensor (the
    tensor itself divided by 1 in one process)."""
    world = rank_and_world()[1]
    out = values.clone()
    if world > 1:
        dist.all_reduce(out)
    return out / world


def from_rank0(values: torch.Tensor) -> torch.Tensor:
    """Rank 0's ``values`` on every process (a new tensor; the tensor itself in one process):
    how a decision taken on rank 0 (the validation, the schedule) reaches the others."""
    out = values.clone()
    if rank_and_world()[1] > 1:
        dist.broadcast(out, src=0)
    return out


def wrap(module: nn.Module, device: torch.device) -> nn.Module:
    """``module`` under ``DistributedDataParallel`` when there are several processes, else itself."""
    if rank_and_world()[1] <= 1:
        return module
    from torch.nn.parallel import DistributedDataParallel

    return DistributedDataParallel(module, device_ids=[device.index] if device.type == "cuda" else None)


def replica_max_abs_diff(model: nn.Module) -> float:
    """The largest difference between any parameter of any process's copy of ``model`` and rank 0's
    (0.0 when DDP kept the replicas equal, and in one process)."""
    world = rank_and_world()[1]
    if world <= 1:
        return 0.0
    flat = torch.cat([p.detach().reshape(-1).to(torch.float64) for p in model.parameters()])
    gathered = [torch.empty_like(flat) for _ in range(world)]
    dist.all_gather(gathered, flat)
    return max(float((g - gathered[0]).abs().max()) for g in gathered)
