#!/usr/bin/env python3
"""Load a cpgrl policy file with safetensors + numpy, check its SHA-256, and compute the
action for one observation exactly as deploy::policy::Mlp does.

usage: python3 docs/load_policy.py POLICY.safetensors [OBS_JSON]
OBS_JSON is a JSON list of obs_dim floats (default: zeros). Prints the action as JSON.
"""
import hashlib, json, struct, sys
import numpy as np
from safetensors import safe_open
from safetensors.numpy import load_file

path = sys.argv[1]
with safe_open(path, framework="np") as f:
    meta = json.loads(f.metadata()["cpgrl"])
t = load_file(path)
assert meta["format"] == "cpgrl-policy" and meta["format_version"] == 1
n_layers = len([k for k in t if k.startswith("actor.") and k.endswith(".weight")])
order = [f"actor.{i}.{p}" for i in range(n_layers) for p in ("weight", "bias")] + ["obs_norm.mean", "obs_norm.std"]
h = hashlib.sha256()
for name in order:
    a = t[name].astype("<f4"); n = name.encode()
    h.update(struct.pack("<Q", len(n))); h.update(n)
    h.update(struct.pack("<Q", a.ndim))
    for d in a.shape:
        h.update(struct.pack("<Q", d))
    h.update(a.tobytes(order="C"))
assert h.hexdigest() == meta["sha256_of_tensors"], "sha256 mismatch"

obs_dim = t["obs_norm.mean"].shape[0]
obs = np.array(json.loads(sys.argv[2]) if len(sys.argv) > 2 else [0.0] * obs_dim, dtype=np.float32)
c = meta["obs_clip"]
x = np.clip((obs - t["obs_norm.mean"]) / t["obs_norm.std"], -c, c)
for i in range(n_layers):
    x = t[f"actor.{i}.weight"] @ x + t[f"actor.{i}.bias"]
    if i < n_layers - 1:
        x = np.where(x > 0, x, np.expm1(np.minimum(x, 0)))  # ELU, alpha 1
print(json.dumps({"policy_version": meta["policy_version"], "action_space": meta["action_space"],
                  "obs_dim": int(obs_dim), "action": [float(v) for v in x]}))
