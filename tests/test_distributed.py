"""Multi-process training: ``torchrun --nproc-per-node 2 -m openess_lite.commands.train`` on the
CPU (gloo) follows the one-process loss curve of the same global batch, resumes from rank 0's checkpoint
and evaluates once.

Tolerance: each step's losses within 2 % of one process's. What differs, and why not exactly: every
process normalises with the BatchNorm statistics of its own half of the batch (SyncBatchNorm needs a
GPU), and the Dice term of T2E is a ratio over the local batch; F2E contrasts the superpixels of the
global batch (gathered), the batches and flips are the same samples.
"""
import json
import os
import shutil
import socket
import subprocess
import sys

import pytest

from openess_lite import cache as C
from openess_lite import distill_data as DD
from openess_lite import train as T
from openess_lite import train_config as TC

from toy_data import H, W, make_toy_split, toy_teachers

pytestmark = pytest.mark.clients   # torchrun starts real processes (see docs/testing.md)

TORCHRUN = shutil.which("torchrun") or os.path.join(os.path.dirname(sys.executable), "torchrun")


def free_port() -> int:
    with socket.socket() as s:  # torchrun's --master-port 0 does not pick one: ask the OS
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_torchrun(args, tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [TORCHRUN, "--nproc-per-node", "2", "--master-port", str(free_port()), "-m", "openess_lite.commands.train", *args,
           "--no-progress", "--threads", "1"]
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-4000:]
    return done


@pytest.mark.skipif(not os.path.exists(TORCHRUN), reason="torchrun not found")
def test_two_processes_follow_one_process_resume_and_evaluate_once(tmp_path):
    split = make_toy_split(tmp_path / "toy.h5")
    test = make_toy_split(tmp_path / "test.h5", n=4, seed=2)
    for path in (split, test):
        C.build_cache(path, tmp_path / f"{path.stem}.cache.h5", C.CacheParams(n_superpixels=8),
                      teachers=toy_teachers(H, W), progress=False)
    common = ["--data", str(split), "--cache", str(tmp_path / "toy.cache.h5"), "--steps", "4", "--batch-size", "4",
              "--seed", "0", "--checkpoint", str(tmp_path / "ckpt.pt"), "--checkpoint-every", "1"]
    run_torchrun(common + ["--stop-after", "2"], tmp_path)                     # interrupted after 2 steps
    run_torchrun(common + ["--test", str(test), "--test-cache", str(tmp_path / "test.cache.h5"),
                           "--out", str(tmp_path / "two.json")], tmp_path)     # resumed to 4, evaluated
    two = json.loads((tmp_path / "two.json").read_text())
    assert two["world_size"] == 2 and two["resumed_from"] == 2 and len(two["history"]) == 4
    assert set(two["metrics"]) >= {"miou", "miou_official", "acc"}

    cfg = TC.TrainConfig(steps=4, batch_size=4, seed=0)
    one = T.train(cfg, DD.StreamingDistillData(split, tmp_path / "toy.cache.h5"), progress=False)
    for a, b in zip(one.history, two["history"]):
        for k in ("loss", "f2e", "t2e"):
            assert b[k] == pytest.approx(a[k], rel=0.02), (a["step"], k, a[k], b[k])
        assert b["lr"] == pytest.approx(a["lr"])
