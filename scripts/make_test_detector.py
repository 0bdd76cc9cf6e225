#!/usr/bin/env python3
"""Write the tiny ONNX models the tests run through ONNX Runtime.

models/test_detector.onnx has the Faster R-CNN signature of torchvision's
exported detectors: input `image` float32 [3, 360, 576] (RGB, 0..1); outputs
`boxes` float32 [N, 4] (x0, y0, x1, y1 in input pixels), `labels` int64 [N],
`scores` float32 [N]. It always answers two boxes, [10, 20, 110, 220] with
label 1 and [300, 40, 340, 100] with label 2; their scores are the image's
mean m and 1 - m, so a test can tell that the pixels reached the model.

models/test_wrong_io.onnx takes a rank-4 input and answers `logits`: a model
the detector must refuse with a clear error.

Needs the Python `onnx` package (pip install onnx); the models are committed,
so CI does not run this.
"""
import os

import onnx
from onnx import TensorProto, helper

here = os.path.join(os.path.dirname(__file__), "..", "models")
os.makedirs(here, exist_ok=True)

boxes = helper.make_tensor("boxes_c", TensorProto.FLOAT, [2, 4], [10, 20, 110, 220, 300, 40, 340, 100])
labels = helper.make_tensor("labels_c", TensorProto.INT64, [2], [1, 2])
one = helper.make_tensor("one", TensorProto.FLOAT, [1], [1.0])
nodes = [
    helper.make_node("Constant", [], ["boxes"], value=boxes),
    helper.make_node("Constant", [], ["labels"], value=labels),
    helper.make_node("Constant", [], ["one_c"], value=one),
    helper.make_node("ReduceMean", ["image"], ["mean3"], keepdims=0),
    helper.make_node("Reshape", ["mean3", "shape1"], ["mean"]),
    helper.make_node("Sub", ["one_c", "mean"], ["rest"]),
    helper.make_node("Concat", ["mean", "rest"], ["scores"], axis=0),
]
shape1 = helper.make_tensor("shape1", TensorProto.INT64, [1], [1])
graph = helper.make_graph(
    nodes,
    "test_detector",
    [helper.make_tensor_value_info("image", TensorProto.FLOAT, [3, 360, 576])],
    [
        helper.make_tensor_value_info("boxes", TensorProto.FLOAT, [2, 4]),
        helper.make_tensor_value_info("labels", TensorProto.INT64, [2]),
        helper.make_tensor_value_info("scores", TensorProto.FLOAT, [2]),
    ],
    initializer=[shape1],
)
model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="asparagus-vision")
model.ir_version = 8
onnx.checker.check_model(model)
onnx.save(model, os.path.join(here, "test_detector.onnx"))

wrong = helper.make_graph(
    [helper.make_node("ReduceMean", ["input"], ["logits"], keepdims=0)],
    "test_wrong_io",
    [helper.make_tensor_value_info("input", TensorProto.FLOAT, [1, 3, 8, 8])],
    [helper.make_tensor_value_info("logits", TensorProto.FLOAT, [])],
)
wm = helper.make_model(wrong, opset_imports=[helper.make_opsetid("", 17)], producer_name="asparagus-vision")
wm.ir_version = 8
onnx.checker.check_model(wm)
onnx.save(wm, os.path.join(here, "test_wrong_io.onnx"))
print("wrote models/test_detector.onnx and models/test_wrong_io.onnx")
