"""`g2g serve` (g2g.serve): a forwarded `g2g translate` writes the same grasps as one run in-process; a server with
other code, a dead or foreign socket, and bad arguments fall back or fail in one line; --stop and the idle timeout
end the server and remove its socket; loaded pairs are kept until their files change."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from g2g import serve
from g2g.cli import main
from g2g.method import pretrained as pt
from test_pretrained import _user_mesh_grasps  # tests/ is on sys.path under pytest

REPO = Path(__file__).resolve().parents[1]


def _env(sock: Path, **extra: str) -> dict[str, str]:
    return {**os.environ, "G2G_SERVE_SOCKET": str(sock), "G2G_SERVE": "1", "PYTHONPATH": str(REPO), **extra}


def _start(sock: Path, *args: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "g2g", "serve", *args], env=_env(sock), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    line = proc.stdout.readline()
    assert "listening at" in line, line + proc.stdout.read()
    return proc


def _g2g(sock: Path, *args: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "g2g", *args], env=_env(sock, **env), capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def observation(tmp_path_factory) -> Path:
    """An observation of a user's mesh for the committed human -> allegro pair."""
    if not (Path(pt.__file__).parents[1] / "pretrained" / "index.json").exists():
        pytest.skip("no committed pretrained package")
    tmp = tmp_path_factory.mktemp("serve")
    meshes = _user_mesh_grasps(tmp)
    obs = tmp / "obs.npz"
    assert main(["data", "observe", "--hand", "human", "--grasps", str(tmp / "my_bottle_human.npz"), "--out", str(obs),
                 "--set", "objects.name=mesh_dir", "--set", f"objects.path={json.dumps(str(meshes))}",
                 "--pretrained", "--target", "allegro"]) == 0
    return obs


def test_forwarded_translate_equals_in_process_and_stop_removes_the_socket(observation, tmp_path):
    sock = tmp_path / "s.sock"
    proc = _start(sock, "--idle-timeout", "120")
    try:
        assert sock.is_socket() and (sock.stat().st_mode & 0o777) == 0o600
        translate = ["translate", "--pretrained", "--target", "allegro", "--obs", str(observation), "--seed", "3",
                     "--guidance-steps", "0", "--candidates", "1"]  # the plain sampler: forwarding is the subject
        here = _g2g(sock, *translate, "--out", str(tmp_path / "here.npz"), G2G_SERVE="0")  # in-process
        assert here.returncode == 0, here.stderr
        for name in ("a.npz", "b.npz"):  # relative --out: the client's folder, not the server's
            r = subprocess.run([sys.executable, "-m", "g2g", *translate, "--out", name], env=_env(sock),
                               capture_output=True, text=True, cwd=tmp_path, timeout=300)
            assert r.returncode == 0 and "4 allegro grasps" in r.stdout, r.stderr
        ref = np.load(tmp_path / "here.npz")["g"]
        for name in ("a.npz", "b.npz"):
            assert np.array_equal(np.load(tmp_path / name)["g"], ref)
        bad = _g2g(sock, "translate", "--pretrained", "--target", "allegro", "--obs", str(tmp_path / "none.npz"),
                   "--out", str(tmp_path / "c.npz"))  # the server's one-line error and exit code come back
        assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "none.npz" in bad.stderr, bad.stderr
        assert "Traceback" not in bad.stderr
        stopped = _g2g(sock, "serve", "--stop")
        assert stopped.returncode == 0 and "stopped" in stopped.stdout
        assert proc.wait(timeout=30) == 0
        log = proc.stdout.read()
        assert log.count("translate exit 0") == 2 and "translate exit 2" in log and "stopped after 3 calls" in log
        assert not sock.exists()
    finally:
        proc.kill()


def test_idle_timeout_ends_the_server(tmp_path):
    sock = tmp_path / "s.sock"
    proc = _start(sock, "--idle-timeout", "0.5")
    assert proc.wait(timeout=60) == 0
    assert "without a call; exiting after 0 calls" in proc.stdout.read() and not sock.exists()


def _fake_server(sock: Path, reply: dict) -> threading.Thread:
    """A listener that answers one request with ``reply`` (what a server with other code says)."""
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    srv.bind(str(sock))
    srv.listen(1)

    def answer() -> None:
        conn, _ = srv.accept()
        with conn:
            serve._receive(conn)
            serve._send(conn, reply)
        srv.close()

    t = threading.Thread(target=answer, daemon=True)
    t.start()
    return t


def test_client_falls_back_in_process(tmp_path, monkeypatch, capsys):
    sock = tmp_path / "s.sock"
    monkeypatch.setenv("G2G_SERVE_SOCKET", str(sock))
    monkeypatch.setenv("G2G_SERVE", "1")
    assert serve.forward(["translate", "--obs", "x"]) is None  # no server
    sock.write_text("not a socket")
    assert serve.forward(["translate", "--obs", "x"]) is None  # a plain file: never connected to
    sock.unlink()
    t = _fake_server(sock, {"refused": "the running g2g serve has other g2g code"})
    assert serve.forward(["translate", "--obs", "x"]) is None
    t.join(5)
    assert "other g2g code; running in this process" in capsys.readouterr().err
    assert serve.forward(["list"]) is None  # only translate is forwarded
    monkeypatch.setenv("G2G_SERVE", "0")
    t = _fake_server(tmp_path / "t.sock", {"code": 0})
    monkeypatch.setenv("G2G_SERVE_SOCKET", str(tmp_path / "t.sock"))
    assert serve.forward(["translate"]) is None  # off: the listener is never asked
    assert t.is_alive()


def test_server_refuses_other_code_and_other_commands(tmp_path):
    fp = serve.code_fingerprint()
    assert fp == serve.code_fingerprint()  # stable while nothing changes
    ok = {"argv": ["translate"], "cwd": str(tmp_path), "env": {}, "fingerprint": fp}
    assert "other g2g code" in serve._run({**ok, "fingerprint": "0" * 40}, fp, main)["refused"]
    assert "runs only translate" in serve._run({**ok, "argv": ["train", "vae"]}, fp, main)["refused"]
    assert "not a folder" in serve._run({**ok, "cwd": str(tmp_path / "gone")}, fp, main)["refused"]
    reply = serve._run(ok, fp, main)  # argparse's usage error: exit 2, its message captured, the server alive
    assert reply["code"] == 2 and "--obs" in reply["stderr"] and os.getcwd() != str(tmp_path)


def test_serve_bad_arguments_are_one_line(tmp_path):
    sock = tmp_path / "s.sock"
    sock.write_text("x")
    for args, needle in ((["serve", "--idle-timeout", "-1"], "--idle-timeout must be a positive"),
                         (["serve"], "is not a socket of this user"),
                         (["serve", "--stop"], "no g2g serve listening")):
        r = _g2g(sock, *args)
        assert r.returncode == 2 and needle in r.stderr and r.stderr.count("\n") == 1, (args, r.stderr)
    r = _g2g(tmp_path / "missing" / "s.sock", "serve")
    assert r.returncode == 2 and "does not exist" in r.stderr


def test_kept_pairs_reload_when_their_files_change(tmp_path, monkeypatch):
    root = Path(pt.__file__).parents[1] / "pretrained"
    if not (root / "index.json").exists():
        pytest.skip("no committed pretrained package")
    import shutil

    pkg = tmp_path / "pkg"
    shutil.copytree(root, pkg)
    loads = []
    real = pt._load_parts
    monkeypatch.setattr(pt, "_load_parts", lambda *a: loads.append(1) or real(*a))
    pt.keep_loaded(True)
    try:
        a = pt.load_parts("human", "allegro", pkg)
        assert pt.load_parts("human", "allegro", pkg) is a and len(loads) == 1  # kept
        bridge = pkg / (pt.resolve("human", "allegro", pkg)["bridge"] + ".pt")
        st = bridge.stat()
        os.utime(bridge, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
        assert pt.load_parts("human", "allegro", pkg) is not a and len(loads) == 2  # a rewritten file: loaded again
    finally:
        pt.keep_loaded(False)
    pt.load_parts("human", "allegro", pkg)
    pt.load_parts("human", "allegro", pkg)
    assert len(loads) == 4  # off (the default): every call loads
