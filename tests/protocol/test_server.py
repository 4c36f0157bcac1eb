"""The protocol suite of `arch3d serve --stdio`, run against the real binary: every method
(its params and result checked against docs/protocol.schema.json), progress and cancellation,
1,000 malformed or hostile messages (the server answers each well-formed request that follows,
does not crash or hang, and its memory stays bounded), and the overhead of a `reconstruct`
through the server beside the same job through the CLI.

    python tests/protocol/test_server.py --arch3d target/release/arch3d --out DIR

Needs `jsonschema` (scripts/pyenv.sh installs it into target/pyenv). Prints one figure per line
and `N passed, N failed` at the end; exits non-zero on a failure.
"""

import argparse
import json
import os
import random
import shutil
import statistics
import subprocess
import sys
import time
import traceback
from pathlib import Path

import jsonschema

ROOT = Path(__file__).resolve().parents[2]
# The add-on's client, imported on its own (its package needs Blender's bpy).
sys.path.insert(0, str(ROOT / "plugins" / "blender" / "arch3d_blender"))
from rpc import RpcError, Server, frame  # noqa: E402

SCHEMA = json.loads((ROOT / "docs" / "protocol.schema.json").read_text())
CODES = {"parse": -32700, "invalid_request": -32600, "no_method": -32601,
         "invalid_params": -32602, "not_initialized": -32002, "cancelled": -32800,
         "bad_data": -32001, "file": -32003}


VALIDATORS = {}


def check(instance, ref):
    """Validates `instance` against the schema's definition at `ref` ("params/scan.run")."""
    if ref not in VALIDATORS:
        schema = {**SCHEMA, "$ref": "#/$defs/" + ref}
        jsonschema.Draft202012Validator.check_schema(schema)
        VALIDATORS[ref] = jsonschema.Draft202012Validator(schema)
    VALIDATORS[ref].validate(instance)


def check_envelope(message):
    """Every message the server sends is a result, an error or a progress notification."""
    kinds = ["messages/result", "messages/error", "messages/progress"]
    errors = []
    for k in kinds:
        try:
            check(message, k)
            return k
        except jsonschema.ValidationError as e:
            errors.append(e.message)
    raise AssertionError(f"not a server message: {message}: {errors}")


class Suite:
    def __init__(self, args):
        self.arch3d = str(Path(args.arch3d).resolve())
        self.out = Path(args.out).resolve()
        self.env = dict(os.environ)
        self.env.setdefault("ARCH3D_SHARED", str(ROOT.parent / "shared"))
        self.shared = Path(self.env["ARCH3D_SHARED"])
        self.passed = 0
        self.failed = 0

    def server(self):
        return Server([self.arch3d, "serve", "--stdio"], env=self.env, cwd=str(ROOT))

    def call(self, s, method, params=None, **kw):
        """A request checked against the schema both ways."""
        check(params if params is not None else {}, "params/" + method)
        result = s.request(method, params, **kw)
        check(result, "results/" + method)
        return result

    def error_of(self, s, method, params=None):
        try:
            s.request(method, params, timeout=120)
        except RpcError as e:
            return e
        raise AssertionError(f"{method} {params} was not refused")

    def run(self, name, test):
        started = time.monotonic()
        try:
            test()
            self.passed += 1
            print(f"ok   {name} ({time.monotonic() - started:.1f} s)", flush=True)
        except Exception:
            self.failed += 1
            print(f"FAIL {name}", flush=True)
            traceback.print_exc()

    # --- every method -------------------------------------------------------------------

    def test_methods(self):
        work = self.out / "methods"
        shutil.rmtree(work, ignore_errors=True)
        work.mkdir(parents=True)
        s = self.server()
        init = self.call(s, "initialize", {"client_name": "protocol suite", "compute": "cpu"})
        assert init["protocol_version"] == 1
        assert set(init["capabilities"]["methods"]) >= {
            "capture.open", "scan.run", "reconstruct", "register", "fuse", "mesh.export",
            "trueness", "plan.check", "guide.run", "shutdown"}
        skull = str(ROOT / "tests" / "data" / "skull_gray.capture.json")
        rig = str(self.shared / "data/structured-light/slstudio-skull/calibration.xml")
        opened = self.call(s, "capture.open", {"capture": skull})
        assert opened["projector"] == {"width": 1824, "height": 1140}, opened
        assert opened["cameras"][0]["frames"] == 12, opened

        # reconstruct: the same cloud as the CLI's (the bodies after the header are equal).
        cloud = work / "skull.ply"
        got = self.call(s, "reconstruct", {"capture": skull, "rig": rig, "output": str(cloud)})
        cli = work / "skull_cli.ply"
        subprocess.run([self.arch3d, "reconstruct", skull, "--rig", rig, "--compute", "cpu",
                        "-o", str(cli)], check=True, env=self.env, capture_output=True)
        body = lambda p: p.read_bytes().split(b"end_header\n", 1)[1]
        assert body(cloud) == body(cli), "the server's cloud differs from the CLI's"
        print(f"     reconstruct: {got['points']} points, the CLI's cloud byte for byte")

        # scan.run with its progress: begin, reports rising, end.
        folder = work / "scan"
        seen = []
        scan = self.call(s, "scan.run", {"plugin": "sim", "preset": "arch3d-paper", "views": 8,
                                         "seed": 3, "output": str(folder)},
                         on_progress=seen.append)
        kinds = [v["kind"] for v in seen]
        assert kinds[0] == "begin" and kinds[-1] == "end" and "report" in kinds, kinds
        shares = [v["percentage"] for v in seen if "percentage" in v]
        assert shares == sorted(shares) and shares[-1] >= 50, shares
        for m in scan["meshes"]:
            assert Path(m).is_file(), m
        assert scan["registration"]["pairs_kept"] >= 7, scan
        print(f"     scan.run: {scan['views']} views, {scan['triangles']} triangles, "
              f"{len(seen)} progress messages, registered over "
              f"{scan['registration']['pairs_kept']} pairs")

        # mesh.export with deviation colours, read back.
        truth = str(folder / "truth" / "arch.stl")
        coloured = work / "deviation.ply"
        exported = self.call(s, "mesh.export", {"input": str(folder), "output": str(coloured),
                                                "colours": "deviation", "reference": truth,
                                                "range_um": 50})
        header = coloured.read_bytes().split(b"end_header\n", 1)[0].decode()
        assert f"element vertex {exported['vertices']}" in header, header
        assert "property uchar red" in header
        # The Arch3D paper's 352x288 cameras: about 30 µm RMS (the modern rig's demo: 9.4 µm).
        assert exported["deviation"]["rms_mm"] < 0.05, exported
        print(f"     mesh.export: {exported['vertices']} vertices, deviation "
              f"{1e3 * exported['deviation']['rms_mm']:.1f} µm RMS")

        t = self.call(s, "trueness", {"input": str(folder / "arch.stl"), "reference": truth,
                                      "best_fit": True})
        assert t["format"] == "arch3d-trueness/1"

        # fuse the scan's views again (placed by their recorded poses, not registered).
        fused = work / "fused.stl"
        f = self.call(s, "fuse", {"views": [str(folder)], "rig": str(folder / "rig.json"),
                                  "outputs": [str(fused)], "register": False})
        assert fused.is_file() and f["triangles"] > 0 and f["registration"] is None, f

        # register two views reconstructed in the arch frame.
        clouds = []
        for v in ["view_003", "view_004"]:
            out = work / f"{v}.ply"
            self.call(s, "reconstruct", {"capture": str(folder / v / "capture.json"),
                                         "rig": str(folder / "rig.json"), "output": str(out),
                                         "place": True})
            clouds.append(str(out))
        # Placed by the nominal stage (off by ~0.1 mm): fine radii, as the scan's own
        # registration uses (the default 10 mm start lets partial views of an arch slide).
        r = self.call(s, "register", {"source": clouds[0], "target": clouds[1],
                                      "output": str(work / "pair.json"), "schedule_mm": [1, 0.3]})
        moved = sum(abs(v) for v in r["t_target_source"]["translation"])
        assert r["rms_mm"] < 0.05 and r["overlap"] > 0.2 and moved < 1.0, r
        print(f"     register: {1e3 * r['rms_mm']:.1f} µm RMS over {100 * r['overlap']:.0f} % "
              f"of view_003, moved {moved:.3f} mm")

        # plan.check, inline: one implant kept clear, one too near the canal.
        plan = {"format": "arch3d-plan/1", "jaw": "lower", "implants": [
            {"fdi": 36, "entry_mm": [0, 0, 0], "apex_mm": [0, 0, -10], "diameter_mm": 4,
             "length_mm": 10}],
            "anatomy": {"canal_mm": [[-10, 0, -16], [10, 0, -16]], "canal_radius_mm": 1.5}}
        # The canal's surface 14.5 mm down, the implant's (a 2 mm radius capsule) 12 mm down:
        # 2.5 mm apart, margin 2 mm; 12 mm long, 0.5 mm apart.
        ok = self.call(s, "plan.check", {"plan": plan})
        assert ok["ok"] and abs(ok["clearances"][0]["clearance_mm"] - 2.5) < 1e-9, ok
        plan["implants"][0]["apex_mm"] = [0, 0, -12]
        plan["implants"][0]["length_mm"] = 12
        near = self.call(s, "plan.check", {"plan": plan})
        assert not near["ok"] and abs(near["violations"][0]["clearance_mm"] - 0.5) < 1e-9, near
        bad = self.error_of(s, "plan.check", {"plan": {**plan, "implants": []}})
        assert bad.code == CODES["bad_data"] and "implants" in str(bad), bad

        g = self.call(s, "guide.run", {"scan": str(folder)})
        assert g["deviations"]["entry_mm"] < 0.3, g
        print(f"     guide.run: entry {g['deviations']['entry_mm']:.3f} mm, angle "
              f"{g['deviations']['angle_deg']:.3f}°")

        # Errors name the field or the file, and the server goes on.
        e = self.error_of(s, "scan.run", {"plugin": "sim", "views": "ten",
                                          "output": str(work / "x")})
        assert e.code == CODES["invalid_params"] and e.data == {"field": "views"}, e
        e = self.error_of(s, "capture.open", {"capture": str(work / "missing.json")})
        assert e.code == CODES["file"] and "missing.json" in e.data["path"], e
        e = self.error_of(s, "mesh.export", {"input": str(cloud), "output": str(work / "c.ply")})
        assert e.code == CODES["bad_data"] and e.data["field"] == "faces", e
        assert not (work / "x").exists()
        for m in s.received:
            check_envelope(m)
        assert s.close() == 0
        print(f"     {len(s.received)} messages from the server, each valid by the schema")

    # --- cancellation -------------------------------------------------------------------

    def test_cancel(self):
        folder = self.out / "cancelled"
        shutil.rmtree(folder, ignore_errors=True)
        s = self.server()
        s.request("initialize", {"compute": "cpu"})
        worst = 0.0
        # Cancelled in its stage calibration, while capturing views, and while reconstructing.
        for stage in ["calibrating the stage", "capturing view 2", "reconstructed view 1"]:
            rid = s.start("scan.run", {"plugin": "sim", "views": 3, "output": str(folder)})
            asked = None
            while True:
                m = s.next_message(timeout=600)
                assert m is not None, s.stderr_lines[-5:]
                if m.get("method") == "$/progress":
                    msg = m["params"]["value"].get("message", "")
                    if asked is None and msg.startswith(stage):
                        s.cancel(rid)
                        asked = time.monotonic()
                    continue
                assert m.get("id") == rid, m
                took = time.monotonic() - (asked or time.monotonic())
                assert asked is not None, "finished before it could be cancelled"
                assert m["error"]["code"] == CODES["cancelled"], m
                break
            worst = max(worst, took)
            assert took < 1.0, f"cancelled at '{stage}' after {took:.2f} s"
            assert not folder.exists(), f"{folder} left behind"
            print(f"     cancelled at '{stage}': answered {1e3 * took:.0f} ms later, "
                  "nothing left")
        # A request after them is served.
        assert s.request("capture.open", {"capture": str(ROOT / "tests/data/skull_gray.capture.json")})
        assert s.close() == 0

    # --- hostile input ------------------------------------------------------------------

    def hostile(self, rng, k):
        """One malformed or hostile message (bytes) and what it is."""
        word = lambda: "".join(rng.choice("abcdefgh{}[]\":,\\ \x00é") for _ in range(rng.randint(0, 30)))
        kind = k % 12
        if kind == 0:
            return b"Content-Length: %d\r\n\r\n" % 12 + b"{not json!!}", "bad JSON"
        if kind == 1:
            body = word().encode("utf-8")
            return b"Content-Length: %d\r\n\r\n" % len(body) + body, "random bytes"
        if kind == 2:
            return frame([{"jsonrpc": "2.0", "id": 1, "method": "initialize"}]), "a batch"
        if kind == 3:
            return frame({"jsonrpc": "1.0", "id": k, "method": "capture.open"}), "wrong version"
        if kind == 4:
            return frame({"jsonrpc": "2.0", "id": {"x": 1}, "method": "fuse"}), "bad id"
        if kind == 5:
            return frame({"jsonrpc": "2.0", "id": -k, "method": word()}), "unknown method"
        if kind == 6:
            params = rng.choice([{"capture": 7}, {"capture": None}, {"capture": ""},
                                 {"capture": "x", "extra": [1]}, [1, 2], {"capture": ["a"]}])
            return frame({"jsonrpc": "2.0", "id": -k, "method": "capture.open",
                          "params": params}), "wrong param types"
        if kind == 7:
            params = {"plugin": rng.choice(["sim", "robot", 3]), "views": rng.choice([-1, 0, 1e9, "x"]),
                      "output": rng.choice(["", 5, "/proc/x"])}
            return frame({"jsonrpc": "2.0", "id": -k, "method": "scan.run", "params": params}), "bad scan"
        if kind == 8:
            return b"Content-Type: text/plain\r\nX: y\r\n\r\n", "no Content-Length"
        if kind == 9:
            return b"Content-Length: -5\r\n\r\n", "negative length"
        if kind == 10:
            return b"garbage line without colon\r\nContent-Length: 2\r\n\r\n{}", "bad header line"
        return frame({"jsonrpc": "2.0", "method": "$/cancelRequest", "params": {"id": rng.random()}}), \
            "cancel of nothing"

    def vm_hwm_mb(self, pid):
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
        return float("nan")

    def test_hostile(self):
        rng = random.Random(17)
        s = self.server()
        s.request("initialize", {"compute": "cpu"})
        skull = str(ROOT / "tests/data/skull_gray.capture.json")
        plan = {"format": "arch3d-plan/1", "jaw": "lower", "implants": [
            {"fdi": 36, "entry_mm": [0, 0, 0], "apex_mm": [0, 0, -10], "diameter_mm": 4,
             "length_mm": 10}]}
        kinds = {}
        started = time.monotonic()
        for k in range(995):
            data, kind = self.hostile(rng, k)
            kinds[kind] = kinds.get(kind, 0) + 1
            s.send_raw(data)
            # The well-formed request after it is answered (a quick one; every 50th reads files).
            try:
                if k % 50 == 0:
                    result = s.request("capture.open", {"capture": skull}, timeout=30)
                    assert result["projector"]["width"] == 1824
                else:
                    assert s.request("plan.check", {"plan": plan}, timeout=30)["ok"]
            except Exception as e:
                raise AssertionError(f"after hostile message {k} ({kind}): {data[:80]!r}") from e
        # A body over the 16 MiB limit, sent whole: skipped, the stream stays in step.
        s.send_raw(b"Content-Length: %d\r\n\r\n" % (20 << 20) + b" " * (20 << 20))
        assert s.request("capture.open", {"capture": skull}, timeout=60)
        hwm = self.vm_hwm_mb(s.process.pid)
        # Requests after shutdown are refused, and exit ends it with status 0.
        s.request("shutdown")
        for k in range(3):
            e = self.error_of(s, "capture.open", {"capture": skull})
            assert e.code == CODES["invalid_request"] and "shutdown" in str(e), e
        s.notify("exit")
        assert s.process.wait(timeout=10) == 0
        errors = [m for m in s.received if "error" in m]
        for m in s.received:
            check_envelope(m)
        took = time.monotonic() - started
        print(f"     {sum(kinds.values()) + 4} hostile messages ({len(kinds)} kinds) in {took:.1f} s, "
              f"{len(errors)} errors answered, every following request served; peak memory "
              f"{hwm:.0f} MB")
        assert hwm < 200, f"peak memory {hwm:.0f} MB"

        # Streams that end badly: a huge Content-Length, a truncated frame, a line without end.
        for data, what in [(b"Content-Length: 99999999999999\r\n\r\n{}", "huge Content-Length"),
                           (b"Content-Length: 100\r\n\r\n{\"jsonrpc\"", "truncated frame"),
                           (b"Content-Length: 5" + b"5" * 100000, "a header line without end")]:
            s = self.server()
            s.request("initialize", {"compute": "cpu"})
            t = time.monotonic()
            s.send_raw(data)
            s.process.stdin.close()
            code = s.process.wait(timeout=10)
            # Not shut down first: status 1, as a language server exits.
            assert code == 1, (what, code, s.stderr_lines[-3:])
            print(f"     {what}, then the end of the input: exit {code} after "
                  f"{1e3 * (time.monotonic() - t):.0f} ms")

    # --- overhead -----------------------------------------------------------------------

    def test_overhead(self):
        skull = str(ROOT / "tests/data/skull_gray.capture.json")
        rig = str(self.shared / "data/structured-light/slstudio-skull/calibration.xml")
        work = self.out / "overhead"
        work.mkdir(parents=True, exist_ok=True)
        s = self.server()
        s.request("initialize", {"compute": "cpu"})
        server_s, cli_s = [], []
        for k in range(5):
            t = time.monotonic()
            subprocess.run([self.arch3d, "reconstruct", skull, "--rig", rig, "--compute", "cpu",
                            "-o", str(work / "cli.ply")], check=True, env=self.env,
                           capture_output=True)
            cli_s.append(time.monotonic() - t)
            t = time.monotonic()
            s.request("reconstruct", {"capture": skull, "rig": rig, "output": str(work / "srv.ply")})
            server_s.append(time.monotonic() - t)
        s.close()
        a, b = statistics.median(server_s), statistics.median(cli_s)
        print(f"     reconstruct skull_gray, median of 5 (CPU): server {a:.3f} s (request to "
              f"answer), CLI {b:.3f} s (process start to exit): {100 * (a / b - 1):+.1f} %")
        assert a <= 1.05 * b, f"server {a:.3f} s against the CLI's {b:.3f} s"


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--arch3d", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--only", default=None)
    args = p.parse_args()
    suite = Suite(args)
    for name in ["methods", "cancel", "hostile", "overhead"]:
        if args.only and name != args.only:
            continue
        suite.run(name, getattr(suite, "test_" + name))
    print(f"{suite.passed} passed, {suite.failed} failed")
    return 1 if suite.failed else 0


if __name__ == "__main__":
    sys.exit(main())
