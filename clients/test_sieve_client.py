"""Tests of clients/sieve_client.py against the built binary (standard library only).

    SIEVE_BIN=build/sieve python3 clients/test_sieve_client.py
"""
import os
import re
import signal
import subprocess
import sys
import unittest
import zlib
import struct

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from sieve_client import SieveClient, SieveError  # noqa: E402


def png(w, h, seed=0):
    raw = b"".join(b"\x00" + bytes((x * 7 + y * 3 + seed) % 256 for x in range(w * 3)) for y in range(h))

    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


class ClientTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        binary = os.environ.get("SIEVE_BIN", "build/sieve")
        cls.proc = subprocess.Popen([binary, "serve", "--init-random", "--port", "0"],
                                    stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        line = cls.proc.stdout.readline()
        m = re.search(r"http://127\.0\.0\.1:(\d+)", line)
        if not m:
            cls.proc.kill()
            raise RuntimeError("no listening line: " + line)
        cls.client = SieveClient(f"http://127.0.0.1:{m.group(1)}")
        cls.client.wait_ready(timeout=60)
        cls.front, cls.wrist = png(64, 64, 1), png(64, 64, 2)

    @classmethod
    def tearDownClass(cls):
        cls.proc.send_signal(signal.SIGTERM)
        cls.proc.wait(timeout=15)

    def test_health_and_model(self):
        self.assertEqual(self.client.health()["status"], "ok")
        self.assertTrue(self.client.ready())
        m = self.client.model()
        self.assertEqual([c["name"] for c in m["cameras"]], ["front", "wrist"])
        self.assertEqual(m["action"]["chunk"], 4)

    def test_act_json(self):
        out = self.client.act("open the drawer carefully", {"front": self.front, "wrist": self.wrist},
                              state=[0, 0.5, 0.2, 1], keep_ratio=0.5, request_id="py-1")
        self.assertEqual(out["request_id"], "py-1")
        self.assertEqual(len(out["actions"]), 4)
        self.assertEqual(out["instruction"]["task"], "open the drawer")
        self.assertAlmostEqual(out["preference"]["weights"][0], 0.3)
        self.assertEqual(out["pruning"]["k"], 64)

    def test_act_raw_and_multipart(self):
        raw = (bytes(64 * 64 * 3), 64, 64)
        out = self.client.act("press the button", {"front": raw}, keep_tokens=5)
        self.assertEqual(out["pruning"]["k"], 5)
        out = self.client.act_multipart("press the button quickly", {"front": self.front},
                                        state=[0, 0, 0, 1], keep_ratio=0.25, deterministic=False, seed=4)
        self.assertEqual(out["pruning"]["k"], 32)
        self.assertIsNotNone(out["log_prob"])
        self.assertAlmostEqual(out["preference"]["weights"][0], 0.9)

    def test_overlay_and_openvla(self):
        pngbytes = self.client.overlay("open the drawer", {"front": self.front})
        self.assertEqual(pngbytes[:8], b"\x89PNG\r\n\x1a\n")
        a = self.client.openvla_act(bytes(224 * 224 * 3), 224, 224, "open the drawer")
        b = self.client.openvla_act(bytes(224 * 224 * 3), 224, 224, "open the drawer", double_encoded=True)
        self.assertEqual(len(a), 4)
        self.assertEqual(a, b)

    def test_errors(self):
        with self.assertRaises(SieveError) as e:
            self.client.act("", {"front": self.front})
        self.assertEqual(e.exception.status, 400)
        with self.assertRaises(SieveError) as e:
            self.client.act("open", {"front": b"not a png"})
        self.assertEqual(e.exception.status, 422)
        self.assertEqual(e.exception.type, "unprocessable_input_error")
        with self.assertRaises(SieveError) as e:
            self.client.act("open", {"front": self.front}, keep_ratio=2)
        self.assertEqual(e.exception.status, 400)
        self.assertIn("sieve_http_requests_total", self.client.metrics())


if __name__ == "__main__":
    unittest.main()
