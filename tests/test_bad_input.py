"""Every bad input of issue 9 ends in one line naming the file/key/argument, exit 2, nothing lost or misplaced."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from g2g.cli import main
from g2g.config import ConfigError, load_config
from g2g.experiment import ExperimentConfig
from g2g.hands import SPECS_DIR

ROOT = Path(__file__).resolve().parents[1]


def one_line_error(capsys, code: int, want: str, expect_code: int = 2) -> str:
    err = capsys.readouterr().err.strip()
    assert code == expect_code, err
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert want in err, err
    return err


def copy_spec(folder: Path, name: str = "allegro_copy") -> Path:
    """The allegro spec under another name, its URDF path made absolute (a third-party spec file)."""
    text = (SPECS_DIR / "allegro.toml").read_text()
    text = text.replace('name = "allegro"', f'name = "{name}"')
    text = text.replace('urdf = "../urdf/allegro.urdf"', f'urdf = "{(SPECS_DIR.parent / "urdf" / "allegro.urdf")}"')
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


def test_spec_path_hand_writes_inside_the_root_under_its_name(tmp_path):
    from g2g.data.storage import grasp_path, read_manifest
    from g2g.data.synth import synthesize
    from test_data_config import fake_physics, tiny  # tests/ is on sys.path under pytest (no package)

    spec = copy_spec(tmp_path / "specs" / "deep")
    cfg = load_config(ExperimentConfig, None, tiny(**{"data.objects": "['box_000']"}))
    root = tmp_path / "root"
    summary = synthesize(cfg.data, root, [str(spec)], show_progress=False, physics=fake_physics, objects=cfg.objects)
    assert summary["made"][0]["hand"] == "allegro_copy"
    assert grasp_path(root, "allegro_copy", "box_000").exists()
    assert read_manifest(root)["hand_specs"] == {"allegro_copy": str(spec.resolve())}
    written = [p for p in tmp_path.rglob("*.npz")]
    assert all(root in p.parents for p in written), written


def test_objects_show_bad_folder_is_one_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    code = main(["objects", "show", "mesh_dir", "--set", f"objects.path={tmp_path / 'empty'}"])
    one_line_error(capsys, code, "no mesh files")
    code = main(["objects", "show", "mesh_dir", "--set", f"objects.path={tmp_path / 'nope'}"])
    one_line_error(capsys, code, "does not exist")


def test_zero_area_mesh_says_degenerate(tmp_path):
    import trimesh

    from g2g.objects import ObjectSetError, prepare_mesh

    flat = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], faces=[[0, 1, 2], [1, 2, 3]], process=False)
    with pytest.raises(ObjectSetError, match="zero area"):
        prepare_mesh(flat, "flat.obj")


def test_broken_plugin_is_reported_and_skipped(monkeypatch, capsys, tmp_path):
    from g2g import registry
    from g2g.hands import HandSpecError

    class BrokenEntryPoint:
        name, value = "broken_hand", "broken_pkg.hands"

        def load(self):
            raise HandSpecError("broken.toml: unknown link 'nope'")

    monkeypatch.setattr(registry, "_plugins_loaded", False)
    monkeypatch.setattr(registry, "entry_points", lambda group: [BrokenEntryPoint()])
    assert main(["hands", "show", "allegro", "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["name"] == "allegro"
    assert "broken_hand" in captured.err and "skipped" in captured.err and "Traceback" not in captured.err


def test_npy_and_random_bytes_are_one_line(tmp_path, capsys):
    npy = tmp_path / "grasps.npy"
    np.save(npy, np.zeros((3, 25), np.float32))
    junk = tmp_path / "junk.npz"
    junk.write_bytes(os.urandom(256))
    one_line_error(capsys, main(["data", "show", str(npy)]), "expected an .npz")
    err = one_line_error(capsys, main(["data", "show", str(junk)]), "expected an .npz")
    assert "pickle" not in err
    one_line_error(capsys, main(["physics", "test", "--hand", "allegro", "--grasps", str(npy)]), "not an .npz")


def test_empty_grasp_array_is_an_error_not_nan(tmp_path, capsys):
    path = tmp_path / "none.npz"
    np.savez(path, g=np.zeros((0, 25), np.float32), object_id=np.asarray([], dtype="<U8"))
    err = one_line_error(capsys, main(["physics", "test", "--hand", "allegro", "--grasps", str(path)]), "no grasps")
    assert "nan" not in err


def test_mgg_without_labels_is_untested_and_gripper_must_match(tmp_path, capsys):
    from g2g.data.mgg import read_mgg_file
    from g2g.data.storage import DatasetError
    from g2g.hands import load_hand

    hand = load_hand("allegro")
    pose = [[0, 0, 0.1, 1, 0, 0, 0]] * 2
    path = tmp_path / "allegro-mug.json"
    path.write_text(json.dumps({"gripper": "allegro", "object_id": "mug", "pose": pose, "dofs": [[0.0] * 16] * 2}))
    rs = read_mgg_file(path, hand)
    assert not rs.success.any() and rs.meta["label_version"] == 0
    assert main(["data", "show", str(path)]) == 0
    out = capsys.readouterr().out
    info = json.loads(out)  # strict JSON: NaN would not parse with allow_nan... check the text too
    assert "NaN" not in out and info["untested"] is True and info["success_rate"] is None
    other = tmp_path / "shadow-mug.json"
    other.write_text(path.read_text().replace('"allegro"', '"shadow"'))
    with pytest.raises(DatasetError, match="gripper"):
        read_mgg_file(other, hand)


@pytest.mark.parametrize("override, key", [("data.candidates=-5", "candidates"), ("physics.threshold=nan", "threshold"),
                                           ("data.physics={workers=2}", "physics"), ("loader.batch_size=0", "batch_size")])
def test_out_of_range_config_fails_at_load(override, key, capsys):
    with pytest.raises(ConfigError, match=key):
        load_config(ExperimentConfig, None, [override])
    one_line_error(capsys, main(["config", "--set", override]), key)


def test_ctrl_c_is_one_line_exit_130(monkeypatch, capsys):
    import g2g.cli as cli

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "cmd_list", interrupted)
    one_line_error(capsys, cli.main(["list"]), "interrupted", expect_code=130)


def test_train_with_a_missing_config_is_one_line(capsys, tmp_path):
    code = main(["train", "vae", "--config", str(tmp_path / "x.toml"), "--set", "seed=1"])
    err = capsys.readouterr().err
    assert code == 2 and "config file not found" in err and "x.toml" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_atomic_writer_keeps_the_umask(tmp_path):
    from g2g.atomic import atomic_write_text

    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        os.umask(0o077)
        atomic_write_text(tmp_path / "b.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "b.txt").stat().st_mode & 0o777 == 0o600


def _kill_parent_and_check_children(parent: subprocess.Popen, children: list[int]) -> None:
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    for child in children:
        for _ in range(100):  # 10 s: SIGTERM at once, or the watch thread within ~1 s on a loaded machine
            try:
                os.kill(child, 0)
            except ProcessLookupError:
                break
            # a zombie (exited, not yet reaped by init) counts as gone
            stat = Path(f"/proc/{child}/stat")
            if stat.exists() and stat.read_text().split()[2] == "Z":
                break
            time.sleep(0.1)
        else:
            os.kill(child, signal.SIGKILL)
            pytest.fail(f"worker {child} outlived its SIGKILLed parent")


def test_workers_die_with_their_parent(tmp_path):
    """A parent with a spawned worker (synthesis's initializer) is SIGKILLed; the worker must exit too."""
    script = tmp_path / "parent.py"
    script.write_text(textwrap.dedent(f"""
        import multiprocessing as mp, sys, time
        sys.path.insert(0, {str(ROOT)!r})
        from g2g.runtime import die_with_parent

        def sleeper():
            die_with_parent()
            time.sleep(60)

        if __name__ == "__main__":
            p = mp.get_context("spawn").Process(target=sleeper)
            p.start()
            print(p.pid, flush=True)
            time.sleep(60)
    """))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    time.sleep(1.0)  # let the child reach die_with_parent
    _kill_parent_and_check_children(parent, [child])


def test_physics_pool_workers_die_with_their_parent(tmp_path):
    """The physics test's worker pool (start_pool) outlived a killed parent before; now it exits with it."""
    script = tmp_path / "parent.py"
    script.write_text(textwrap.dedent(f"""
        import os, sys, time
        sys.path.insert(0, {str(ROOT)!r})
        from g2g.physics import runner

        if __name__ == "__main__":
            runner.start_pool(2)
            print(" ".join(str(p) for p in runner._POOL._processes), flush=True)
            time.sleep(60)
    """))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    children = [int(p) for p in parent.stdout.readline().split()]
    assert len(children) == 2
    _kill_parent_and_check_children(parent, children)


def test_mesh_folder_skips_bad_and_duplicate_files_with_a_report(tmp_path, capsys):
    import trimesh

    from g2g.objects import load_object_set

    folder = tmp_path / "meshes"
    folder.mkdir()
    trimesh.creation.box(extents=(0.05, 0.04, 0.03)).export(folder / "crate.obj")
    (folder / "crate_copy.obj").write_bytes((folder / "crate.obj").read_bytes())
    trimesh.creation.icosphere(radius=0.03).export(folder / "ball.stl")
    (folder / "broken.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")  # zero area
    objects = load_object_set("mesh_dir", path=str(folder))
    assert sorted(objects.ids()) == ["ball", "crate"]
    status = {Path(r["file"]).name: r["status"] for r in objects.report}
    assert status == {"crate.obj": "ok", "crate_copy.obj": "skipped", "ball.stl": "ok", "broken.obj": "skipped"}
    assert "byte-identical" in next(r["detail"] for r in objects.report if r["file"].endswith("crate_copy.obj"))
    assert main(["objects", "show", "mesh_dir", "--set", f"objects.path={folder}"]) == 0
    err = capsys.readouterr().err
    assert "skipped" in err and "zero area" in err


def test_config_explain_follows_config_and_set(capsys, tmp_path):
    assert main(["config", "--explain", "--set", "objects.name=mesh_dir"]) == 0
    out = capsys.readouterr().out
    assert "objects.path" in out and "objects.count" not in out
    conf = tmp_path / "mine.toml"
    conf.write_text('[objects]\nname = "mesh_dir"\npath = "my_meshes"\n')
    assert main(["config", "--explain", "--config", str(conf)]) == 0
    out = capsys.readouterr().out
    assert "objects.path = 'my_meshes'" in out and "objects.remesh_resolution" in out and "objects.count" not in out


def test_sapien_libvulkan_warning_is_silenced():
    """SAPIEN warns at import that it falls back to its own libvulkan; g2g never renders, so it hides that."""
    pytest.importorskip("sapien")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    bare = subprocess.run([sys.executable, "-W", "default", "-c", "import sapien"], capture_output=True, text=True,
                          env=env, timeout=120)
    if "libvulkan" not in bare.stderr:
        pytest.skip("this machine has a system libvulkan: SAPIEN does not warn")
    ours = subprocess.run([sys.executable, "-W", "default", "-c", "import g2g, g2g.physics.sim, sapien"],
                          capture_output=True, text=True, env=env, timeout=120)
    assert ours.returncode == 0 and "libvulkan" not in ours.stderr, ours.stderr


def test_worker_whose_parent_died_while_it_started_exits():
    """A worker told its parent's pid exits at once when its parent is already another process (the parent died
    while the worker was starting: without the pid it would take init for its parent and live on)."""
    code = f"import sys; sys.path.insert(0, {str(ROOT)!r}); from g2g.runtime import die_with_parent; " \
           "die_with_parent(2 ** 22 + 12345); print('alive')"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 1 and "alive" not in done.stdout
    code_ok = code.replace("2 ** 22 + 12345", "__import__('os').getppid()")
    done = subprocess.run([sys.executable, "-c", code_ok], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "alive" in done.stdout
