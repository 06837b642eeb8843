"""``openess train-recon``: train (or resume) the small event-to-intensity network, ReconNet.

The recipe is :func:`openess_lite.recipes.recon_net.train_recon_net` (L1 + SSIM on the synthetic
world's true intensity, a CPU-time budget, a checkpoint every epoch); afterwards the command
scores it against the other reconstructions on the test split
(:func:`openess_lite.models.recon_net.evaluate_reconstructions`).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import torch

from ..datasets.synthetic_split import split_path
from ..models.recon_net import RECON_NET_PATH, evaluate_reconstructions
from ..recipes.recon_net import train_recon_net
from .guards import add_force_option, guard_outputs


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--train", default=None, help="training sample file (default: the bundled synthetic train split)")
    parser.add_argument("--test", default=None, help="test split to evaluate on afterwards (default: bundled test split)")
    parser.add_argument("--out", default=str(RECON_NET_PATH), help="where to write the fp16 weights")
    parser.add_argument("--minutes", type=float, default=14.0,
                        help="CPU-time budget of the process in minutes (checked once per epoch)")
    parser.add_argument("--epochs", type=int, default=10, help="number of epochs (the learning rate follows a cosine over them)")
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--crop", type=int, default=None, help="train on square crops of this size (default: whole frames)")
    parser.add_argument("--lr", type=float, default=3e-3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (the machine is shared)")
    parser.add_argument("--checkpoint", default=None, help="resumable training state (default: <out>.ckpt)")
    parser.add_argument("--no-resume", action="store_true", help="ignore an existing checkpoint")
    add_force_option(parser)   # writing into the kit's data/ folder needs it


def main(args) -> int:
    guard_outputs("train-recon", args)   # before any work: nothing bundled or foreign is overwritten
    torch.set_num_threads(args.threads)
    train = args.train or split_path("train")
    model = train_recon_net(train, args.out, minutes=args.minutes, max_epochs=args.epochs, batch_size=args.batch_size,
                            crop=args.crop, lr=args.lr, seed=args.seed, resume=not args.no_resume,
                            checkpoint_path=args.checkpoint)
    test = args.test or split_path("test")
    if Path(test).exists():
        for method, m in evaluate_reconstructions(test, model=model).items():
            print(f"{method:<11} MSE {m['mse']:.4f}  SSIM {m['ssim']:.3f}  (n={m['n']})")
    return 0
