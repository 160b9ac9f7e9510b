"""DDP on CPU: two gloo processes train together and end with identical parameters."""

import os
import socket

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from safetensors.torch import load_file, save_file

from aloha_gpa.training import make_keyframe_train_config, make_train_config, train


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _worker(rank: int, world_size: int, port: int, policy: str, data: str, out: str) -> None:
    os.environ.update(
        {
            "MASTER_ADDR": "127.0.0.1",
            "MASTER_PORT": str(port),
            "RANK": str(rank),
            "WORLD_SIZE": str(world_size),
        }
    )
    torch.set_num_threads(1)
    settings = {"preset": "smoke", "steps": 3, "val_every": 3, "checkpoint_every": 3, "val_batches": 1}
    if policy == "act":
        config = make_train_config(policy, data, f"{out}/run", **settings)
    else:
        config = make_keyframe_train_config(policy, [data], f"{out}/run", **settings)
    summary = train(config, show_progress=False)
    # Parameters only: BatchNorm running statistics are per rank between DDP's buffer broadcasts.
    state = {k: v.detach().contiguous() for k, v in summary.policy.named_parameters()}
    save_file(state, f"{out}/rank{rank}.safetensors")
    dist.destroy_process_group()


@pytest.mark.parametrize("policy", ["act", "rvt2"])
def test_two_gloo_processes_keep_identical_parameters(policy, data_folder, keyframe_tasks, tmp_path):
    data = data_folder if policy == "act" else keyframe_tasks
    mp.spawn(_worker, args=(2, _free_port(), policy, str(data), str(tmp_path)), nprocs=2, join=True)
    ranks = [load_file(tmp_path / f"rank{r}.safetensors") for r in (0, 1)]
    assert ranks[0].keys() == ranks[1].keys()
    assert all(torch.equal(ranks[0][k], ranks[1][k]) for k in ranks[0])
    saved = load_file(tmp_path / "run" / "checkpoints" / "last" / "model.safetensors")  # rank 0 wrote it
    assert all(torch.equal(saved[k], ranks[0][k]) for k in ranks[0])
