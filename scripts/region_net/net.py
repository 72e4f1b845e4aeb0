"""The region net (PyTorch, for training only): a small encoder-decoder at a quarter of the image resolution.

Input (6, 240, 320) as learned_regions.net_input builds it; output (3, 240, 320): the centre heat logit and
the offset (dx, dy) / OFFSET_SCALE to the pixel's cluster centre. The encoder works at 1/8, 1/16 and 1/32 of
the image (dilated convolutions at 1/32 see a whole cluster, ~150 mm), the decoder adds the coarse features
back step by step, and a 3x3 convolution at the input resolution keeps the borders sharp. 126 k weights;
cv2.dnn runs it in 25-40 ms on one core (docs/perception.md, "Twenty-sixth round").
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812  (the PyTorch convention)
from torch import nn


def conv_bn_relu(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride=stride, padding=dilation, dilation=dilation, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class RegionNet(nn.Module):
    def __init__(self, width: int = 16, inputs: int = 6, outputs: int = 3) -> None:
        super().__init__()
        c = width
        self.full = conv_bn_relu(inputs, 8)
        self.stem = nn.Sequential(conv_bn_relu(inputs, c, 2), conv_bn_relu(c, c))
        self.e2 = nn.Sequential(nn.MaxPool2d(2), conv_bn_relu(c, 2 * c), conv_bn_relu(2 * c, 2 * c))
        self.e3 = nn.Sequential(nn.MaxPool2d(2), conv_bn_relu(2 * c, 4 * c), conv_bn_relu(4 * c, 4 * c, dilation=2),
                                conv_bn_relu(4 * c, 4 * c, dilation=4))
        self.r3 = nn.Conv2d(4 * c, 2 * c, 1)
        self.d2 = conv_bn_relu(2 * c, 2 * c)
        self.r2 = nn.Conv2d(2 * c, c, 1)
        self.d1 = conv_bn_relu(c, c)
        self.head = nn.Sequential(conv_bn_relu(c + 8, 8), nn.Conv2d(8, outputs, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.full(x)
        s = self.stem(x)
        e2 = self.e2(s)
        e3 = self.e3(e2)
        d2 = self.d2(e2 + F.interpolate(self.r3(e3), scale_factor=2, mode="nearest"))
        d1 = self.d1(s + F.interpolate(self.r2(d2), scale_factor=2, mode="nearest"))
        return self.head(torch.cat([F.interpolate(d1, scale_factor=2, mode="nearest"), f], 1))
