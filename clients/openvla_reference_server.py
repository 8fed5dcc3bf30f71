#!/usr/bin/python3
"""A reference remote policy in the shape of OpenVLA's deploy.py: FastAPI + uvicorn, POST /act
with json-numpy bodies, serving a Sieve checkpoint through the project's PyTorch twin of the
policy (tests/policy/reference/policy_ref.py, the model the C++ gradients are checked against).

It is what `sieve eval --policy-url URL --protocol openvla` is written against when the remote
is not Sieve, and the peer of the server benchmark (tests/server/bench_server.sh).

    /usr/bin/python3 clients/openvla_reference_server.py --checkpoint models/default.ckpt --port 8000
    sieve eval --policy-url http://127.0.0.1:8000 --protocol openvla --openvla-oft --suite mw8

Debian packages: python3-fastapi, python3-uvicorn, python3-torch (and libopenblas0-pthread, or
torch runs on the reference BLAS); `scripts/install_deps.sh --dev` installs them.

The request, as OpenVLA and OpenVLA-OFT clients send it (extra keys are ignored, as deploy.py does):
  {"image" | "full_image": uint8 (S, S, 3), "wrist_image"?: uint8 (S, S, 3), "instruction": str,
   "state"?: float (4,), "unnorm_key"?: str, "return_chunk"?: bool,
   "preference"?: [efficiency, safety], "keep_ratio"?: float}
arrays as json-numpy ({"__numpy__": base64, "dtype", "shape"}) or nested lists, or the whole
body double-encoded as {"encoded": "<json>"}. The answer is the first action (OpenVLA) or, with
"return_chunk", the chunk (OFT) as json-numpy float32. Preference words are not parsed here:
the weights come from "preference" (default balanced), and the five MO-VLA words are dropped
from the task text. Frames must be the checkpoint's size (no resizing); a missing wrist view
is black.
"""
import argparse
import base64
import json
import os
import sys

import torch
from fastapi import FastAPI, HTTPException, Request
from fastapi.responses import JSONResponse, Response
import uvicorn

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "scripts"))
sys.path.insert(0, os.path.join(HERE, "..", "tests", "policy", "reference"))
import bench_model_torch  # noqa: E402  (read_checkpoint)
import policy_ref  # noqa: E402  (forward)

WORDS = {"precisely", "carefully", "balanced", "swiftly", "rapidly"}


def split_words(text):
    """policy/tokenizer.cc's split: lower-case runs of letters, digits and apostrophes."""
    out, cur = [], ""
    for ch in text:
        if ch.isascii() and (ch.isalnum() or ch == "'"):
            cur += ch.lower()
        elif cur:
            out.append(cur)
            cur = ""
    if cur:
        out.append(cur)
    return out


def array_of(v, field, dtype):
    """A json-numpy array or nested lists as a torch tensor of dtype."""
    if isinstance(v, dict) and "__numpy__" in v:
        dt = {"|u1": torch.uint8, "u1": torch.uint8, "uint8": torch.uint8, "<f4": torch.float32,
              "float32": torch.float32, "<f8": torch.float64, "float64": torch.float64}.get(v.get("dtype"))
        if dt is None:
            raise HTTPException(400, f"'{field}': unsupported dtype {v.get('dtype')!r}")
        raw = base64.b64decode(v["__numpy__"])
        t = torch.frombuffer(bytearray(raw), dtype=dt) if raw else torch.zeros(0, dtype=dt)
        try:
            return t.reshape(v.get("shape", [-1])).to(dtype)
        except RuntimeError as e:
            raise HTTPException(400, f"'{field}': {e}")
    try:
        return torch.tensor(v, dtype=dtype)
    except (TypeError, ValueError) as e:
        raise HTTPException(400, f"'{field}': not an array ({e})")


def numpy_json(t):
    t = t.detach().to(torch.float32).contiguous()
    return {"__numpy__": base64.b64encode(t.numpy().tobytes()).decode(), "dtype": "<f4", "shape": list(t.shape)}


def make_app(checkpoint):
    cfg, P, vocabulary = bench_model_torch.read_checkpoint(checkpoint, with_vocabulary=True)
    index = {w: i for i, w in enumerate(vocabulary)}
    S, V, H, A = cfg["image_size"], cfg["num_views"], cfg["chunk"], cfg["action_dim"]
    torch.set_grad_enabled(False)
    app = FastAPI(title="Sieve reference remote policy (OpenVLA wire format)")

    @app.get("/health")
    def health():
        return {"status": "ok"}

    @app.post("/act")
    async def act(request: Request):
        try:
            body = json.loads(await request.body())
            if isinstance(body, dict) and set(body) == {"encoded"}:
                body = json.loads(body["encoded"])
        except (ValueError, TypeError) as e:
            raise HTTPException(400, f"malformed JSON: {e}")
        if not isinstance(body, dict) or not isinstance(body.get("instruction"), str):
            raise HTTPException(400, "the body needs 'instruction' (a string)")
        images = torch.zeros(1, V, S, S, 3)
        front = body.get("full_image", body.get("image"))
        if front is None:
            raise HTTPException(400, "'image' (or 'full_image') is required")
        views = [("front", front)] + ([("wrist_image", body["wrist_image"])] if V > 1 and "wrist_image" in body else [])
        for v, (name, img) in enumerate(views):
            t = array_of(img, name, torch.float32)
            if tuple(t.shape) != (S, S, 3):
                raise HTTPException(422, f"'{name}' must be ({S}, {S}, 3), got {tuple(t.shape)}")
            images[0, v] = t
        state = array_of(body.get("state", [0.0] * cfg["state_dim"]), "state", torch.float32).reshape(1, -1)
        if state.shape[1] != cfg["state_dim"]:
            raise HTTPException(422, f"'state' must have {cfg['state_dim']} values")
        pref = array_of(body.get("preference", [0.5, 0.5]), "preference", torch.float32).reshape(1, -1)
        keep = float(body.get("keep_ratio", 0.5))
        if not 0 < keep <= 1:
            raise HTTPException(422, "'keep_ratio' must lie in (0, 1]")
        words = [w for w in split_words(body["instruction"]) if w not in WORDS]
        tokens = [index.get(w, 1) for w in words][: cfg["max_instr_len"]]
        batch = {"images": images, "tokens": [tokens], "state": state, "pref": pref,
                 "prune": [{"k": -1, "keep_ratio": keep, "noise": False, "sigma": 0.0, "seed": 0}]}
        mean = policy_ref.forward(P, cfg, batch)[0].reshape(H, A)
        answer = [numpy_json(mean[h]) for h in range(H)] if body.get("return_chunk") else numpy_json(mean[0])
        return JSONResponse(answer)

    return app


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8000)
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    uvicorn.run(make_app(a.checkpoint), host=a.host, port=a.port, log_level="warning")


if __name__ == "__main__":
    main()
