"""Training of the DOPE-style network on the synthetic dataset (``manway train pose``).

CPU only, one thread (the machine's 2 cores are shared): Adam with a cosine learning
rate, batches of 32, photometric augmentation (brightness, contrast, per-channel gain,
pixel noise), for a wall-time budget. Losses: belief MSE weighted towards the peaks, and
affinity MSE where the target field is defined. Writes the checkpoint and, beside it, a
JSON record of the data, settings, per-epoch losses, validation keypoint error and the
training time.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

from manway.perception.dope import STRIDE, DopeNet, extract_keypoints, make_targets, to_tensor
from manway.twin.errors import InvalidInputError

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "models" / "dope_compartment.pt"


def _augment(x: torch.Tensor, g: torch.Generator) -> torch.Tensor:
    b = x.shape[0]
    gain = 0.6 + 0.8 * torch.rand(b, 1, 1, 1, generator=g)
    chan = 0.85 + 0.3 * torch.rand(b, 3, 1, 1, generator=g)
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    contrast = 0.7 + 0.6 * torch.rand(b, 1, 1, 1, generator=g)
    x = (x - mean) * contrast + mean
    x = x * gain * chan + 0.03 * torch.randn(x.shape, generator=g)
    return x.clamp(0, 1)


def _batch_targets(kps: np.ndarray, vis: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    bel, aff = zip(*(make_targets(k, v) for k, v in zip(kps, vis, strict=True)), strict=True)
    return torch.from_numpy(np.stack(bel)), torch.from_numpy(np.stack(aff))


def _loss(out_b, out_a, tb, ta) -> tuple[torch.Tensor, torch.Tensor]:
    pb = torch.sigmoid(out_b)
    lb = ((pb - tb) ** 2 * (1 + 20 * tb)).mean()
    mask = (ta != 0).any(dim=1, keepdim=True).float().repeat_interleave(1, 1)
    mask = mask.expand_as(ta)
    la = ((out_a - ta) ** 2 * mask).sum() / mask.sum().clamp(min=1)
    return lb, la


def keypoint_errors(net: DopeNet, images: np.ndarray, kps: np.ndarray, vis: np.ndarray) -> dict:
    """Median / 90th percentile pixel error (full frame) of found keypoints, the share of
    the visible in-image keypoints found, and false detections on frames with none."""
    net.eval()
    errs, found, total, false_det, neg = [], 0, 0, 0, 0
    with torch.no_grad():
        for s in range(0, len(images), 64):
            b, a = net(to_tensor(images[s : s + 64]))
            b = torch.sigmoid(b).numpy()
            a = a.numpy()
            for j in range(len(b)):
                det = extract_keypoints(b[j], a[j])
                k, v = kps[s + j], vis[s + j]
                inside = (v & (k[:, 0] >= STRIDE) & (k[:, 0] < 1280 - STRIDE)
                          & (k[:, 1] >= STRIDE) & (k[:, 1] < 720 - STRIDE))
                if not v.any():
                    neg += 1
                    false_det += int(det.found.any())
                    continue
                total += int(inside.sum())
                ok = det.found & inside
                found += int(ok.sum())
                errs += list(np.linalg.norm(det.uv[ok] - k[ok], axis=1))
    errs = np.array(errs) if errs else np.array([np.nan])
    return {"median_px": float(np.median(errs)), "p90_px": float(np.percentile(errs, 90)),
            "found_share": found / max(total, 1), "false_detections": false_det, "negative_frames": neg}


def train(data: Path | str, out: Path | str = DEFAULT_CHECKPOINT, minutes: float = 25.0,
          width: int = 32, batch: int = 32, lr: float = 2e-3, seed: int = 0, threads: int = 1,
          val_share: float = 0.05, progress: bool = True, command: str | None = None) -> dict:
    """Train from scratch on the dataset ``data`` (.npz from :func:`perception.dataset.generate`)
    for ``minutes`` of wall time; write ``out`` and ``out`` with suffix .json. Returns the record."""
    if minutes <= 0 or batch <= 0:
        raise InvalidInputError(f"minutes and batch must be positive, got {minutes}, {batch}")
    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    g = torch.Generator().manual_seed(seed)
    z = np.load(data)
    images, kps, vis = z["images"], z["keypoints"], z["visible"]
    n = len(images)
    rng = np.random.default_rng(seed)
    perm = rng.permutation(n)
    n_val = max(int(n * val_share), 1)
    val, tr = perm[:n_val], perm[n_val:]
    net = DopeNet(width)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    budget = minutes * 60.0
    t0 = time.perf_counter()
    log, step, epoch = [], 0, 0
    while time.perf_counter() - t0 < budget:
        net.train()
        order = rng.permutation(tr)
        sums = np.zeros(2)
        nb = 0
        for s in range(0, len(order) - batch + 1, batch):
            frac = min((time.perf_counter() - t0) / budget, 1.0)
            if frac >= 1.0:
                break
            for pg in opt.param_groups:
                pg["lr"] = lr * 0.5 * (1 + np.cos(np.pi * frac))
            idx = np.sort(order[s : s + batch])
            x = _augment(to_tensor(images[idx]), g)
            tb, ta = _batch_targets(kps[idx], vis[idx])
            ob, oa = net(x)
            lb, la = _loss(ob, oa, tb, ta)
            loss = lb * 100 + la
            opt.zero_grad()
            loss.backward()
            opt.step()
            sums += [lb.item() * 100, la.item()]
            nb += 1
            step += 1
        epoch += 1
        entry = {"epoch": epoch, "steps": step, "elapsed_s": round(time.perf_counter() - t0, 1),
                 "belief_loss": round(sums[0] / max(nb, 1), 5), "affinity_loss": round(sums[1] / max(nb, 1), 5)}
        log.append(entry)
        if progress:
            print(f"train pose: {entry}", file=sys.stderr, flush=True)
    train_s = time.perf_counter() - t0
    net.eval()
    val_err = keypoint_errors(net, images[val], kps[val], vis[val])
    if progress:
        print(f"train pose: validation {val_err}", file=sys.stderr, flush=True)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"width": width, "state_dict": net.state_dict()}, out)
    record = {
        "checkpoint": out.name,
        "command": command,
        "data": {"path": str(data), "frames": int(n), "validation_frames": int(n_val),
                 "seeds": [int(z["seeds"].min()), int(z["seeds"].max())],
                 "negative_frames": int((~vis.any(1)).sum())},
        "settings": {"width": width, "batch": batch, "lr": lr, "seed": seed, "threads": threads,
                     "minutes": minutes, "input": [256, 144], "maps": [64, 36],
                     "parameters": int(sum(p.numel() for p in net.parameters()))},
        "epochs": epoch, "steps": step, "training_time_s": round(train_s, 1),
        "machine": f"{platform.machine()} {platform.processor() or ''} torch {torch.__version__} "
                   f"CPU x{threads} thread(s)",
        "log": log, "validation": val_err,
    }
    out.with_suffix(".json").write_text(json.dumps(record, indent=1) + "\n")
    return record
