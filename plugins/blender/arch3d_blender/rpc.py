"""A client of `arch3d serve --stdio`: JSON-RPC 2.0 framed as the Language Server Protocol
frames it (docs/protocol.md). Pure Python (no bpy), so the add-on and the protocol tests share it.
"""

import json
import queue
import subprocess
import threading
import time


class RpcError(Exception):
    """An error answer: its code, message and data (the field or file it names)."""

    def __init__(self, error):
        self.code = error.get("code")
        self.data = error.get("data")
        super().__init__(f"{error.get('message')} (code {self.code})")


def frame(message):
    """The bytes of one frame carrying `message` (a dict)."""
    body = json.dumps(message).encode("utf-8")
    return b"Content-Length: %d\r\n\r\n" % len(body) + body


def read_frames(stream, sink):
    """Reads frames from `stream` into the queue `sink` until the stream ends (then None)."""
    while True:
        length = None
        while True:
            line = stream.readline()
            if not line:
                sink.put(None)
                return
            line = line.strip()
            if not line:
                if length is None:
                    continue
                break
            name, _, value = line.decode("ascii", "replace").partition(":")
            if name.strip().lower() == "content-length":
                length = int(value.strip())
        body = stream.read(length)
        if len(body) < length:
            sink.put(None)
            return
        sink.put(json.loads(body.decode("utf-8")))


class Server:
    """`arch3d serve --stdio` started as a child process."""

    def __init__(self, argv, env=None, cwd=None):
        self.process = subprocess.Popen(
            argv,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
            cwd=cwd,
        )
        self.messages = queue.Queue()
        self.stderr_lines = []
        threading.Thread(
            target=read_frames, args=(self.process.stdout, self.messages), daemon=True
        ).start()
        threading.Thread(target=self._drain_stderr, daemon=True).start()
        self.next_id = 1
        self.sent = []
        self.received = []

    def _drain_stderr(self):
        for line in self.process.stderr:
            self.stderr_lines.append(line.decode("utf-8", "replace").rstrip())

    def send(self, message):
        """Sends one message (a dict)."""
        self.sent.append(message)
        self.send_raw(frame(message))

    def send_raw(self, data):
        """Sends bytes as they are (for tests of what the server does with bad frames)."""
        self.process.stdin.write(data)
        self.process.stdin.flush()

    def next_message(self, timeout=60.0):
        """The next message from the server, or None once its output has ended."""
        message = self.messages.get(timeout=timeout)
        if message is not None:
            self.received.append(message)
        return message

    def start(self, method, params=None):
        """Sends a request; its id."""
        request_id = self.next_id
        self.next_id += 1
        message = {"jsonrpc": "2.0", "id": request_id, "method": method}
        if params is not None:
            message["params"] = params
        self.send(message)
        return request_id

    def wait(self, request_id, on_progress=None, timeout=900.0):
        """Waits for the answer to `request_id` (its result, or RpcError), handing each of its
        `$/progress` values to `on_progress`."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no answer to request {request_id} in {timeout} s")
            message = self.next_message(timeout=left)
            if message is None:
                raise ConnectionError(
                    "the server closed its output: " + " | ".join(self.stderr_lines[-5:])
                )
            if message.get("method") == "$/progress":
                if on_progress and message["params"]["token"] == request_id:
                    on_progress(message["params"]["value"])
                continue
            if message.get("id") == request_id:
                if "error" in message:
                    raise RpcError(message["error"])
                return message["result"]

    def request(self, method, params=None, on_progress=None, timeout=900.0):
        """Calls `method` and waits for its result."""
        return self.wait(self.start(method, params), on_progress, timeout)

    def notify(self, method, params=None):
        """Sends a notification."""
        message = {"jsonrpc": "2.0", "method": method}
        if params is not None:
            message["params"] = params
        self.send(message)

    def cancel(self, request_id):
        """Asks the server to stop `request_id`."""
        self.notify("$/cancelRequest", {"id": request_id})

    def close(self, timeout=30.0):
        """`shutdown`, `exit`, and the server's exit status."""
        try:
            self.request("shutdown", timeout=timeout)
            self.notify("exit")
        except (BrokenPipeError, ConnectionError, RpcError):
            pass
        try:
            return self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            raise
