"""A DOPE-style keypoint network: belief maps of the 8 projected cuboid corners and the
centroid, affinity fields pointing from each corner to the centroid, and peak extraction.

Choices for a 2-core CPU (no GPU, trained from scratch here): the colour frame is averaged
down 5 x 5 to a 256 x 144 input (1280 x 720 / 5: one exact box filter, no resampling
artefacts), and a small encoder-decoder (strides 2-16, 0.53 M parameters, ~0.2 GMAC
per frame) predicts the maps at stride 4 (64 x 36 cells). DOPE's VGG-19 with six refinement
stages would cost ~100x more. The compartment fills a large part of the view, so the
receptive field, not the resolution, is what matters; sub-cell peak positions come from a
parabola through the log-beliefs around each maximum.

Coordinates: keypoints are continuous pixel coordinates of the full frame (see
:mod:`perception.pnp`); map cell ``(i, j)`` (row, column) covers full-frame pixels
``[STRIDE * j, STRIDE * (j + 1))`` horizontally, ``STRIDE = 5 * 4 = 20``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from manway.perception.pnp import CENTROID, N_KEYPOINTS
from manway.twin.errors import InvalidInputError

DOWNSAMPLE = 5  # full frame -> network input (box filter)
OUT_STRIDE = 4  # network input -> maps
STRIDE = DOWNSAMPLE * OUT_STRIDE  # full frame pixels per map cell
INPUT_SIZE = (256, 144)  # (width, height) for a 1280 x 720 frame
MAP_SIZE = (INPUT_SIZE[0] // OUT_STRIDE, INPUT_SIZE[1] // OUT_STRIDE)
N_AFFINITY = 2 * (N_KEYPOINTS - 1)
SIGMA_CELLS = 1.0  # belief Gaussian
AFFINITY_RADIUS_CELLS = 2.0


def _block(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, dilation, dilation, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class DopeNet(nn.Module):
    """Input ``(B, 3, 144, 256)`` float in [0, 1]; output belief maps ``(B, 9, 36, 64)``
    (logits; sigmoid gives the belief) and affinity fields ``(B, 16, 36, 64)``.

    Encoder: strides 4, 8, 16 (the last with a dilated convolution: receptive field
    ~300 input pixels, more than the image height); decoder: 1 x 1 reductions, bilinear
    upsampling and skip connections back to stride 4, where the two 1 x 1 heads sit."""

    def __init__(self, width: int = 32):
        super().__init__()
        w = width
        self.enc1 = nn.Sequential(_block(3, w // 2, 2), _block(w // 2, w, 2))  # /4
        self.enc2 = nn.Sequential(_block(w, 2 * w, 2), _block(2 * w, 2 * w))  # /8
        self.enc3 = nn.Sequential(_block(2 * w, 4 * w, 2), _block(4 * w, 4 * w),
                                  _block(4 * w, 4 * w, dilation=2))  # /16
        self.red3 = nn.Sequential(nn.Conv2d(4 * w, 2 * w, 1, bias=False), nn.BatchNorm2d(2 * w), nn.ReLU(inplace=True))
        self.dec2 = _block(4 * w, 2 * w)
        self.red2 = nn.Sequential(nn.Conv2d(2 * w, w, 1, bias=False), nn.BatchNorm2d(w), nn.ReLU(inplace=True))
        self.dec1 = _block(2 * w, w)
        self.belief = nn.Conv2d(w, N_KEYPOINTS, 1)
        self.affinity = nn.Conv2d(w, N_AFFINITY, 1)
        self.register_buffer("mean", torch.tensor([0.45, 0.45, 0.45]).view(1, 3, 1, 1))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = (x - self.mean) * 4.0
        e1 = self.enc1(x)
        e2 = self.enc2(e1)
        e3 = self.red3(self.enc3(e2))
        up = F.interpolate(e3, size=e2.shape[-2:], mode="bilinear", align_corners=False)
        d2 = self.red2(self.dec2(torch.cat([up, e2], 1)))
        up = F.interpolate(d2, size=e1.shape[-2:], mode="bilinear", align_corners=False)
        d1 = self.dec1(torch.cat([up, e1], 1))
        return self.belief(d1), self.affinity(d1)


def downsample(color: np.ndarray) -> np.ndarray:
    """A 1280 x 720 colour frame ``(720, 1280, 3)`` uint8 averaged 5 x 5 to ``(144, 256, 3)``."""
    want = (INPUT_SIZE[1] * DOWNSAMPLE, INPUT_SIZE[0] * DOWNSAMPLE, 3)
    if color.shape != want or color.dtype != np.uint8:
        raise InvalidInputError(f"color must be uint8 of shape {want}, got {color.dtype} {color.shape}")
    x = torch.from_numpy(np.ascontiguousarray(color)).permute(2, 0, 1)[None].float()
    total = F.avg_pool2d(x, DOWNSAMPLE, divisor_override=1)[0].permute(1, 2, 0)  # exact sums
    n = DOWNSAMPLE * DOWNSAMPLE  # odd: (total + 12) // 25 is the rounded mean, exactly
    return ((total + n // 2) // n).to(torch.uint8).numpy()


def to_tensor(small: np.ndarray) -> torch.Tensor:
    """``(B, H, W, 3)`` or ``(H, W, 3)`` uint8 to a float tensor ``(B, 3, H, W)`` in [0, 1]."""
    t = torch.from_numpy(np.ascontiguousarray(small))
    if t.ndim == 3:
        t = t[None]
    return t.permute(0, 3, 1, 2).float() / 255.0


def make_targets(keypoints_px: np.ndarray, visible: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Belief ``(9, 36, 64)`` and affinity ``(16, 36, 64)`` targets for one frame.

    ``keypoints_px`` ``(9, 2)`` full-frame pixels, ``visible`` ``(9,)`` bool (in front of the
    camera); no object: all False. A keypoint's belief is a Gaussian (sigma 1 cell) at its
    cell position, also when it lies just outside the image (the tail then shows at the
    border); the affinity of corner k, within 2 cells of it, is the unit vector from the
    cell towards the centroid (DOPE's vector fields)."""
    mw, mh = MAP_SIZE
    jj, ii = np.meshgrid(np.arange(mw) + 0.5, np.arange(mh) + 0.5)
    belief = np.zeros((N_KEYPOINTS, mh, mw), np.float32)
    aff = np.zeros((N_AFFINITY, mh, mw), np.float32)
    cells = keypoints_px / STRIDE
    for k in range(N_KEYPOINTS):
        if not visible[k]:
            continue
        d2 = (jj - cells[k, 0]) ** 2 + (ii - cells[k, 1]) ** 2
        belief[k] = np.exp(-d2 / (2 * SIGMA_CELLS**2))
        if k != CENTROID and visible[CENTROID]:
            v = np.stack([cells[CENTROID, 0] - jj, cells[CENTROID, 1] - ii])
            v /= np.maximum(np.linalg.norm(v, axis=0), 1e-6)
            near = d2 <= AFFINITY_RADIUS_CELLS**2
            aff[2 * k : 2 * k + 2] = np.where(near, v, 0.0)
    return belief, aff


@dataclass(frozen=True)
class Detection:
    """Keypoints found in one frame: ``uv`` ``(9, 2)`` full-frame pixels (NaN where not
    found) and each one's peak belief ``(9,)`` (0 where not found)."""

    uv: np.ndarray
    score: np.ndarray

    @property
    def found(self) -> np.ndarray:
        return np.isfinite(self.uv[:, 0])


def _peaks(b: np.ndarray, threshold: float, max_peaks: int = 4) -> list[tuple[float, float, float]]:
    """Local maxima of one belief map ``(H, W)`` above ``threshold``: (u_cell, v_cell, score)
    in continuous cell coordinates, refined to sub-cell precision by a parabola through the
    log-beliefs of the maximum and its two neighbours along each axis (exact for a Gaussian)."""
    h, w = b.shape
    pad = np.pad(b, 1, constant_values=-1)
    nb = np.stack([pad[1 + di : 1 + di + h, 1 + dj : 1 + dj + w]
                   for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj])
    is_max = (b >= nb.max(0)) & (b > threshold)
    ii, jj = np.nonzero(is_max)
    order = np.argsort(-b[ii, jj])[:max_peaks]
    lb = np.log(np.clip(b, 1e-6, None))

    def offset(lm, l0, lp):
        den = lm - 2 * l0 + lp
        return float(np.clip(0.5 * (lm - lp) / den, -0.5, 0.5)) if den < -1e-9 else 0.0

    out = []
    for i, j in zip(ii[order], jj[order], strict=True):
        du = offset(lb[i, j - 1], lb[i, j], lb[i, j + 1]) if 0 < j < w - 1 else 0.0
        dv = offset(lb[i - 1, j], lb[i, j], lb[i + 1, j]) if 0 < i < h - 1 else 0.0
        out.append((j + 0.5 + du, i + 0.5 + dv, float(b[i, j])))
    return out


def extract_keypoints(belief: np.ndarray, affinity: np.ndarray, threshold: float = 0.3,
                      min_cos: float = 0.5) -> Detection:
    """Keypoints of the (single) compartment from belief maps ``(9, H, W)`` (probabilities)
    and affinity fields ``(16, H, W)``. The strongest centroid peak is the object; each
    corner takes its strongest peak whose affinity vector points towards that centroid
    (cosine >= ``min_cos``), as DOPE associates corners with objects. Peaks in the outermost
    ring of cells are dropped (keypoints just outside the image leave their Gaussian's tail
    there). No centroid peak: nothing is found."""
    if belief.shape[0] != N_KEYPOINTS or affinity.shape[0] != N_AFFINITY:
        raise InvalidInputError(f"belief must be (9, H, W) and affinity (16, H, W), got "
                                f"{belief.shape}, {affinity.shape}")
    uv = np.full((N_KEYPOINTS, 2), np.nan)
    score = np.zeros(N_KEYPOINTS)
    h, w = belief.shape[1:]

    def inner(p):  # a peak in the outermost cells is the tail of a keypoint outside the image
        return 1.0 <= p[0] < w - 1.0 and 1.0 <= p[1] < h - 1.0

    cents = [p for p in _peaks(belief[CENTROID], threshold, 2) if inner(p)]
    if not cents:
        return Detection(uv, score)
    cu, cv, cs = cents[0]
    uv[CENTROID], score[CENTROID] = (cu * STRIDE, cv * STRIDE), cs
    for k in range(N_KEYPOINTS - 1):
        for pu, pv, ps in [p for p in _peaks(belief[k], threshold) if inner(p)]:
            i, j = min(int(pv), h - 1), min(int(pu), w - 1)
            a = affinity[2 * k : 2 * k + 2, max(i - 1, 0) : i + 2, max(j - 1, 0) : j + 2].reshape(2, -1).mean(1)
            to_c = np.array([cu - pu, cv - pv])
            n_a, n_c = np.linalg.norm(a), np.linalg.norm(to_c)
            if n_c < 0.5 or n_a < 1e-3 or a @ to_c / (n_a * n_c) >= min_cos:
                uv[k], score[k] = (pu * STRIDE, pv * STRIDE), ps
                break
    return Detection(uv, score)


def load_checkpoint(path) -> DopeNet:
    """A :class:`DopeNet` with the weights of a checkpoint written by ``manway train pose``."""
    blob = torch.load(path, map_location="cpu", weights_only=True)
    net = DopeNet(int(blob["width"]))
    net.load_state_dict(blob["state_dict"])
    net.eval()
    return net
