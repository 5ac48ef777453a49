#!/usr/bin/env python3
"""Check a cpgrl ONNX export with onnxruntime against the policy file it came from.

usage: python3 docs/check_onnx.py POLICY.safetensors POLICY.onnx
Runs 1,000 observations around the normalizer (mean ± 4 std) through both: onnxruntime on
the ONNX file, and numpy on the safetensors file (exactly deploy::policy::Mlp, as in
docs/load_policy.py). Prints the largest differences as JSON; exits 1 when one is above
1e-5 of max(1, |action|) (float32 sums in another order) or the file names another policy.
"""
import json, sys
import numpy as np
import onnxruntime as ort
from safetensors import safe_open
from safetensors.numpy import load_file

policy, onnx_path = sys.argv[1], sys.argv[2]
with safe_open(policy, framework="np") as f:
    meta = json.loads(f.metadata()["cpgrl"])
t = load_file(policy)
n_layers = len([k for k in t if k.startswith("actor.") and k.endswith(".weight")])
mean, std = t["obs_norm.mean"], t["obs_norm.std"]
rng = np.random.default_rng(7)
obs = (mean + 4.0 * std * rng.uniform(-1, 1, size=(1000, mean.shape[0]))).astype(np.float32)

c = meta["obs_clip"]
x = np.clip((obs - mean) / std, -c, c)
for i in range(n_layers):
    x = x @ t[f"actor.{i}.weight"].T + t[f"actor.{i}.bias"]
    if i < n_layers - 1:
        x = np.where(x > 0, x, np.expm1(np.minimum(x, 0)))  # ELU, alpha 1

sess = ort.InferenceSession(onnx_path, providers=["CPUExecutionProvider"])
action = sess.run(["action"], {"obs": obs})[0]
props = sess.get_modelmeta().custom_metadata_map
same_policy = json.loads(props["cpgrl_policy"])["sha256_of_tensors"] == meta["sha256_of_tensors"]
diff = np.abs(action - x)
worst = float((diff / np.maximum(1.0, np.abs(x))).max())
print(json.dumps({"max_abs_diff_action": float(diff.max()), "max_rel_diff_action": worst,
                  "same_policy": same_policy, "outputs": [o.name for o in sess.get_outputs()]}))
sys.exit(0 if worst <= 1e-5 and same_policy else 1)
