"""`g2g serve`: a warm process that runs `g2g translate` calls, so a call after the first skips start-up.

A translation of one observation takes well under a second once torch, the hand models and the pretrained pair
are loaded; loading them is most of a fresh process's several seconds (docs/PERFORMANCE.md, "One grasp"). While a
`g2g serve` runs, the `g2g translate` command line forwards its arguments, working directory and ``G2G_*``
variables over a Unix socket and prints what the server's run printed, with its exit code. Nothing else changes:
the server runs the same `g2g translate` in-process, one call at a time, and keeps loaded pairs in memory
(:func:`g2g.method.pretrained.keep_loaded`, keyed by their files' mtime and size).

Safety: the socket is created mode 0600 and a client only talks to a socket its own user owns. A server whose
g2g source differs from the client's (an edit, a pull) refuses the call and the client runs it in-process,
saying so. ``G2G_SERVE=0`` turns forwarding off; ``G2G_SERVE_SOCKET`` moves the socket. The server exits after
``--idle-timeout`` seconds without a call, on SIGTERM or SIGINT, and on ``g2g serve --stop``.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import signal
import socket
import stat
import sys
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any, Callable, Sequence

__all__ = ["FORWARDED", "socket_path", "code_fingerprint", "forward", "serve", "stop"]

FORWARDED = ("translate",)
"""Subcommands a running server takes over (the ones a user repeats interactively)."""
MAX_MESSAGE = 64 << 20
"""The longest JSON line either side reads (a call's printed output included)."""
CONNECT_TIMEOUT_S = 2.0


def socket_path() -> Path:
    """``$G2G_SERVE_SOCKET``, else ``g2g-serve-<uid>.sock`` in ``$XDG_RUNTIME_DIR`` or the temp folder."""
    if os.environ.get("G2G_SERVE_SOCKET"):
        return Path(os.environ["G2G_SERVE_SOCKET"])
    base = os.environ.get("XDG_RUNTIME_DIR") or tempfile.gettempdir()
    return Path(base) / f"g2g-serve-{os.getuid()}.sock"


def code_fingerprint() -> str:
    """What the server and client must share: the interpreter and every g2g source file's (path, mtime, size)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha1(f"{sys.executable}|{sys.version}".encode())
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
        for name in sorted(filenames):
            if name.endswith((".py", ".toml")):
                st = os.stat(os.path.join(dirpath, name))
                h.update(f"{os.path.relpath(os.path.join(dirpath, name), root)}|{st.st_mtime_ns}|{st.st_size}\n".encode())
    return h.hexdigest()


# ----------------------------------------------------------------------------- wire format: one JSON line each way


def _send(conn: socket.socket, message: dict[str, Any]) -> None:
    conn.sendall(json.dumps(message).encode() + b"\n")


def _receive(conn: socket.socket) -> dict[str, Any]:
    buf = bytearray()
    while not buf.endswith(b"\n"):
        chunk = conn.recv(65536)
        if not chunk:
            raise ConnectionError("the other side closed the connection")
        buf += chunk
        if len(buf) > MAX_MESSAGE:
            raise ConnectionError("message too long")
    message = json.loads(buf)
    if not isinstance(message, dict):
        raise ValueError("not a JSON object")
    return message


def _owned_socket(path: Path) -> bool:
    """A socket file of this user (a client never talks to another user's server)."""
    try:
        st = path.lstat()
    except OSError:
        return False
    return stat.S_ISSOCK(st.st_mode) and st.st_uid == os.getuid()


def _connect(path: Path) -> socket.socket | None:
    if not _owned_socket(path):
        return None
    conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    conn.settimeout(CONNECT_TIMEOUT_S)
    try:
        conn.connect(str(path))
    except OSError:  # a socket file left by a server that died: run in-process
        conn.close()
        return None
    conn.settimeout(None)  # a translation takes as long as it takes
    return conn


# ----------------------------------------------------------------------------- client


def forward(argv: Sequence[str]) -> int | None:
    """Run ``g2g ARGV`` on a running server: its exit code, or None to run in this process (no server, off, or
    a server with other code)."""
    if not argv or argv[0] not in FORWARDED or os.environ.get("G2G_SERVE", "1") == "0":
        return None
    path = socket_path()
    conn = _connect(path)
    if conn is None:
        return None
    env = {k: v for k, v in os.environ.items() if k.startswith("G2G_")}
    try:
        with conn:
            _send(conn, {"argv": list(argv), "cwd": os.getcwd(), "env": env, "fingerprint": code_fingerprint()})
            reply = _receive(conn)
    except (OSError, ValueError) as err:
        print(f"g2g: the g2g serve process at {path} did not answer ({err}); running in this process", file=sys.stderr)
        return None
    if reply.get("refused"):
        print(f"g2g: {reply['refused']}; running in this process", file=sys.stderr)
        return None
    sys.stdout.write(reply.get("stdout", ""))
    sys.stderr.write(reply.get("stderr", ""))
    return int(reply.get("code", 1))


def stop(path: Path | None = None) -> int:
    """Ask the server at ``path`` to exit; 0 when it said it would, 2 when none listens there."""
    path = path or socket_path()
    conn = _connect(path)
    if conn is None:
        print(f"g2g serve --stop: no g2g serve listening at {path}", file=sys.stderr)
        return 2
    with conn:
        _send(conn, {"stop": True})
        _receive(conn)
    print(f"g2g serve at {path}: stopped")
    return 0


# ----------------------------------------------------------------------------- server


def _warm_up() -> None:
    """Import what a translation uses, so the first forwarded call does not pay for it."""
    import torch  # noqa: F401  # heavy: torch/trimesh in a module that loads without them (the client)
    import trimesh  # noqa: F401  # heavy: as above

    import g2g.method.cli  # noqa: F401  # heavy: as above
    from g2g.hands.model import _pytorch_kinematics  # heavy: as above
    from g2g.method.pretrained import keep_loaded  # heavy: as above

    _pytorch_kinematics()
    keep_loaded(True)


@contextlib.contextmanager
def _request_context(cwd: str, env: dict[str, str]):
    """The client's working directory and G2G_* variables for the length of one call."""
    old_cwd, old_env = os.getcwd(), {k: v for k, v in os.environ.items() if k.startswith("G2G_")}
    os.chdir(cwd)
    for k in old_env:
        os.environ.pop(k)
    os.environ.update({k: v for k, v in env.items() if k.startswith("G2G_")})
    try:
        yield
    finally:
        os.chdir(old_cwd)
        for k in [k for k in os.environ if k.startswith("G2G_")]:
            os.environ.pop(k)
        os.environ.update(old_env)


Command = Callable[[list[str]], int]
"""Runs one command line in this process and returns its exit code (``g2g.cli.main``, handed in by the CLI)."""


def _run(request: dict[str, Any], fingerprint: str, command: Command) -> dict[str, Any]:
    argv, cwd, env = request.get("argv"), request.get("cwd"), request.get("env", {})
    if not (isinstance(argv, list) and argv and all(isinstance(a, str) for a in argv) and argv[0] in FORWARDED):
        return {"refused": f"g2g serve runs only {', '.join(FORWARDED)}"}
    if not (isinstance(cwd, str) and os.path.isdir(cwd)) or not isinstance(env, dict):
        return {"refused": "g2g serve: the request's working directory is not a folder here"}
    if request.get("fingerprint") != fingerprint:
        return {"refused": "the running g2g serve has other g2g code (edited or updated since it started; "
                           "restart it: g2g serve --stop, then g2g serve)"}
    out, err = io.StringIO(), io.StringIO()
    with _request_context(cwd, env), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = command(argv)
        except SystemExit as exc:  # argparse on bad arguments
            code = exc.code if isinstance(exc.code, int) else 2
        except Exception:  # noqa: BLE001 - the client shows it, the server keeps serving
            traceback.print_exc()
            code = 1
    return {"code": code, "stdout": out.getvalue(), "stderr": err.getvalue()}


def serve(command: Command, path: Path | None = None, idle_timeout: float = 900.0) -> int:
    """Run each forwarded call with ``command`` (the CLI's ``main``) until ``idle_timeout`` seconds pass without a
    call, a signal, or ``--stop``; listen at ``path`` (default :func:`socket_path`)."""
    path = path or socket_path()
    if not path.parent.is_dir():
        print(f"g2g serve: {path}: folder {path.parent} does not exist (set G2G_SERVE_SOCKET)", file=sys.stderr)
        return 2
    if len(os.fsencode(path)) > 100:
        print(f"g2g serve: {path}: a Unix socket path must be under 100 bytes (set G2G_SERVE_SOCKET)", file=sys.stderr)
        return 2
    probe = _connect(path)
    if probe is not None:
        probe.close()
        print(f"g2g serve: one is already listening at {path} (g2g serve --stop ends it)", file=sys.stderr)
        return 2
    if path.exists() or path.is_symlink():
        if not _owned_socket(path):
            print(f"g2g serve: {path} exists and is not a socket of this user; remove it or set G2G_SERVE_SOCKET",
                  file=sys.stderr)
            return 2
        path.unlink()  # left by a server that died
    t0 = time.perf_counter()
    _warm_up()
    fingerprint = code_fingerprint()
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    old_umask = os.umask(0o177)
    try:
        sock.bind(str(path))
    finally:
        os.umask(old_umask)
    inode = path.stat().st_ino
    sock.listen(16)
    sock.settimeout(idle_timeout)

    signal.signal(signal.SIGTERM, signal.default_int_handler)  # `kill` ends it as Ctrl-C does
    print(f"g2g serve: listening at {path} (warm in {time.perf_counter() - t0:.1f} s; exits after {idle_timeout:g} s "
          f"idle); g2g translate runs here while it does (G2G_SERVE=0 turns that off)", flush=True)
    calls = 0
    try:
        while True:
            try:
                conn, _ = sock.accept()
            except socket.timeout:
                print(f"g2g serve: {idle_timeout:g} s without a call; exiting after {calls} calls", flush=True)
                break
            with conn:
                try:
                    request = _receive(conn)
                except (OSError, ValueError):
                    continue  # a client that went away or spoke nonsense: next one
                if request.get("stop"):
                    _send(conn, {"stopping": True})
                    print(f"g2g serve: stopped after {calls} calls", flush=True)
                    break
                t = time.perf_counter()
                reply = _run(request, fingerprint, command)
                calls += 1
                with contextlib.suppress(OSError):  # the client was interrupted: its answer is dropped
                    _send(conn, reply)
                print(f"g2g serve: {' '.join(request.get('argv', [])[:1])} exit {reply.get('code', '-')} in "
                      f"{time.perf_counter() - t:.2f} s", flush=True)
    except KeyboardInterrupt:
        print(f"g2g serve: interrupted after {calls} calls", flush=True)
    finally:
        sock.close()
        with contextlib.suppress(OSError):
            if path.stat().st_ino == inode:  # ours, not a newer server's
                path.unlink()
    return 0
