#!/usr/bin/env python3
"""Export torchvision's fasterrcnn_mobilenet_v3_large_320_fpn for OnnxDetector.

Legacy (TorchScript) exporter, opset 17, a fixed 3x360x576 input named
`image`, outputs `boxes`, `labels`, `scores`. Needs torch and torchvision
(pip install torch torchvision). `--random-weights` skips the COCO weights
download (for checking the ONNX path where download.pytorch.org is out of
reach); a real harvester needs weights trained on asparagus.

    python3 scripts/export_frcnn.py detector.onnx [--random-weights]
    cargo run --release -- bench --stage detector --model detector.onnx --backend cpu
"""
import sys

import torch
import torchvision

out = sys.argv[1] if len(sys.argv) > 1 and not sys.argv[1].startswith("--") else "detector.onnx"
random = "--random-weights" in sys.argv
fn = torchvision.models.detection.fasterrcnn_mobilenet_v3_large_320_fpn
model = (fn(weights=None, weights_backbone=None) if random else fn(weights="DEFAULT")).eval()
torch.onnx.export(
    model,
    ([torch.rand(3, 360, 576)],),
    out,
    opset_version=17,
    input_names=["image"],
    output_names=["boxes", "labels", "scores"],
)
print(f"wrote {out}")
