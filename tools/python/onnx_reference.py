"""Runs the shipped detector and orientation networks with onnxruntime on fixed inputs and writes
the outputs as a fixture (tools/tests/fixtures/onnx_reference.json) that tools/tests/onnx_runtime_parity.rs
compares tract against: the same ONNX file gives the same numbers in both runtimes.

Inputs need no random generator shared with Rust: input k, element i is
((i * 2654435761 + k * 40503) mod 2**32) / 2**32 scaled to the network's input range, computed
exactly in integers. Run from the repository root:

    python3 tools/python/onnx_reference.py
"""

import json
import pathlib

import numpy as np
import onnxruntime as ort

ROOT = pathlib.Path(__file__).resolve().parents[2]
MODELS = {
    # name: (file, input shape, input low, input high)
    "detector": ("models/detector-synthetic.onnx", (1, 1, 120, 160), 0.0, 1.0),
    "orientation": ("models/orientation-synthetic.onnx", (1, 1, 64, 32), -1.0, 1.0),
}
CASES = 3


def fixed_input(shape, k, low, high):
    n = int(np.prod(shape))
    i = np.arange(n, dtype=np.uint64)
    h = (i * np.uint64(2654435761) + np.uint64(k * 40503)) % np.uint64(2**32)
    u = h.astype(np.float64) / 2.0**32
    return (low + (high - low) * u).astype(np.float32).reshape(shape)


def main():
    out = {"onnxruntime": ort.__version__, "cases": CASES, "models": {}}
    for name, (path, shape, low, high) in MODELS.items():
        sess = ort.InferenceSession(str(ROOT / path), providers=["CPUExecutionProvider"])
        inp = sess.get_inputs()[0].name
        outputs = []
        for k in range(CASES):
            y = sess.run(None, {inp: fixed_input(shape, k, low, high)})[0]
            outputs.append([float(v) for v in y.reshape(-1)])
        out["models"][name] = {"file": path, "shape": list(shape), "low": low, "high": high, "outputs": outputs}
    target = ROOT / "tools/tests/fixtures/onnx_reference.json"
    target.write_text(json.dumps(out) + "\n")
    print(f"wrote {target.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
