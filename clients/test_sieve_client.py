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


def png_filtered(w, h, filters, seed=0):
    """An RGB PNG whose rows use the given filter types (0-4) in turn, and its pixel rows."""
    rows = [bytes((x * 31 + y * 17 + seed * 7 + (x * y) % 13) % 256 for x in range(w * 3)) for y in range(h)]
    out, prev = b"", bytes(w * 3)
    for y, row in enumerate(rows):
        f = filters[y % len(filters)]
        enc = bytearray()
        for x in range(w * 3):
            a = row[x - 3] if x >= 3 else 0
            b, c = prev[x], prev[x - 3] if x >= 3 else 0
            pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
            pred = [0, a, b, (a + b) // 2, a if pa <= pb and pa <= pc else b if pb <= pc else c][f]
            enc.append((row[x] - pred) & 255)
        out += bytes([f]) + bytes(enc)
        prev = row

    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)

    data = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(out)) + chunk(b"IEND", b""))
    return data, rows


class PngReaderTest(unittest.TestCase):
    def test_every_filter_type(self):
        import kept_patches
        for filters in ([0], [1], [2], [3], [4], [0, 1, 2, 3, 4]):
            data, rows = png_filtered(9, 7, filters, seed=filters[-1])
            w, h, got = kept_patches.read_png_rgb(data)
            self.assertEqual((w, h), (9, 7))
            self.assertEqual([bytes(r) for r in got], rows, filters)
        with self.assertRaises(ValueError):
            kept_patches.read_png_rgb(b"GIF89a")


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

    def test_render_and_kept_patches(self):
        import base64
        import kept_patches
        frame = self.client.render("drawer-close", 1000000, "background:3")
        self.assertEqual(frame["task"], "drawer-close")
        front = base64.b64decode(frame["images"]["front"])
        wrist = base64.b64decode(frame["images"]["wrist"])
        # the decoder reads the server's PNGs exactly: the same pixels sent raw give the same answer
        w, h, rows = kept_patches.read_png_rgb(front)
        ww, wh, wrows = kept_patches.read_png_rgb(wrist)
        self.assertEqual((w, h, ww, wh), (64, 64, 64, 64))
        as_png = self.client.act(frame["instruction"], {"front": front, "wrist": wrist}, state=frame["state"])
        as_raw = self.client.act(frame["instruction"], {"front": (b"".join(rows), h, w), "wrist": (b"".join(wrows), wh, ww)},
                                 state=frame["state"])
        self.assertEqual(as_png["actions"], as_raw["actions"])
        self.assertEqual(as_png["pruning"]["kept_indices"], as_raw["pruning"]["kept_indices"])
        res = kept_patches.analyse(self.client, ["drawer-close"], 2, 1000000, ["none", "background:3"], 0.5)
        self.assertEqual(res["none"]["jaccard"], 1.0)
        self.assertEqual(res["none"]["change_kept"], 0.0)
        self.assertEqual(res["none"]["unchanged_kept"], 1.0)
        self.assertGreater(res["background:3"]["change_kept"] + res["background:3"]["change_dropped"], 1.0)
        self.assertLess(res["background:3"]["unchanged_kept"], 1.0)
        self.assertEqual(res["none"]["touched"], 0.0)
        self.assertIsNone(res["none"]["touched_kept"])
        self.assertGreater(res["background:3"]["touched"], 0.0)
        self.assertTrue(0.0 <= res["background:3"]["touched_kept"] <= 1.0)
        with self.assertRaises(SieveError) as e:
            self.client.render("no-such-task")
        self.assertEqual(e.exception.status, 422)


if __name__ == "__main__":
    unittest.main()
