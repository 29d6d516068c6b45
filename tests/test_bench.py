"""g2g bench: the registry, machine info, JSON output, comparison, and the built-in names."""

import json

import pytest

from g2g.bench import BENCHMARKS, benchmark, compare, load_builtin, machine_info, run_benchmark
from g2g.cli import main

BUILTIN = {"costs", "iou6", "physics", "synth", "depth"}


@pytest.fixture
def toy():
    calls = []

    @benchmark("toy_for_test", "a toy benchmark")
    def toy(argv):
        calls.append(list(argv))
        return {"seconds": 0.5 * len(argv), "nested": {"n": [1, 2]}, "label": "x"}

    yield calls
    BENCHMARKS.pop("toy_for_test", None)


def test_builtins_registered_and_nothing_else():
    names = set(load_builtin())
    assert BUILTIN | {"inference", "train_step"} <= names  # P1/P4 (g2g.bench.method) are registered too
    assert all(load_builtin()[n].help for n in names)


def test_machine_info_fields():
    m = machine_info()
    for key in ("date", "cpu", "cores", "gpu", "torch", "g2g", "python"):
        assert key in m
    assert m["cores"] >= 1 and m["date"].endswith("Z")


def test_run_json_and_compare(toy, capsys, tmp_path):
    out = tmp_path / "r.json"
    assert main(["bench", "toy_for_test", "--json", "--out", str(out), "a", "b"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads(out.read_text())
    assert printed["benchmark"] == "toy_for_test" and printed["args"] == ["a", "b"]
    assert printed["results"]["seconds"] == 1.0 and toy == [["a", "b"]]
    assert printed["machine"]["torch"]
    other = run_benchmark("toy_for_test", ["a"])
    rows = {k: (x, y, r) for k, x, y, r in compare(printed, other)}
    assert rows["seconds"] == (1.0, 0.5, 0.5) and rows["nested.n[1]"] == (2.0, 2.0, 1.0)
    assert "label" not in rows  # only numbers are compared
    (tmp_path / "o.json").write_text(json.dumps(other))
    assert main(["bench", "--compare", str(out), str(tmp_path / "o.json")]) == 0
    assert "x0.5" in capsys.readouterr().out


def test_bad_names_and_list(toy, capsys):
    assert main(["bench", "no_such_bench"]) == 2
    assert "no_such_bench" in capsys.readouterr().err
    assert main(["bench", "--list"]) == 0
    listed = {line.split()[0] for line in capsys.readouterr().out.splitlines() if line.strip()}
    assert BUILTIN | {"toy_for_test"} <= listed
    assert main(["bench", "iou6", "--no-such-option"]) == 2  # the benchmark's own parser rejects it


def test_train_step_sizes_and_bad_objects(capsys):
    """The P4 bench at a tiny size: every backbone gives a row with its shares; a batch that --objects does not
    divide is one line of usage error (exit 2), not a traceback."""
    load_builtin()
    res = run_benchmark("train_step", ["--preset", "conf/tiny.toml", "--batch", "4", "--objects", "2", "--repeats", "1",
                                       "--backbones", "uvit", "uvit_shared", "--checkpoint", "0", "1"], quiet=True)
    rows = res["results"]["rows"]
    assert [(r["backbone"], r["checkpoint"]) for r in rows] == [("uvit", False), ("uvit", True),
                                                               ("uvit_shared", False), ("uvit_shared", True)]
    assert all(r["s_per_step"] > 0 and abs(sum(r["shares"].values()) - 1) < 1e-9 for r in rows)
    with pytest.raises(SystemExit) as err:
        run_benchmark("train_step", ["--batch", "8", "--objects", "3"], quiet=True)
    assert err.value.code == 2
    assert "--objects must be a positive divisor of --batch 8" in capsys.readouterr().err


def test_vae_step_times_draw_and_network_apart(capsys):
    """The VAE-step bench at a tiny size: one row per hand with the preset's sizes, the draw and the network step
    timed apart and the parameter count of the very VAE the stage builds; a bad preset is one line (exit 2)."""
    from g2g.config import load_config
    from g2g.experiment import ExperimentConfig
    from g2g.hands import load_hand
    from g2g.models.vae import HandVAE

    load_builtin()
    res = run_benchmark("vae_step", ["--preset", "conf/tiny.toml", "--hands", "allegro", "human", "--batch", "8",
                                     "--points", "64", "--repeats", "1", "--device", "cpu"], quiet=True)
    rows = res["results"]["rows"]
    cfg = load_config(ExperimentConfig, "conf/tiny.toml")
    assert [r["hand"] for r in rows] == ["allegro", "human"]
    for r in rows:
        assert r["batch"] == 8 and r["points"] == 64 and r["precision"] == "fp32"
        assert min(r["draw_s"], r["observe_s"], r["network_step_s"]) > 0 and r["observe_on"] == "cpu"
        n = sum(p.numel() for p in HandVAE(cfg.vae, load_hand(r["hand"])).parameters())
        assert r["params_M"] == round(n / 1e6, 3)
    with pytest.raises(SystemExit) as err:
        run_benchmark("vae_step", ["--preset", "conf/nope.toml"], quiet=True)
    assert err.value.code == 2 and "--preset conf/nope.toml" in capsys.readouterr().err
