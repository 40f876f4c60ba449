"""Writes the files Hydra reads as the producers' own libraries write them: .npy arrays by
numpy (format versions 1-3, both byte orders, C and Fortran order) and camera files by
OpenCV's FileStorage (YAML, `%YAML:1.0`, `!!opencv-matrix`), as its calibration sample saves
them. Usage: file_writers.py DIR. Prints a JSON report of what each file holds."""

import json
import os
import sys

import cv2
import numpy as np


def main():
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    report = {"npy": [], "yaml": [], "opencv": cv2.__version__, "numpy": np.__version__}
    base = np.arange(24, dtype=np.float64).reshape(4, 6) / 8.0 - 1.0
    for dtype in ["<f4", ">f4", "<f8", ">f8", "<u2", ">u2"]:
        for order in ["C", "F"]:
            for version in [(1, 0), (2, 0), (3, 0)]:
                a = (base * 8.0 + 8.0 if dtype.endswith("u2") else base).astype(dtype)
                a = np.asfortranarray(a) if order == "F" else np.ascontiguousarray(a)
                name = f"a_{dtype[0] == '<' and 'le' or 'be'}_{dtype[1:]}_{order}_v{version[0]}.npy"
                with open(os.path.join(out, name), "wb") as f:
                    np.lib.format.write_array(f, a, version=version)
                report["npy"].append({"file": name, "shape": list(a.shape),
                                      "values": [float(v) for v in a.ravel(order="C")]})
    # A depth map as roboreg's folders hold one (float32 metres), written with np.save.
    depth = (np.linspace(0.5, 2.0, 48 * 64, dtype=np.float32)).reshape(48, 64)
    np.save(os.path.join(out, "depth.npy"), depth)
    report["npy"].append({"file": "depth.npy", "shape": [48, 64],
                          "values": [float(v) for v in depth.ravel()]})

    k = np.array([[615.3, 0.0, 323.9], [0.0, 615.7, 238.6], [0.0, 0.0, 1.0]])
    for name, d, fisheye in [("opencv_plumb_bob.yml", [0.1, -0.2, 0.001, 0.002, 0.0], 0),
                             ("opencv_rational.yml", [0.1, -0.2, 0.001, 0.002, 0.01, 0.02, 0.03, 0.04], 0),
                             ("opencv_fisheye.yml", [0.1, 0.01, -0.001, 0.0001], 1)]:
        fs = cv2.FileStorage(os.path.join(out, name), cv2.FILE_STORAGE_WRITE)
        # The keys and their order of OpenCV's camera calibration sample (saveCameraParams).
        fs.write("calibration_time", "Fri 18 Dec 2026 06:00:00 UTC")
        fs.write("nr_of_frames", 25)
        fs.write("image_width", 640)
        fs.write("image_height", 480)
        fs.write("board_width", 9)
        fs.write("board_height", 6)
        fs.write("square_size", 25.0)
        fs.write("flags", 0)
        fs.write("fisheye_model", fisheye)
        fs.write("camera_matrix", k)
        fs.write("distortion_coefficients", np.array(d).reshape(-1, 1))
        fs.write("avg_reprojection_error", 0.21)
        fs.release()
        report["yaml"].append({"file": name, "k": [float(v) for v in k.ravel()], "d": d,
                               "model": ["plumb_bob", "rational_polynomial", "equidistant"][
                                   0 if len(d) == 5 else (1 if len(d) == 8 else 2)]})
    print(json.dumps(report))


if __name__ == "__main__":
    main()
