"""The standing bad-file matrix (issue 33): every subcommand that reads a file, against a corpus of bad files
(empty, truncated, binary, not UTF-8, a folder, unreadable, wrong hand, wrong shape, NaN). Each cell must end
in exit 2 with one line on stderr and no traceback, and leave every file already there as it was.

In-process calls of ``g2g.cli.main``: the whole matrix takes seconds. A cell that does not apply (NaN grasps
are judged, not refused: the physics test records them invalid) is left out with its reason in ``SKIP``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from g2g.cli import main

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "g2g" / "hands" / "specs"
KINDS = ("empty", "truncated", "binary", "not_utf8", "folder", "unreadable", "wrong_hand", "wrong_shape", "nan")
OBJ = ["--set", "objects.count=16"]


# ----------------------------------------------------------------------------- valid files of each type


def _grasps(path: Path, hand: str = "human", cols: int = 29, value: float = 0.0) -> Path:
    from g2g.data.storage import GraspRecordSet, save_grasps

    g = np.full((4, cols), value, np.float32)
    if np.isfinite(value) and cols >= 9:
        g[:, 3] = g[:, 7] = 1.0  # identity rotation
    save_grasps(path, GraspRecordSet(hand=hand, object_id="box_000", g=g, success=np.ones(4, bool)))
    return path


def _obs(path: Path, hand: str = "human", n_h: int | None = None, value: float = 0.0) -> Path:
    from g2g.method.pretrained import pretrained_config

    ocfg = pretrained_config("human", "allegro").loader.observation
    np.savez(path, hand_points=np.full((2, n_h or ocfg.hand_points, 3), value, np.float32),
             object_points=np.zeros((ocfg.object_points, 3), np.float32), source_hand=np.array(hand),
             object_id=np.array("box_000"))
    return path


def _translations(path: Path, hand: str = "allegro", cols: int = 25, value: float = 0.0) -> Path:
    """What `g2g translate --out` writes."""
    g = np.full((2, 2, cols), value, np.float32)
    src = np.zeros((2, 29), np.float32)
    src[:, 3] = src[:, 7] = 1.0
    if cols >= 9 and np.isfinite(value):
        g[..., 3] = g[..., 7] = 1.0
    np.savez(path, g=g, hand=np.array(hand), source_hand=np.array("human"), object_id=np.array("box_000"),
             seconds=np.array(0.1), source_g=src)
    return path


def _spec(path: Path, text: str | None = None) -> Path:
    text = text if text is not None else (SPECS / "allegro.toml").read_text()
    urdf = SPECS.parent / "urdf" / "allegro.urdf"
    path.write_text(text.replace('name = "allegro"', 'name = "allegro_m"').replace('"../urdf/allegro.urdf"', f'"{urdf}"'))
    return path


def _nan_spec(path: Path) -> Path:
    text = (SPECS / "allegro.toml").read_text()
    i = text.index("offset = [") + len("offset = [")
    return _spec(path, text[:i] + "nan, " + text[text.index(",", i) + 1:])


CONFIG = 'seed = 0\n[bridge]\nsigma = 0.1\n'
SWEEP = '[base]\npreset = "conf/tiny.toml"\n[[rows]]\nname = "a"\nset = { method = "baseline", baseline.name = "naive" }\n'

#: file type -> (suffix, valid-file writer, {kind: writer of that bad file} for the type-specific kinds)
TYPES = {
    "config": (".toml", lambda p: p.write_text(CONFIG), {
        "wrong_hand": lambda p: p.write_text('[target_hand]\nname = "robo"\n'),
        "wrong_shape": lambda p: p.write_text('[vae]\nencoder_hidden = "wide"\n'),
        "nan": lambda p: p.write_text('[bridge]\nsigma = nan\n')}),
    "spec": (".toml", _spec, {
        "wrong_hand": lambda p: _spec(p, (SPECS / "allegro.toml").read_text().replace("allegro.urdf", "shadow.urdf")),
        "wrong_shape": lambda p: _spec(p, (SPECS / "allegro.toml").read_text().replace("offset = [", "offset = [1, ", 1)),
        "nan": _nan_spec}),
    "grasps": (".npz", _grasps, {
        "wrong_hand": lambda p: _grasps(p, "allegro", 29),  # allegro named, human's columns
        "wrong_shape": lambda p: _grasps(p, "human", 7),
        "nan": lambda p: _grasps(p, value=np.nan)}),
    "obs": (".npz", _obs, {
        "wrong_hand": lambda p: _obs(p, "shadow"),
        "wrong_shape": lambda p: _obs(p, n_h=5),
        "nan": lambda p: _obs(p, value=np.nan)}),
    "translations": (".npz", _translations, {
        "wrong_hand": lambda p: _translations(p, "shadow", 25),
        "wrong_shape": lambda p: _translations(p, "allegro", 7),
        "nan": lambda p: _translations(p, value=np.nan)}),
    "rrd": (".rrd", lambda p: p.write_bytes(b"RRF2" + bytes(64)), {}),
    "sweep": (".toml", lambda p: p.write_text(SWEEP), {
        "wrong_hand": lambda p: p.write_text(SWEEP.replace('method = "baseline"', 'target_hand.name = "robo", method = "baseline"')),
        "wrong_shape": lambda p: p.write_text('rows = "a"\n'),
        "nan": lambda p: p.write_text(SWEEP.replace('method = "baseline"', 'bridge.sigma = nan, method = "baseline"'))}),
}

#: command -> (file type, argv with {F} for the bad file and {T} for the test folder)
COMMANDS = {
    "config": ("config", ["config", "-c", "{F}"]),
    "train": ("config", ["train", "vae", "-c", "{F}", "--set", "output_dir='{T}/run'"]),
    "objects-show": ("config", ["objects", "show", "-c", "{F}"]),
    "hands-show": ("spec", ["hands", "show", "{F}"]),
    "hands-check": ("spec", ["hands", "check", "{F}"]),
    "data-show": ("grasps", ["data", "show", "{F}"]),
    "data-observe": ("grasps", ["data", "observe", "--hand", "human", "--grasps", "{F}", "--out", "{T}/o.npz", *OBJ]),
    "physics-test": ("grasps", ["physics", "test", "--hand", "human", "--grasps", "{F}", "--out", "{T}/r.jsonl", *OBJ]),
    "eval-pair": ("grasps", ["eval", "--grasps", "{T}/valid-tr.npz", "--source-grasps", "{F}", "--out", "{T}/e", *OBJ]),
    "translate": ("obs", ["translate", "--pretrained", "--source", "human", "--target", "allegro", "--obs", "{F}",
                          "--out", "{T}/t.npz", "--device", "cpu"]),
    "eval": ("translations", ["eval", "--grasps", "{F}", "--out", "{T}/e", *OBJ]),
    "refine": ("translations", ["refine", "{F}", "--out", "{T}/ref", "--steps", "1", *OBJ]),
    "view": ("translations", ["view", "{F}", "--out", "{T}/v.rrd", "--log-only"]),
    "physics-test-tr": ("translations", ["physics", "test", "--hand", "allegro", "--grasps", "{F}", "--out", "{T}/r.jsonl", *OBJ]),
    "view-rrd": ("rrd", ["view", "{F}", "--log-only"]),
    "sweep": ("sweep", ["sweep", "{F}", "--dry-run", "--out", "{T}/runs"]),
    "report": ("sweep", ["report", "{F}", "--out", "{T}/rep", "--root", "{T}/runs"]),
    "judges": ("sweep", ["judges", "{F}", "--engine", "mujoco", "--out", "{T}/runs"]),
}

SKIP = {
    ("config", "empty"): "an empty config is the defaults",
    ("train", "empty"): "an empty config is the defaults (it would train)",
    ("objects-show", "empty"): "an empty config is the defaults",
    ("physics-test", "nan"): "NaN grasps are judged: recorded invalid (issue 9)",
    ("physics-test-tr", "nan"): "NaN grasps are judged: recorded invalid (issue 9)",
    ("eval", "nan"): "NaN grasps are judged: recorded invalid (issue 9)",
    ("eval-pair", "nan"): "NaN source grasps are scored as they are",
    ("refine", "nan"): "NaN grasps are refined to NaN and judged invalid later",
    ("view", "nan"): "a NaN grasp is drawn as nothing",
    ("data-show", "nan"): "data show reports what the file holds, NaN rows included",
    ("report", "wrong_hand"): "report reads metrics, not hands: a sweep that was never run has no table",
    ("report", "nan"): "report reads metrics, not configs",
    ("sweep", "empty"): None,  # kept: an empty sweep has no rows
}
for _cmd, (_type, _) in COMMANDS.items():
    if _type == "rrd":
        for _kind in ("truncated", "wrong_hand", "wrong_shape", "nan"):
            SKIP[(_cmd, _kind)] = "a recording has no hand or shape; its frames are read by the viewer"
SKIP = {k: v for k, v in SKIP.items() if v}


def make_bad(folder: Path, ftype: str, kind: str) -> Path:
    suffix, valid, special = TYPES[ftype]
    path = folder / f"bad-{kind}{suffix}"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "truncated":
        valid(path)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif kind == "binary":
        path.write_bytes(bytes(range(256)) * 4)
    elif kind == "not_utf8":
        path.write_bytes("# caf\xe9\nseed = 1\n".encode("latin-1"))
    elif kind == "folder":
        path.mkdir()
    elif kind == "unreadable":
        valid(path)
        path.chmod(0)
        try:
            path.read_bytes()
        except OSError:
            return path
        path.unlink()  # root reads anything: a file whose every read fails instead
        os.symlink("/proc/self/mem", path)
    else:
        special[kind](path)
    return path


def snapshot(folder: Path) -> dict[str, object]:
    out: dict[str, object] = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        if p.is_symlink() or not p.is_file():
            out[rel] = "link" if p.is_symlink() else "dir"
            continue
        try:
            out[rel] = (p.read_bytes(), p.stat().st_mtime_ns)
        except OSError:
            out[rel] = ("unreadable", p.stat().st_mtime_ns)
    return out


CELLS = [pytest.param(cmd, kind, id=f"{cmd}-{kind}", marks=pytest.mark.skip(reason=SKIP[(cmd, kind)]))
         if (cmd, kind) in SKIP else pytest.param(cmd, kind, id=f"{cmd}-{kind}")
         for cmd in COMMANDS for kind in KINDS]


_HANDS: dict[tuple, object] = {}


@pytest.fixture(autouse=True)
def _built_hands_once(monkeypatch):
    """The registered hands are built once for the whole matrix (a command builds the same model each time; the
    0.3-0.6 s of building it is not what a cell tests)."""
    import g2g.hands as hands

    real = hands.load_hand

    def cached(name, device="cpu", dtype=None, config=None):
        if config is not None or str(name).endswith(".toml"):
            return real(name, device=device, config=config, **({"dtype": dtype} if dtype is not None else {}))
        key = (str(name), str(device), str(dtype))
        if key not in _HANDS:
            _HANDS[key] = real(name, device=device, **({"dtype": dtype} if dtype is not None else {}))
        return _HANDS[key]

    monkeypatch.setattr(hands, "load_hand", cached)


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)  # sweep presets are named from the project root
    _translations(tmp_path / "valid-tr.npz")
    yield
    for p in tmp_path.rglob("*"):  # let pytest remove what was made unreadable
        if not p.is_symlink():
            p.chmod(0o755 if p.is_dir() else 0o644)


@pytest.mark.parametrize("cmd, kind", CELLS)
def test_bad_file(cmd, kind, tmp_path, capsys):
    ftype, argv = COMMANDS[cmd]
    bad = make_bad(tmp_path, ftype, kind)
    before = snapshot(tmp_path)
    argv = [a.replace("{F}", str(bad)).replace("{T}", str(tmp_path)) for a in argv]
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, f"exit {code}: {err}"
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert snapshot(tmp_path) == before
