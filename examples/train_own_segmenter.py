"""Train a small segmentation network of your own (plain torch) on a generated data set.

:class:`roadpred.RoadpredDataset` serves a data set's frames as a torch ``Dataset``: ``image`` (1, H, W)
float in [0, 1] (the NIR image), ``label`` (H, W) int64 class ids (``roadpred.perception.metrics.
CLASS_NAMES``: background, road, vehicle, sky, vru, infrastructure; 255 = ignore), resized to the
``resolution`` asked for. The network here is three convolutions; swap in yours. Training data comes
from the training mix (``scenes/train_mix.toml``, seeds apart from the evaluation sequences A-E):

    roadpred generate --scene train_mix --frames 40 --frames-per-sequence 4 --out /tmp/mix
    python examples/train_own_segmenter.py /tmp/mix --steps 200 --out /tmp/my_net.pt
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from torch import nn
from torch.utils.data import DataLoader

import roadpred
from roadpred.perception.metrics import IGNORE_LABEL, N_CLASSES


def small_net(n_classes: int = N_CLASSES, width: int = 16) -> nn.Module:
    """(B, 1, H, W) -> (B, n_classes, H, W) logits."""
    return nn.Sequential(nn.Conv2d(1, width, 5, padding=2), nn.ReLU(),
                         nn.Conv2d(width, width, 5, padding=4, dilation=2), nn.ReLU(),
                         nn.Conv2d(width, n_classes, 1))


def pixel_accuracy(net: nn.Module, loader: DataLoader) -> float:
    """Share of labelled pixels whose argmax class is right."""
    right = total = 0
    with torch.no_grad():
        for batch in loader:
            pred = net(batch["image"]).argmax(1)
            keep = batch["label"] != IGNORE_LABEL
            right += int((pred[keep] == batch["label"][keep]).sum())
            total += int(keep.sum())
    return right / max(total, 1)


def train(data: list[Path], steps: int = 200, resolution: tuple[int, int] = (160, 120), seed: int = 0,
          lr: float = 3e-3) -> tuple[nn.Module, dict]:
    """Train ``small_net`` for ``steps`` Adam steps; ``(net, {"accuracy_before", "accuracy_after"})``."""
    torch.manual_seed(seed)  # torch's own generator, seeded here at the entry point
    dataset = roadpred.RoadpredDataset(data, split="all", resolution=resolution)
    loader = DataLoader(dataset, batch_size=4, shuffle=True, generator=torch.Generator().manual_seed(seed),
                        collate_fn=_collate)
    plain = DataLoader(dataset, batch_size=4, collate_fn=_collate)
    net = small_net()
    before = pixel_accuracy(net, plain)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    loss_fn = nn.CrossEntropyLoss(ignore_index=IGNORE_LABEL)
    step = 0
    while step < steps:
        for batch in loader:
            loss = loss_fn(net(batch["image"]), batch["label"])
            opt.zero_grad()
            loss.backward()
            opt.step()
            step += 1
            if step >= steps:
                break
    return net, {"accuracy_before": before, "accuracy_after": pixel_accuracy(net, plain), "frames": len(dataset)}


def _collate(items: list[dict]) -> dict:
    return {"image": torch.stack([i["image"] for i in items]), "label": torch.stack([i["label"] for i in items])}


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("data", type=Path, nargs="+", help="data set folder(s) from roadpred generate")
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--resolution", default="160x120", metavar="WxH")
    p.add_argument("--out", type=Path, default=None, help="save the state dict here")
    args = p.parse_args(argv)
    w, h = (int(v) for v in args.resolution.split("x"))
    net, stats = train(args.data, args.steps, (w, h))
    if args.out is not None:
        torch.save(net.state_dict(), args.out)
    sys.stdout.write(f"{stats['frames']} frames: pixel accuracy {stats['accuracy_before']:.3f} before, "
                     f"{stats['accuracy_after']:.3f} after {args.steps} steps\n")
    return stats


if __name__ == "__main__":
    main()
