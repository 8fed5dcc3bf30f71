"""Sieve policy server client, standard library only (Python 3.8+).

    from sieve_client import SieveClient
    c = SieveClient("http://127.0.0.1:8080", api_key=None)
    c.wait_ready()
    out = c.act("open the drawer carefully", {"front": open("front.png", "rb").read()},
                state=[0, 0.5, 0.2, 1], keep_ratio=0.5)
    print(out["actions"], out["preference"]["weights"], out["pruning"]["k"])

Errors come back as SieveError(status, type, message), parsed from the server's
{"error": {"code", "type", "message"}} body.
"""
import base64
import json
import struct
import time
import urllib.error
import urllib.request
import uuid

__all__ = ["SieveClient", "SieveError"]


class SieveError(Exception):
    def __init__(self, status, type_, message):
        super().__init__(f"{status} {type_}: {message}")
        self.status, self.type, self.message = status, type_, message


class SieveClient:
    def __init__(self, base_url="http://127.0.0.1:8080", api_key=None, timeout=30.0):
        self.base = base_url.rstrip("/")
        self.api_key = api_key
        self.timeout = timeout

    # -- transport -------------------------------------------------------------------------
    def _request(self, method, path, body=None, content_type=None, raw=False):
        headers = {}
        if self.api_key:
            headers["Authorization"] = "Bearer " + self.api_key
        if content_type:
            headers["Content-Type"] = content_type
        req = urllib.request.Request(self.base + path, data=body, method=method, headers=headers)
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as r:
                data = r.read()
                return data if raw else json.loads(data)
        except urllib.error.HTTPError as e:
            data = e.read()
            try:
                err = json.loads(data)["error"]
                raise SieveError(err["code"], err["type"], err["message"]) from None
            except (ValueError, KeyError, TypeError):
                raise SieveError(e.code, "http_error", data[:200].decode("utf-8", "replace")) from None

    def _json(self, path, obj, raw=False):
        return self._request("POST", path, json.dumps(obj).encode(), "application/json", raw=raw)

    # -- routes ----------------------------------------------------------------------------
    def health(self):
        return self._request("GET", "/v1/health")

    def ready(self):
        """True once the model is loaded and warmed up."""
        try:
            self._request("GET", "/v1/ready")
            return True
        except SieveError as e:
            if e.status == 503:
                return False
            raise

    def wait_ready(self, timeout=60.0, interval=0.1):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                if self.ready():
                    return True
            except (urllib.error.URLError, ConnectionError):
                pass
            time.sleep(interval)
        raise TimeoutError(f"{self.base} not ready after {timeout} s")

    def model(self):
        return self._request("GET", "/v1/model")

    def tasks(self):
        """GET /v1/tasks: suites, tasks with their instructions and horizons, perturbation kinds."""
        return self._request("GET", "/v1/tasks")

    def render(self, task, seed=0, perturbation="none"):
        """POST /v1/render: the first frame of an episode, as the base64 PNGs /v1/act takes."""
        return self._json("/v1/render", {"task": task, "seed": seed, "perturbation": perturbation})

    def metrics(self):
        return self._request("GET", "/metrics", raw=True).decode()

    @staticmethod
    def _images(images):
        """camera -> PNG/JPEG bytes, a path, or (raw_bytes, height, width) of RGB uint8."""
        out = {}
        for cam, v in images.items():
            if isinstance(v, str):
                with open(v, "rb") as f:
                    v = f.read()
            if isinstance(v, tuple):
                data, h, w = v
                out[cam] = {"data": base64.b64encode(data).decode(), "shape": [h, w, 3], "dtype": "uint8"}
            else:
                out[cam] = base64.b64encode(v).decode()
        return out

    def _act_body(self, instruction, images, **kw):
        body = {"instruction": instruction, "images": self._images(images)}
        for k, v in kw.items():
            if v is not None:
                body[k] = v
        return body

    def act(self, instruction, images, state=None, preference=None, keep_ratio=None, keep_tokens=None,
            latency_budget_ms=None, seed=None, deterministic=None, resize=None, request_id=None):
        """POST /v1/act (JSON). Returns the answer as a dict."""
        return self._json("/v1/act", self._act_body(
            instruction, images, state=state, preference=preference, keep_ratio=keep_ratio,
            keep_tokens=keep_tokens, latency_budget_ms=latency_budget_ms, seed=seed,
            deterministic=deterministic, resize=resize, request_id=request_id))

    def overlay(self, instruction, images, **kw):
        """POST /v1/act/overlay: PNG bytes with the kept patches outlined."""
        return self._json("/v1/act/overlay", self._act_body(instruction, images, **kw), raw=True)

    def act_multipart(self, instruction, files, **fields):
        """POST /v1/act as multipart/form-data; files: camera -> PNG/JPEG bytes."""
        boundary = "sieve" + uuid.uuid4().hex
        parts = []
        for cam, data in files.items():
            parts.append((f'--{boundary}\r\nContent-Disposition: form-data; name="{cam}"; '
                          f'filename="{cam}.png"\r\nContent-Type: application/octet-stream\r\n\r\n').encode()
                         + data + b"\r\n")
        for k, v in dict(fields, instruction=instruction).items():
            if v is None:
                continue
            if isinstance(v, (list, tuple)):
                v = ",".join(str(x) for x in v)
            elif isinstance(v, bool):
                v = "true" if v else "false"
            parts.append(f'--{boundary}\r\nContent-Disposition: form-data; name="{k}"\r\n\r\n{v}\r\n'.encode())
        body = b"".join(parts) + f"--{boundary}--\r\n".encode()
        return self._request("POST", "/v1/act", body, "multipart/form-data; boundary=" + boundary)

    def openvla_act(self, rgb, height, width, instruction, double_encoded=False):
        """POST /act with OpenVLA's json-numpy body; returns the first action as a list of floats."""
        payload = {"image": {"__numpy__": base64.b64encode(rgb).decode(), "dtype": "|u1",
                             "shape": [height, width, 3]}, "instruction": instruction}
        if double_encoded:
            out = json.loads(self._json("/act", {"encoded": json.dumps(payload)}))
        else:
            out = self._json("/act", payload)
        raw = base64.b64decode(out["__numpy__"])
        return list(struct.unpack("<%df" % (len(raw) // 4), raw))
