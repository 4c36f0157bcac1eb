#!/usr/bin/env python3
"""The reference external scanner driver: replays a capture (an `arch3d-capture/1` manifest and
its frames) as if it were a scanner, speaking the engine's driver protocol (docs/protocol.md,
"External device drivers") on standard input and output. A device maker starts from it.

    arch3d scan --plugin "exec:python3 plugins/external/replay_driver.py CAPTURE.json" \
        --rig RIG -o OUT

The projector's frame shown is told by `show` (its index in the codec); `capture` answers with
the recorded frame of that index of every camera. Standard library only.

`--fault crash|hang|out-of-turn|garbage` (for the engine's tests) misbehaves at the
`--fault-at`-th capture: exits with status 3, never answers, answers a request of its own, or
writes bytes that are not a frame.
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path


def read_message(stream):
    """One framed message from `stream`, or None at its end."""
    length = None
    while True:
        line = stream.readline()
        if not line:
            return None
        line = line.strip()
        if not line:
            if length is None:
                continue
            break
        name, _, value = line.decode("ascii", "replace").partition(":")
        if name.strip().lower() == "content-length":
            length = int(value.strip())
    body = stream.read(length)
    return json.loads(body.decode("utf-8"))


def write_message(stream, message):
    body = json.dumps(message).encode("utf-8")
    stream.write(b"Content-Length: %d\r\n\r\n" % len(body) + body)
    stream.flush()


def shared_root(manifest):
    """Where `shared:` frame roots point: ARCH3D_SHARED, else `shared/` beside the repository."""
    if os.environ.get("ARCH3D_SHARED"):
        return Path(os.environ["ARCH3D_SHARED"])
    return Path(__file__).resolve().parents[3] / "shared"


class Replay:
    def __init__(self, manifest_path):
        self.path = Path(manifest_path).resolve()
        self.manifest = json.loads(self.path.read_text())
        if self.manifest.get("format") != "arch3d-capture/1":
            raise SystemExit(f"{self.path}: not an arch3d-capture/1 manifest")
        root = self.manifest.get("frames_root")
        if root is None:
            base = self.path.parent
        elif root.startswith("shared:"):
            base = shared_root(self.path) / root[len("shared:"):]
        else:
            base = self.path.parent / root
        self.cameras = [
            (c["name"], [str(base / f) for f in c["frames"]]) for c in self.manifest["cameras"]
        ]
        self.shown = None

    def initialize(self, params):
        m = self.manifest
        return {
            "projector": m["projector"],
            "cameras": [name for name, _ in self.cameras],
            "bit_depth": m["bit_depth"],
            "codec": m["codec"],
            "decode": m.get("decode", {}),
            "stage": False,
        }

    def show(self, params):
        frame = params["frame"]
        if not 0 <= frame < len(self.cameras[0][1]):
            raise ValueError(f"frame {frame}: the capture has {len(self.cameras[0][1])}")
        self.shown = frame
        return None

    def capture(self, params):
        if self.shown is None:
            raise ValueError("capture before any frame was shown")
        return {"frames": [files[self.shown] for _, files in self.cameras]}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("capture")
    p.add_argument("--fault", choices=["crash", "hang", "out-of-turn", "garbage"])
    p.add_argument("--fault-at", type=int, default=3)
    args = p.parse_args()
    replay = Replay(args.capture)
    methods = {"initialize": replay.initialize, "show": replay.show, "capture": replay.capture,
               "shutdown": lambda params: None}
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    captures = 0
    while True:
        message = read_message(stdin)
        if message is None:
            return 0
        method, rid = message.get("method"), message.get("id")
        if method == "capture":
            captures += 1
            if args.fault and captures == args.fault_at:
                print(f"replay driver: fault '{args.fault}' at capture {captures}",
                      file=sys.stderr, flush=True)
                if args.fault == "crash":
                    sys.exit(3)
                if args.fault == "hang":
                    time.sleep(3600)
                if args.fault == "out-of-turn":
                    write_message(stdout, {"jsonrpc": "2.0", "id": 99, "method": "stage.move",
                                           "params": {"steps": [1, 2]}})
                    continue
                if args.fault == "garbage":
                    stdout.write(b"this is not a frame\r\n\r\n")
                    stdout.flush()
                    continue
        if rid is None:
            continue
        handler = methods.get(method)
        if handler is None:
            write_message(stdout, {"jsonrpc": "2.0", "id": rid,
                                   "error": {"code": -32601, "message": f"no method `{method}`"}})
            continue
        try:
            write_message(stdout, {"jsonrpc": "2.0", "id": rid,
                                   "result": handler(message.get("params") or {})})
        except (KeyError, ValueError, TypeError) as e:
            write_message(stdout, {"jsonrpc": "2.0", "id": rid,
                                   "error": {"code": -32602, "message": str(e)}})
        if method == "shutdown":
            return 0


if __name__ == "__main__":
    sys.exit(main())
