"""Sweep files, the stage graph and the runner, with fake stage functions that count their calls."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from g2g.experiments.runner import format_plan, plan_sweep, run_sweep
from g2g.experiments.stages import SPECS, run_graph
from g2g.experiments.sweep import SweepError, parse_sweep, validate_sweep
from g2g.experiment import ExperimentConfig

ROOT = Path(__file__).resolve().parent.parent

SWEEP = """
title = "fake"
metrics = ["success_rate"]

[base]
set = { bridge.cost.name = "contact", eval.source_grasps = 3 }

[columns.HA]
label = "H→A"
set = { source_hand.name = "human", target_hand.name = "allegro" }

[columns.HS]
label = "H→S"
set = { source_hand.name = "human", target_hand.name = "shadow" }

[[rows]]
name = "sigma"
label = "σ={bridge.sigma}"
grid = { bridge.sigma = [0.01, 0.1] }

[[rows]]
name = "k8"
label = "K=8"
set = { eval.samples_per_grasp = 8 }   # only translate/eval change: the fit is reused

[smoke]
rows = ["k8"]
columns = ["HA"]
set = ["eval.max_objects=1"]
"""


def write(tmp: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp / name
    p.write_text(textwrap.dedent(text))
    return p


def _sleep_like_a_trainer(seconds: float, stopped: Path | None = None) -> None:
    """Sleep; SIGINT/SIGTERM ask to stop (repeats ignored), and stopping takes 2 s (a checkpoint being written),
    after which the file ``stopped`` is written."""
    stop = []
    previous = {sig: signal.signal(sig, lambda *_: stop.append(1)) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        t0 = time.time()
        while not stop and time.time() - t0 < seconds:
            time.sleep(0.05)
        if stop:
            time.sleep(2.0)
            if stopped is not None:
                stopped.write_text("checkpointed")
            raise RuntimeError("interrupted")
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def fake_stages(log: Path, sleep_kind: str = "", sleep: float = 0.0, graceful: bool = False) -> dict:
    """A stage table whose functions append 'kind hash' to ``log`` (works across forked workers); ``sleep_kind``
    stages sleep first (``graceful``: stopping on a signal the way a training stage does)."""
    def make(kind: str):
        def fn(cfg, stage_dir, inputs):
            if kind == sleep_kind:
                (stage_dir / "pid.tmp").write_text(str(os.getpid()))
                (stage_dir / "pid.tmp").replace(stage_dir / "pid")  # atomic: a test never reads it empty
                _sleep_like_a_trainer(sleep, Path(stage_dir) / "stopped") if graceful else time.sleep(sleep)
            with open(log, "a") as fh:
                fh.write(f"{kind} {inputs['stage']['hash']}\n")
            out = {"kind": kind, "inputs": sorted(k for k in inputs if k != "stage")}
            if kind == "eval":
                out["metrics"] = {"success_rate": {"name": "success_rate", "value": 50.0 + cfg.bridge.sigma, "unit": "%"}}
            return out
        return fn
    return {k: make(k) for k in SPECS}


def calls(log: Path) -> list[str]:
    return log.read_text().split() [::2] if log.exists() else []


# ----------------------------------------------------------------------------- parsing


def test_rows_columns_grid_and_smoke(tmp_path: Path) -> None:
    s = parse_sweep(write(tmp_path, SWEEP))
    assert [r for r, _ in s.rows] == ["sigma-0.01", "sigma-0.1", "k8"]
    assert [r.name for r in s.runs] == ["sigma-0.01.HA", "sigma-0.1.HA", "k8.HA", "sigma-0.01.HS", "sigma-0.1.HS", "k8.HS"]
    assert s.runs[0].row_label == "σ=0.01" and s.runs[0].column_label == "H→A"
    assert s.mean_column  # two columns
    sm = parse_sweep(write(tmp_path, SWEEP), smoke=True)
    assert [r.name for r in sm.runs] == ["k8.HA"] and sm.runs[0].overrides[-1] == "eval.max_objects=1"
    cfgs = validate_sweep(tmp_path / "s.toml")
    assert [c.bridge.sigma for _, c in cfgs][:2] == [0.01, 0.1]
    assert cfgs[3][1].target_hand.name == "shadow" and cfgs[2][1].eval.samples_per_grasp == 8
    assert s.only(["HS"]) == s.runs[3:] and [r.name for r in s.only(["k8"])] == ["k8.HA", "k8.HS"]
    with pytest.raises(SweepError, match="--only 'nope'"):
        s.only(["nope"])


def test_refined_rows_are_each_rows_twin_with_refinement_on(tmp_path: Path) -> None:
    """`refined = { steps = N }`: every (expanded) row again, named "<row>-refined", with refine.steps = N and
    nothing else changed; `rows` picks a subset; a bad table is one SweepError naming the key."""
    s = parse_sweep(write(tmp_path, 'refined = { steps = 30, rows = ["sigma-0.1", "k8"] }\n' + SWEEP))
    assert [r for r, _ in s.rows] == ["sigma-0.01", "sigma-0.1", "k8", "sigma-0.1-refined", "k8-refined"]
    cfgs = dict((r.name, c) for r, c in validate_sweep_runs(s))
    twin, plain = cfgs["k8-refined.HS"], cfgs["k8.HS"]
    assert twin.refine.steps == 30 and plain.refine.steps == 0 and twin.eval.samples_per_grasp == 8
    assert twin.bridge.sigma == plain.bridge.sigma and twin.target_hand.name == plain.target_hand.name == "shadow"
    assert dict(s.rows)["k8-refined"] == dict(s.rows)["k8"] + " + refinement"
    for bad, match in (("refined = { steps = 0 }", "'steps' must be an integer >= 1"),
                       ('refined = { steps = 5, rows = ["nope"] }', "'rows': \\['nope'\\] not among the rows"),
                       ("refined = { steps = 5, every = true }", "every")):
        with pytest.raises(SweepError, match=match):
            parse_sweep(write(tmp_path, bad + "\n" + SWEEP))


def test_guided_rows_are_the_named_bridge_rows_twins_with_guidance_on(tmp_path: Path) -> None:
    """`guided = { steps = K, rows = [...] }`: the named rows again as "<row>-guided" with guidance.steps = K and
    nothing else changed, beside the refined twins of the plain rows only; `rows` is required; a guided row whose
    method is not the bridge is refused when the sweep is validated, before any stage runs."""
    text = 'refined = { steps = 30, rows = ["k8"] }\nguided = { steps = 20, rows = ["k8"] }\n' + SWEEP
    s = parse_sweep(write(tmp_path, text))
    assert [r for r, _ in s.rows] == ["sigma-0.01", "sigma-0.1", "k8", "k8-refined", "k8-guided"]
    cfgs = dict((r.name, c) for r, c in validate_sweep_runs(s))
    twin, plain = cfgs["k8-guided.HA"], cfgs["k8.HA"]
    assert twin.guidance.steps == 20 and plain.guidance.steps == 0 and twin.refine.steps == 0
    assert twin.eval.samples_per_grasp == 8 and twin.bridge.cost.name == plain.bridge.cost.name == "contact"
    assert dict(s.rows)["k8-guided"] == dict(s.rows)["k8"] + " + guidance"
    for bad, match in (("guided = { steps = 5 }", "key 'rows' missing"),
                       ('guided = { steps = 0, rows = ["k8"] }', "'steps' must be an integer >= 1 \\(guided"),
                       ('guided = { steps = 5, rows = ["nope"] }', "'rows': \\['nope'\\] not among the rows")):
        with pytest.raises(SweepError, match=match):
            parse_sweep(write(tmp_path, bad + "\n" + SWEEP))
    baseline = SWEEP.replace('set = { eval.samples_per_grasp = 8 }', 'set = { method = "baseline", baseline.name = "rfp" }')
    s = parse_sweep(write(tmp_path, 'guided = { steps = 5, rows = ["k8"] }\n' + baseline))
    with pytest.raises(SweepError, match="run 'k8-guided.HA': guidance.steps = 5 guides the bridge's sampler; "
                                         "method is 'baseline'"):
        validate_sweep_runs(s)


def test_cli_preset_and_set_replace_the_base_and_go_last(tmp_path: Path) -> None:
    """`g2g sweep FILE --preset P --set K=V`: the same table at another scale (conf/cpu.toml)."""
    preset = tmp_path / "small.toml"
    preset.write_text("[bridge]\nsigma = 0.5\n[eval]\nsamples_per_grasp = 3\n")
    s = parse_sweep(write(tmp_path, SWEEP), base_preset=preset, extra=["eval.max_objects=2"])
    assert all(r.preset == preset and r.overrides[-1] == "eval.max_objects=2" for r in s.runs)
    cfgs = dict((r.name, c) for r, c in [(r, c) for r, c in validate_sweep_runs(s)])
    assert cfgs["k8.HA"].eval.samples_per_grasp == 8  # the row's own override still wins over the preset
    assert cfgs["sigma-0.1.HA"].eval.samples_per_grasp == 3 and cfgs["sigma-0.1.HA"].eval.max_objects == 2
    with pytest.raises(SweepError, match="--preset: file not found"):
        parse_sweep(tmp_path / "s.toml", base_preset=tmp_path / "nope.toml")
    with pytest.raises(SweepError, match="--set 'eval': expected KEY=VALUE"):
        parse_sweep(tmp_path / "s.toml", extra=["eval"])


def validate_sweep_runs(sweep):
    from g2g.experiments.sweep import resolve_run

    return [(r, resolve_run(r, sweep.path)) for r in sweep.runs]


@pytest.mark.parametrize("text, match", [
    ("[[rows]]\nname = 'a'\nsett = {seed = 1}\n", r"s\.toml \[\[rows\]\] entry 0 \(a\): unknown key 'sett'"),
    ("[[rows]]\nname = 'a b'\n", r"entry 0: key 'name' = 'a b'"),
    ("[[rows]]\nname = 'a'\ngrid = { seed = 3 }\n", r"entry 0 \(a\): grid key 'seed': expected a non-empty list"),
    ("title = 1\n[[rows]]\nname = 'a'\n", r"s\.toml: key 'title' must be a str"),
    ("[base]\npreset = 'nope.toml'\n[[rows]]\nname = 'a'\n", r"\[base\]: key 'preset': file not found"),
    ("[[rows]]\nname = 'a'\n[[rows]]\nname = 'a'\n", "row name 'a' used twice"),
    ("rows = [\n", r"cannot parse .*s\.toml"),
    ("[columns.HA]\nset = 3\n[[rows]]\nname = 'a'\n", r"\[columns\.HA\]: 'set' must be a table"),
])
def test_malformed_files_name_file_entry_and_key(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(SweepError, match=match):
        parse_sweep(write(tmp_path, text))


def test_unknown_config_key_names_the_run_and_key(tmp_path: Path) -> None:
    p = write(tmp_path, "[[rows]]\nname = 'ok'\n[[rows]]\nname = 'bad'\nset = { bridge.sigmaa = 1.0 }\n")
    with pytest.raises(SweepError) as err:
        validate_sweep(p)
    msg = str(err.value)
    assert "s.toml" in msg and "'bad'" in msg and "sigmaa" in msg and "\n" not in msg
    with pytest.raises(SweepError, match="wrong type for 'sigma'"):
        validate_sweep(write(tmp_path, "[[rows]]\nname = 'x'\nset = ['bridge.sigma=\"big\"']\n"))


def test_cli_malformed_sweep_is_one_line_exit_2(tmp_path: Path) -> None:
    p = write(tmp_path, "[[rows]]\nname = 'a'\nset = { seeed = 1 }\n")
    proc = subprocess.run([sys.executable, "-m", "g2g", "sweep", str(p), "--dry-run"], capture_output=True, text=True,
                          cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "seeed" in proc.stderr and "'a'" in proc.stderr


# ----------------------------------------------------------------------------- stage graph


def test_hashes_share_what_is_equal() -> None:
    def cfg(*sets: str) -> ExperimentConfig:
        from g2g.config import load_config
        return load_config(ExperimentConfig, None, list(sets))

    a = {n.label: n for n in run_graph(cfg("bridge.sigma=0.1"))}
    b = {n.label: n for n in run_graph(cfg("bridge.sigma=0.01"))}
    c = {n.label: n for n in run_graph(cfg("eval.samples_per_grasp=8"))}
    d = {n.label: n for n in run_graph(cfg("target_hand.name=shadow"))}
    assert [n for n in a] == ["data_source", "data_target", "vae_source", "vae_target", "object_encoder", "fit",
                              "translate", "eval", "oracle"]
    assert a["vae_source"].id == b["vae_source"].id and a["fit"].id != b["fit"].id
    assert a["fit"].id == c["fit"].id and a["translate"].id != c["translate"].id and a["eval"].id != c["eval"].id
    assert a["data_source"].id == d["data_source"].id and a["data_target"].id != d["data_target"].id
    # the same hand as source in one run and target in another is one data stage
    e = {n.label: n for n in run_graph(cfg("source_hand.name=allegro", "target_hand.name=human"))}
    assert e["data_source"].id == a["data_target"].id and e["vae_target"].id == a["vae_source"].id
    # worker counts do not change results
    assert {n.label: n.id for n in run_graph(cfg("physics.workers=7"))} == {k: v.id for k, v in a.items()}
    # fields added later hash as before they existed at their neutral value (declared on the field: g2g.relevance), and count otherwise
    from g2g.experiments.stages import SPECS as specs, config_view, stage_hash
    from g2g.config import to_dict
    tree = to_dict(cfg())
    old_tree = dict(tree, physics={k: v for k, v in tree["physics"].items() if not k.startswith("ensemble")})
    assert stage_hash("eval", config_view(tree, specs["eval"]), {}) == stage_hash("eval", config_view(old_tree, specs["eval"]), {})
    ids = lambda *s: {n.label: n.id for n in run_graph(cfg(*s))}  # noqa: E731
    assert ids("physics.ensemble_jitter=0.001") == ids()
    assert ids("physics.ensemble=3")["eval"] != ids()["eval"]
    assert ids("physics.ensemble=3", "physics.ensemble_jitter=0.001")["eval"] != ids("physics.ensemble=3")["eval"]
    # activation checkpointing changes memory and time, never results
    assert cfg().bridge.backbone.name == "uvit"
    assert ids("bridge.backbone.checkpoint=true") == ids()
    assert ids("bridge.backbone.depth=4")["fit"] != ids()["fit"]
    vae_only = run_graph(cfg(), target="vae_eval")
    assert [n.kind for n in vae_only] == ["data", "vae", "vae_eval"]


def test_stage_ids_of_a_stored_row_are_pinned() -> None:
    """Table 1's pose row at CPU scale keeps the stage ids its stored stages have (runs/cpu-default, the
    documented reproductions): a config field added without its neutral value (g2g.relevance) orphans every
    stage store (as data.require_unanimous did). A change that alters results on purpose updates the pins."""
    sweep = parse_sweep(ROOT / "sweeps" / "table1.toml", base_preset=ROOT / "conf" / "cpu.toml")
    from g2g.experiments.sweep import resolve_run

    run = next(r for r in sweep.runs if r.name == "ours-pose.HA")
    ids = {n.label: n.id for n in run_graph(resolve_run(run, sweep.path))}
    assert ids == {
        "data_source": "data-f00a1961dc897100", "data_target": "data-da894b017ecbacc3",
        "vae_source": "vae-b24af2de1d5eba5c", "vae_target": "vae-4b747f83098b22ed",
        "object_encoder": "object_encoder-88e7e74295ff609d", "fit": "fit_bridge-062fa1f7bb838074",
        "translate": "translate-6a54d8b66e7ed8b3", "eval": "eval-16089e7a97402552", "oracle": "oracle-d5d839a2ba98dc73",
    }
    # a new behaviour is hashed: the cosine schedule trains other VAEs
    cos = resolve_run(run, sweep.path)
    cos.train.vae.lr_schedule = "cosine"
    cos_ids = {n.label: n.id for n in run_graph(cos)}
    assert cos_ids["vae_target"] != ids["vae_target"] and cos_ids["data_target"] == ids["data_target"]
    # test-time refinement changes the translations (and what is judged), nothing trained
    ref = resolve_run(run, sweep.path)
    ref.refine.steps = 30
    ref_ids = {n.label: n.id for n in run_graph(ref)}
    changed = {k for k in ids if ref_ids[k] != ids[k]}
    assert changed == {"translate", "eval"}
    # torch.compile trains the same models to float tolerance: compiled and eager runs share every stage
    comp = resolve_run(run, sweep.path)
    for section in (comp.train.vae, comp.train.objects, comp.train.bridge, comp.train.diffusion):
        section.compile = True
    assert {n.label: n.id for n in run_graph(comp)} == ids


# ----------------------------------------------------------------------------- runner


def test_runner_reuses_shared_stages_and_skips_done(tmp_path: Path) -> None:
    sweep = parse_sweep(write(tmp_path, SWEEP))
    log = tmp_path / "calls.log"
    out = run_sweep(sweep, sweep.runs, tmp_path / "runs", stages=fake_stages(log), log=lambda s: None)
    assert out.ok and len(out.runs_done) == 6
    c = calls(log)
    # 2 source/target-distinct data stages per hand set: human, allegro, shadow -> 3 data, 3 vae
    assert c.count("data") == 3 and c.count("vae") == 3 and c.count("object_encoder") == 1
    assert c.count("fit_bridge") == 4  # (2 sigmas) x (2 target hands); k8 reuses sigma-0.1's fit
    assert c.count("translate") == 6 and c.count("eval") == 6 and c.count("oracle") == 4  # per (column, K): the oracle draws K
    m = json.loads((tmp_path / "runs/s/sigma-0.01.HS/metrics.json").read_text())
    assert m["row"] == "sigma-0.01" and m["column"] == "HS" and m["metrics"]["success_rate"]["value"] == 50.01
    assert m["row_label"] == "σ=0.01" and m["table"] == "s"
    assert (tmp_path / "runs/s/k8.HA/config.toml").exists()
    assert "fit_bridge-" in (tmp_path / "runs/s/k8.HA/log.txt").read_text()
    roles = json.loads((tmp_path / "runs/s/k8.HA/stages.json").read_text())
    assert roles["fit"]["id"] == json.loads((tmp_path / "runs/s/sigma-0.1.HA/stages.json").read_text())["fit"]["id"]
    # everything done: a second sweep runs nothing
    log.unlink()
    again = run_sweep(sweep, sweep.runs, tmp_path / "runs", stages=fake_stages(log), log=lambda s: None)
    assert calls(log) == [] and len(again.reused) == len(out.ran)
    # the dry-run plan names differences and sharing
    plan = format_plan(sweep, plan_sweep(sweep, sweep.runs, tmp_path / "runs"), tmp_path / "runs", fake_stages(log))
    assert "k8.HA" in plan and "eval.samples_per_grasp=8" in plan and "done" in plan and "shared with" in plan


def _sweep_in_process(path: str, root: str, log: str, code: str) -> None:
    sweep = parse_sweep(Path(path))
    out = run_sweep(sweep, sweep.runs, Path(root), stages=fake_stages(Path(log), sleep_kind="vae", sleep=0.4),
                    log=lambda s: None)
    Path(code).write_text("ok" if out.ok and len(out.runs_done) == 6 else "failed")


def test_two_sweeps_on_one_store_run_each_stage_once(tmp_path: Path) -> None:
    """Two sweeps started together on one stage store: a stage one of them is running is waited for (its folder's
    lock), then reused, so every stage function runs exactly once and both sweeps finish every run."""
    import multiprocessing

    path, log = write(tmp_path, SWEEP), tmp_path / "calls.log"
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=_sweep_in_process, args=(str(path), str(tmp_path / "runs"), str(log), str(tmp_path / f"rc{k}")))
             for k in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
    assert [(tmp_path / f"rc{k}").read_text() for k in range(2)] == ["ok", "ok"]
    c = calls(log)
    assert c.count("data") == 3 and c.count("vae") == 3 and c.count("object_encoder") == 1
    assert c.count("fit_bridge") == 4 and c.count("translate") == 6 and c.count("eval") == 6


def test_a_run_folder_is_written_when_its_stages_are_done(tmp_path: Path) -> None:
    """A user watching a long sweep (or one that is killed) sees each finished row at once, not at the end."""
    sweep = parse_sweep(write(tmp_path, SWEEP))
    log = tmp_path / "calls.log"
    stages = fake_stages(log)
    seen: list[bool] = []
    first_run = sweep.runs[0].name
    plain_eval = stages["eval"]

    def eval_and_look(cfg, stage_dir, inputs):  # each later eval looks for the first run's metrics.json
        seen.append((tmp_path / "runs" / "s" / first_run / "metrics.json").exists())
        return plain_eval(cfg, stage_dir, inputs)

    stages["eval"] = eval_and_look
    out = run_sweep(sweep, sweep.runs, tmp_path / "runs", stages=stages, log=lambda s: None)
    assert out.ok and len(out.runs_done) == 6 and sorted(set(out.runs_done)) == sorted(out.runs_done)
    assert seen[0] is False and any(seen[1:]), seen


def test_in_process_sweep_stops_when_its_training_is_interrupted(tmp_path: Path) -> None:
    """With one worker the stages run in the runner's process, so a Ctrl-C or `kill` reaches the training stage,
    which checkpoints and raises TrainingInterrupted: the sweep stops there (it used to record a failed stage and
    start the next one, so `kill PID` did not stop it)."""
    from g2g.train.trainer import TrainingInterrupted

    write(tmp_path, SWEEP)
    sweep = parse_sweep(tmp_path / "s.toml")
    log = tmp_path / "calls.log"
    stages = fake_stages(log)

    def interrupted_fit(cfg, stage_dir, inputs):
        raise TrainingInterrupted(7, Path(stage_dir) / "checkpoints" / "last.pt", "SIGTERM")

    stages["fit_bridge"] = interrupted_fit
    messages: list[str] = []
    with pytest.raises(KeyboardInterrupt, match="interrupted by SIGTERM at step 7"):
        run_sweep(sweep, sweep.runs, tmp_path / "runs", stages=stages, log=messages.append)
    assert sum("FAIL" in m and "TrainingInterrupted" in m for m in messages) == 1  # the first fit, then nothing
    assert "eval" not in calls(log) and sum(m.startswith("  start fit_bridge") for m in messages) == 1


def test_runner_parallel_workers_and_failures(tmp_path: Path) -> None:
    sweep = parse_sweep(write(tmp_path, SWEEP))
    log = tmp_path / "calls.log"
    stages = fake_stages(log)

    def broken(cfg, stage_dir, inputs):
        if cfg.target_hand.name == "shadow":
            raise RuntimeError("boom")
        return {"ok": True}

    stages["vae"] = broken
    out = run_sweep(sweep, sweep.runs, tmp_path / "runs", workers=2, stages=stages, log=lambda s: None)
    assert not out.ok and any("boom" in e for e in out.failed.values())
    assert sorted(out.runs_done) == ["k8.HA", "sigma-0.01.HA", "sigma-0.1.HA"]
    assert calls(log).count("fit_bridge") == 2  # shadow's fits are blocked by its failed VAE
    logs = [p.read_text() for p in (tmp_path / "runs/stages").glob("vae-*/log.txt")]
    assert any("RuntimeError: boom" in t for t in logs)
    with pytest.raises(SweepError, match="no stage function for 'fit_bridge'"):
        run_sweep(sweep, sweep.runs, tmp_path / "runs2", stages={k: v for k, v in stages.items() if k != "fit_bridge"})


DRIVER = """
import faulthandler, signal, sys, time
faulthandler.register(signal.SIGUSR1, all_threads=True)  # a hung driver's stacks, for the failure message
signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal: a test run in the background
# (`nohup pytest &`) would otherwise pass on the shell's SIG_IGN, and the driver would ignore SIGINT
sys.path.insert(0, {tests!r})
from test_sweep import fake_stages
from g2g.experiments.runner import run_sweep
from g2g.experiments.sweep import parse_sweep
s = parse_sweep({sweep!r})
run_sweep(s, s.runs, {root!r}, workers={workers}, stages=fake_stages({log!r}, "fit_bridge", {sleep}, {graceful}), log=lambda m: None)
"""


def _driver(tmp_path: Path, workers: int, sleep: float, graceful: bool = False) -> subprocess.Popen:
    code = DRIVER.format(tests=str(Path(__file__).parent), sweep=str(tmp_path / "s.toml"), root=str(tmp_path / "runs"),
                         log=str(tmp_path / "calls.log"), workers=workers, sleep=sleep, graceful=graceful)
    return subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})


def _wait_or_explain(proc: subprocess.Popen, timeout: float, workers: list[int]) -> int:
    """proc's exit status; if it is still running after ``timeout`` s, fail with what it and its workers were
    doing (the driver's thread stacks go to the captured stderr: faulthandler on SIGUSR1), then kill it."""
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        def state(pid: int) -> str:
            try:
                status = {k: v.strip() for k, v in (ln.split(":", 1) for ln in Path(f"/proc/{pid}/status").read_text().splitlines())}
                wchan = Path(f"/proc/{pid}/wchan").read_text()
                return f"{pid} {status.get('State')} wchan={wchan} threads={status.get('Threads')}"
            except OSError:
                return f"{pid} gone"
        proc.send_signal(signal.SIGUSR1)
        time.sleep(2.0)
        report = "; ".join(state(p) for p in [proc.pid, *workers])
        proc.kill()
        for w in workers:
            with contextlib.suppress(ProcessLookupError):
                os.kill(w, signal.SIGKILL)
        raise AssertionError(f"the driver did not exit within {timeout} s: {report}") from None


def _wait_for(pred, timeout: float = 60.0) -> None:
    t0 = time.time()
    while not pred():
        if time.time() - t0 > timeout:
            raise AssertionError("timed out")
        time.sleep(0.1)


def test_killed_sweep_resumes_and_workers_die_with_it(tmp_path: Path) -> None:
    write(tmp_path, SWEEP)
    proc = _driver(tmp_path, workers=2, sleep=30.0)
    pids = lambda: list((tmp_path / "runs/stages").glob("fit_bridge-*/pid"))  # noqa: E731
    _wait_for(lambda: len(pids()) >= 1)
    worker = int(pids()[0].read_text())
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    _wait_for(lambda: not Path(f"/proc/{worker}").exists() or "Z" in Path(f"/proc/{worker}/stat").read_text().split()[2],
              timeout=20)
    before = calls(tmp_path / "calls.log")
    assert "fit_bridge" not in before and before.count("data") >= 2  # what the fit needed had finished
    done = {p.parent.name for p in (tmp_path / "runs/stages").glob("*/done.json")}
    assert not any(d.startswith("fit_bridge") for d in done)
    # resume: finished stages are not called again, the killed ones are
    proc = _driver(tmp_path, workers=1, sleep=0.0)
    assert proc.wait(timeout=120) == 0
    lines = (tmp_path / "calls.log").read_text().splitlines()
    assert len(lines) == len(set(lines)), "a finished stage ran twice"
    after = calls(tmp_path / "calls.log")[len(before):]
    assert after.count("fit_bridge") == 4 and before.count("data") + after.count("data") == 3
    assert len(list((tmp_path / "runs/s").glob("*/metrics.json"))) == 6


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupted_parallel_sweep_stops_its_workers(tmp_path: Path, sig: int) -> None:
    """SIGINT (or SIGTERM: `kill PID` of a background sweep) to the runner alone stops the running stages and
    drops the queued ones, instead of waiting for every stage to finish (or, for SIGTERM, killing the workers
    mid-step); a stage that takes a while to stop (a checkpoint) and ignores the signal's repeats meanwhile is
    not left behind as an idle worker."""
    write(tmp_path, SWEEP)
    proc = _driver(tmp_path, workers=2, sleep=60.0, graceful=True)
    pids = lambda: list((tmp_path / "runs/stages").glob("fit_bridge-*/pid"))  # noqa: E731
    _wait_for(lambda: len(pids()) >= 2)
    workers = [int(p.read_text()) for p in pids()]
    t0 = time.time()
    proc.send_signal(sig)
    assert _wait_or_explain(proc, 30, workers) != 0
    assert time.time() - t0 < 20  # the stages sleep 60 s each, and two more were queued
    assert len(list((tmp_path / "runs/stages").glob("fit_bridge-*/stopped"))) == 2  # each stopped, not killed
    for w in workers:
        _wait_for(lambda w=w: not Path(f"/proc/{w}").exists() or "Z" in Path(f"/proc/{w}/stat").read_text().split()[2],
                  timeout=10)
    assert "fit_bridge" not in calls(tmp_path / "calls.log")
    assert len(pids()) == 2  # the queued fits never started


def _tgkill(pid: int, tid: int, sig: int) -> None:
    """Send ``sig`` to one thread ``tid`` of process ``pid`` (the kernel may hand a process's signal to any of
    its threads; this makes that choice)."""
    import ctypes
    import platform

    number = {"x86_64": 234, "aarch64": 131}.get(platform.machine())
    if number is None:
        pytest.skip(f"no tgkill syscall number known for {platform.machine()}")
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.syscall(number, pid, tid, sig) != 0:
        raise OSError(ctypes.get_errno(), f"tgkill({pid}, {tid}, {sig})")


def test_a_sigint_taken_by_a_pool_thread_still_stops_the_sweep(tmp_path: Path) -> None:
    """Any thread of the runner may take its SIGINT; when a pool thread does, the main thread (blocked waiting
    for its stages) must still act on it within seconds, not when a stage ends. CI caught this 1 run in 3."""
    write(tmp_path, SWEEP)
    proc = _driver(tmp_path, workers=2, sleep=60.0, graceful=True)
    pids = lambda: list((tmp_path / "runs/stages").glob("fit_bridge-*/pid"))  # noqa: E731
    _wait_for(lambda: len(pids()) >= 2)
    workers = [int(p.read_text()) for p in pids()]
    threads = [int(t.name) for t in Path(f"/proc/{proc.pid}/task").iterdir() if int(t.name) != proc.pid]
    assert threads  # the executor's manager thread and the call queue's feeder
    t0 = time.time()
    _tgkill(proc.pid, threads[0], signal.SIGINT)
    assert _wait_or_explain(proc, 30, workers) != 0
    assert time.time() - t0 < 20


def test_parallel_workers_share_the_cpus(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """N workers get CPUs // N torch threads each, not every CPU each (which oversubscribes the machine N times),
    and so do the stage's own pools (g2g.runtime.cpu_count: an eval stage's physics processes)."""
    import g2g.runtime

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(9)))  # 9 // 3: not torch's default here
    monkeypatch.delenv("G2G_CPUS", raising=False)
    sweep = parse_sweep(write(tmp_path, SWEEP))
    stages = fake_stages(tmp_path / "calls.log")
    plain_data = stages["data"]

    def data_and_threads(cfg, stage_dir, inputs):
        import torch

        from g2g.physics.runner import _num_workers

        (stage_dir / "threads").write_text(f"{torch.get_num_threads()} {g2g.runtime.cpu_count()} {_num_workers(0)}")
        return plain_data(cfg, stage_dir, inputs)

    stages["data"] = data_and_threads
    out = run_sweep(sweep, sweep.runs, tmp_path / "runs", workers=3, stages=stages, log=lambda s: None)
    assert out.ok
    seen = {p.read_text() for p in (tmp_path / "runs/stages").glob("data-*/threads")}
    assert seen == {"3 3 3"}


POOL_DRIVER = """
import sys
sys.path.insert(0, {tests!r})
from test_sweep import fake_stages
from g2g.experiments.runner import run_sweep
from g2g.experiments.sweep import parse_sweep
from g2g.physics.runner import start_pool

stages = fake_stages({log!r})
plain_data = stages["data"]

def data_with_a_physics_pool(cfg, stage_dir, inputs):
    start_pool(2)  # what an eval stage does: the pool outlives the stage, for the next one
    return plain_data(cfg, stage_dir, inputs)

stages["data"] = data_with_a_physics_pool
sweep = parse_sweep({sweep!r})
out = run_sweep(sweep, sweep.runs, {root!r}, workers=2, stages=stages, log=lambda s: None)
sys.exit(0 if out.ok else 1)
"""


def test_parallel_sweep_exits_when_its_stages_leave_a_physics_pool(tmp_path: Path) -> None:
    """A stage worker that started the physics test's process pool used to hang at its exit (multiprocessing
    joins a worker's live children, and idle pool workers never exit): the sweep finished its stages and never
    returned. Now it exits, and the pool's processes with it."""
    write(tmp_path, SWEEP)
    code = POOL_DRIVER.format(tests=str(Path(__file__).parent), sweep=str(tmp_path / "s.toml"),
                              root=str(tmp_path / "runs"), log=str(tmp_path / "calls.log"))
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert proc.wait(timeout=120) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert len(list((tmp_path / "runs/s").glob("*/metrics.json"))) == 6


def test_g2g_cpus_caps_the_cpu_count(monkeypatch: pytest.MonkeyPatch) -> None:
    """$G2G_CPUS caps what g2g.runtime.cpu_count reports (never raises it); a bad value is one clear error."""
    from g2g.runtime import cpu_count

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(4)))
    monkeypatch.delenv("G2G_CPUS", raising=False)
    assert cpu_count() == 4
    monkeypatch.setenv("G2G_CPUS", "2")
    assert cpu_count() == 2
    monkeypatch.setenv("G2G_CPUS", "16")
    assert cpu_count() == 4
    monkeypatch.setenv("G2G_CPUS", "0")
    with pytest.raises(ValueError, match="G2G_CPUS='0': expected a positive whole number"):
        cpu_count()
