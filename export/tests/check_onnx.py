"""Loads lpnav's exported policy.onnx with onnxruntime and compares its
actions with the ones tch computed; parses deploy.yaml with PyYAML.

usage: check_onnx.py DIR ROWS OBS_DIM ACTION_DIM
DIR holds policy.onnx, deploy.yaml, obs.f32 and tch_actions.f32 (raw
little-endian float32, row-major). Prints one JSON object.
"""
import json
import sys

import numpy as np
import onnxruntime as ort
import yaml

directory, rows, obs_dim, action_dim = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
obs = np.fromfile(f"{directory}/obs.f32", dtype="<f4").reshape(rows, obs_dim)
want = np.fromfile(f"{directory}/tch_actions.f32", dtype="<f4").reshape(rows, action_dim)

options = ort.SessionOptions()
options.intra_op_num_threads = 1
session = ort.InferenceSession(f"{directory}/policy.onnx", options, providers=["CPUExecutionProvider"])
inputs = session.get_inputs()
outputs = session.get_outputs()
batched = session.run(None, {inputs[0].name: obs})[0]
# One row at a time too: what a robot's 50 Hz loop does.
single = np.concatenate([session.run(None, {inputs[0].name: obs[i : i + 1]})[0] for i in range(rows)])
meta = session.get_modelmeta()

with open(f"{directory}/deploy.yaml") as f:
    deploy = yaml.safe_load(f)

print(json.dumps({
    "inputs": [[i.name, [d if isinstance(d, int) else str(d) for d in i.shape], i.type] for i in inputs],
    "outputs": [[o.name, [d if isinstance(d, int) else str(d) for d in o.shape], o.type] for o in outputs],
    "producer": meta.producer_name,
    "metadata": meta.custom_metadata_map,
    "max_abs_diff_batched": float(np.max(np.abs(batched - want))),
    "max_abs_diff_single": float(np.max(np.abs(single - want))),
    "max_abs_action": float(np.max(np.abs(want))),
    "deploy": deploy,
}))
