"""Stand-in SAM 2 models with the real exports' signatures and a known, checkable behaviour.

The encoder (input `image` [1,3,1024,1024]) returns block means of its input:
`high_res_feats_0` = 4x4 means [1,3,256,256], `high_res_feats_1` = 8x8 means [1,3,128,128],
`image_embed` = 16x16 means [1,3,64,64]; a test reads the normalisation, resize and padding
back from them. The decoder (samexporter's inputs) draws three discs of radius 60, 120 and
240 model pixels about the mean of the positive points (label 1) as low-resolution logits
[1,3,256,256] (`r^2 - d^2`, so > 0 inside), with `iou_predictions` [1,3] = 0.5, 0.9, 0.7:
the best mask is the second. The `_orig` decoder also takes `orig_im_size` (int64 [2]) and
returns the masks resized (bilinear, stretched) to that size, as exports with it do.

Run: python3 make_sam2_test_models.py OUTDIR   (needs the `onnx` package; opset 13)
"""

import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OPSET = [helper.make_opsetid("", 13)]
RADII = [60.0, 120.0, 240.0]
IOU = [0.5, 0.9, 0.7]


def const(name, value, dtype=np.float32):
    return numpy_helper.from_array(np.array(value, dtype=dtype), name)


def encoder():
    image = helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, 1024, 1024])
    outs, nodes = [], []
    for name, k in [("high_res_feats_0", 4), ("high_res_feats_1", 8), ("image_embed", 16)]:
        nodes.append(
            helper.make_node("AveragePool", ["image"], [name], kernel_shape=[k, k], strides=[k, k])
        )
        n = 1024 // k
        outs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, [1, 3, n, n]))
    graph = helper.make_graph(nodes, "sam2_encoder_standin", [image], outs)
    return helper.make_model(graph, opset_imports=OPSET, producer_name="hydra-tests")


def decoder(with_orig):
    f = TensorProto.FLOAT
    inputs = [
        helper.make_tensor_value_info("image_embed", f, [1, 3, 64, 64]),
        helper.make_tensor_value_info("high_res_feats_0", f, [1, 3, 256, 256]),
        helper.make_tensor_value_info("high_res_feats_1", f, [1, 3, 128, 128]),
        helper.make_tensor_value_info("point_coords", f, [1, "num_points", 2]),
        helper.make_tensor_value_info("point_labels", f, [1, "num_points"]),
        helper.make_tensor_value_info("mask_input", f, [1, 1, 256, 256]),
        helper.make_tensor_value_info("has_mask_input", f, [1]),
    ]
    if with_orig:
        inputs.append(helper.make_tensor_value_info("orig_im_size", TensorProto.INT64, [2]))
    inits = [
        const("one", 1.0),
        const("zero_i", 0, np.int64),
        const("n_i", 256, np.int64),
        const("step_i", 1, np.int64),
        const("four", 4.0),
        const("half", 2.0),
        const("axis1", [1], np.int64),
        const("r2", np.array(RADII, np.float32).reshape(1, 3, 1, 1) ** 2),
        const("iou", np.array(IOU, np.float32).reshape(1, 3)),
        const("shape_row", [1, 1, 1, 256], np.int64),
        const("shape_col", [1, 1, 256, 1], np.int64),
        const("prefix", [1, 3], np.int64),
    ]
    n = helper.make_node
    nodes = [
        # Centre of the positive points (model pixels).
        n("Equal", ["point_labels", "one"], ["is_pos_b"]),
        n("Cast", ["is_pos_b"], ["is_pos"], to=f),  # [1,N]
        n("Unsqueeze", ["is_pos", "minus1"], ["is_pos3"]),  # [1,N,1]
        n("Mul", ["point_coords", "is_pos3"], ["pos_coords"]),
        n("ReduceSum", ["pos_coords", "axis1"], ["sum_xy"], keepdims=0),  # [1,2]
        n("ReduceSum", ["is_pos", "axis1"], ["count"], keepdims=1),  # [1,1]
        n("Div", ["sum_xy", "count"], ["centre"]),  # [1,2]
        n("Split", ["centre"], ["cx", "cy"], axis=1),  # [1,1] each
        # Low-res pixel centres in model pixels: 4 i + 2.
        n("Range", ["zero_i", "n_i", "step_i"], ["idx_i"]),
        n("Cast", ["idx_i"], ["idx"], to=f),
        n("Mul", ["idx", "four"], ["idx4"]),
        n("Add", ["idx4", "half"], ["grid"]),  # [256]
        n("Reshape", ["grid", "shape_row"], ["gx"]),
        n("Reshape", ["grid", "shape_col"], ["gy"]),
        n("Unsqueeze", ["cx", "axes23"], ["cx4"]),  # [1,1,1,1]
        n("Unsqueeze", ["cy", "axes23"], ["cy4"]),
        n("Sub", ["gx", "cx4"], ["dx"]),
        n("Sub", ["gy", "cy4"], ["dy"]),
        n("Mul", ["dx", "dx"], ["dx2"]),
        n("Mul", ["dy", "dy"], ["dy2"]),
        n("Add", ["dx2", "dy2"], ["d2"]),  # [1,1,256,256]
        n("Sub", ["r2", "d2"], ["low_res"]),  # [1,3,256,256]
        n("Identity", ["iou"], ["iou_predictions"]),
    ]
    inits += [const("minus1", [-1], np.int64), const("axes23", [2, 3], np.int64)]
    if with_orig:
        nodes += [
            n("Concat", ["prefix", "orig_im_size"], ["sizes"], axis=0),
            n("Resize", ["low_res", "", "", "sizes"], ["masks"], mode="linear",
              coordinate_transformation_mode="half_pixel"),
        ]
        mask_shape = [1, 3, "height", "width"]
    else:
        nodes.append(n("Identity", ["low_res"], ["masks"]))
        mask_shape = [1, 3, 256, 256]
    outputs = [
        helper.make_tensor_value_info("masks", f, mask_shape),
        helper.make_tensor_value_info("iou_predictions", f, [1, 3]),
    ]
    graph = helper.make_graph(nodes, "sam2_decoder_standin", inputs, outputs, inits)
    return helper.make_model(graph, opset_imports=OPSET, producer_name="hydra-tests")


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "."
    for name, model in [
        ("sam2_standin.encoder.onnx", encoder()),
        ("sam2_standin.decoder.onnx", decoder(False)),
        ("sam2_standin_orig.decoder.onnx", decoder(True)),
    ]:
        model.ir_version = 7
        onnx.checker.check_model(model)
        onnx.save(model, f"{out}/{name}")


if __name__ == "__main__":
    main()
