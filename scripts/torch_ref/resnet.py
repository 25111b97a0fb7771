"""mmdet `ResNet` (style "pytorch") assembled from torchvision's blocks, torchvision key names.

Needs PyTorch and torchvision (`pip install torch torchvision`); not used by CI.
"""

import torch.nn as nn
from torchvision.models.resnet import BasicBlock, Bottleneck

ARCH = {
    18: (BasicBlock, (2, 2, 2, 2)),
    34: (BasicBlock, (3, 4, 6, 3)),
    50: (Bottleneck, (3, 4, 6, 3)),
    101: (Bottleneck, (3, 4, 23, 3)),
    152: (Bottleneck, (3, 8, 36, 3)),
}


class MMDetResNet(nn.Module):
    """mmdet ResNet: stem 7x7/2 conv + BN + ReLU (+ 3x3/2 max-pool), then `num_stages` stages.

    Stage i has `base_channels * 2**i` planes; block 0 carries the stage stride (on conv2 of a
    Bottleneck, "pytorch" style) and a 1x1 conv + BN projection when the shape changes; every
    block of a stage uses the stage dilation. Keys: `conv1`, `bn1`, `layer{i}.{b}.conv{1,2,3}`,
    `.bn{1,2,3}`, `.downsample.{0,1}` -- torchvision's, which are also mmdet's.
    """

    def __init__(self, depth, base_channels=64, in_channels=3, stem_channels=None,
                 strides=(1, 2, 2, 2), dilations=(1, 1, 1, 1), num_stages=4, maxpool=True,
                 out_indices=(0, 1, 2, 3)):
        super().__init__()
        block, stage_blocks = ARCH[depth]
        stem = stem_channels or base_channels
        self.conv1 = nn.Conv2d(in_channels, stem, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(stem)
        self.relu = nn.ReLU(inplace=True)
        # No parameters either way, so the keys do not depend on it (BEVHeight deletes it).
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1) if maxpool else nn.Identity()
        self.num_stages = num_stages
        self.out_indices = tuple(out_indices)
        inplanes = stem
        for i in range(num_stages):
            planes = base_channels * 2 ** i
            out = planes * block.expansion
            layers = []
            for b in range(stage_blocks[i]):
                stride = strides[i] if b == 0 else 1
                downsample = None
                if b == 0 and (stride != 1 or inplanes != out):
                    downsample = nn.Sequential(
                        nn.Conv2d(inplanes, out, 1, stride=stride, bias=False),
                        nn.BatchNorm2d(out),
                    )
                layers.append(block(inplanes, planes, stride, downsample, dilation=dilations[i]))
                inplanes = out
            self.add_module(f"layer{i + 1}", nn.Sequential(*layers))

    def stem(self, x):
        return self.maxpool(self.relu(self.bn1(self.conv1(x))))

    def stages(self, x):
        """Every intermediate: `stem` (the input of layer1) and `layer1..num_stages`."""
        x = self.stem(x)
        outs = {"stem": x}
        for i in range(self.num_stages):
            x = getattr(self, f"layer{i + 1}")(x)
            outs[f"layer{i + 1}"] = x
        return outs

    def forward(self, x):
        """The outputs of `out_indices`, in order."""
        outs = self.stages(x)
        return [outs[f"layer{i + 1}"] for i in self.out_indices]
