"""`g2g eval --run RUN | --grasps FILE --source-grasps FILE`: score translations, print and write the metrics.

Writes ``metrics.json`` and ``records.jsonl`` (formats in :mod:`g2g.eval.evaluate`) to ``--out``
(default: the run folder, or beside the grasps file; in the current folder for a file inside a data root), plus ``oracle.json`` / ``oracle.records.jsonl``
when the oracle is scored. Exit 0 done, 2 bad input (one line naming the file and key).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np

from g2g import registry
from g2g.data.storage import npz_kind
from g2g.eval.evaluate import EvalError, EvalResult, write_translations
from g2g.objects import load_object_set
from g2g.outputs import OutputPathError, beside, check_output
from g2g.physics.cli import GraspFileError
from g2g.registry import RegistryError

__all__ = ["eval_command", "format_metrics"]


def _hand_name(hand: Any) -> str:
    return str(getattr(hand, "name", hand))


def format_metrics(result: EvalResult, oracle: EvalResult | None = None) -> str:
    """A small text table: metric, value ± stderr, unit, count (and the oracle's value)."""
    lines = [f"{'metric':<22}{'value':>12}{'± stderr':>12}  {'unit':<6}{'n':>7}" + (f"{'oracle':>12}" if oracle else "")]
    for name, m in result.metrics.items():
        se = f"{m.stderr:.3g}" if math.isfinite(m.stderr) else "-"
        row = f"{name:<22}{m.value:>12.4g}{se:>12}  {m.unit:<6}{m.count:>7}"
        if oracle is not None:
            o = oracle.metrics.get(name)
            row += f"{o.value:>12.4g}" if o is not None else f"{'-':>12}"
        lines.append(row)
    return "\n".join(lines)


def _is_translations(path: Path) -> bool:
    """A translations file (``target_g``) or what ``g2g translate --out`` writes (``g`` of shape (S, K, P))."""
    return path.is_file() and npz_kind(path) == "translations"


def _what_file(path: Path) -> str:
    """What a --grasps file is, for the error that refuses it: not an .npz, an observation, or its keys."""
    kind = npz_kind(path)
    if kind is None:
        return "not a readable .npz"
    if kind == "observation":
        return "an observation (`g2g data observe`: translate it first, `g2g translate --obs`)"
    with np.load(path, allow_pickle=False) as z:
        return f"a file of keys {', '.join(sorted(z.files))}"


def _file_hand(path: Path) -> str | None:
    """The ``hand`` key of a grasps file (dataset and translate files have one), or None."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return str(z["hand"]) if "hand" in z.files and z["hand"].ndim == 0 else None
    except Exception:  # noqa: BLE001 - unreadable: read_grasps_file has said so already
        return None


def _same_hand(arg: str, given: str | None, in_file: str | None, path: Any) -> None:
    if given and in_file and given != in_file:
        raise EvalError(f"{arg} {given!r}, but {path} holds grasps of hand {in_file!r}")


def _check_names(*hands: str) -> None:
    for h in hands:
        if h not in registry.names("hand"):
            registry.get("hand", h, where="g2g eval")  # a spec path registers; an unknown name is one line


def _check_oracle_data(root: Path, target: str) -> None:
    """--oracle scores the target hand's own dataset grasps: say up front when the data root lacks them."""
    if not (root / "manifest.json").is_file() or not (root / "grasps" / target).is_dir():
        raise EvalError(f"--oracle needs the target hand's dataset: no {root / 'grasps' / target} "
                        f"(data.root = {str(root)!r}; --set data.root=... or --no-oracle)")


def eval_command(cfg: Any, run: Path | None = None, grasps: Path | None = None, source_grasps: Path | None = None,
                 source_hand: str | None = None, target_hand: str | None = None, out: Path | None = None,
                 oracle: bool | None = None, json_out: bool = False,
                 rerun: Callable[..., Path] | None = None) -> int:
    """Score a run's translations (or a grasps file against its source grasps) with every metric.

    ``rerun``: a logger ``(translations, rrd, objects=, records=) -> rrd path`` (the viewer's
    :func:`g2g.viz.rerun_log.log_translations`, given by the CLI, which sits above both rooms).
    """
    from g2g.eval.evaluate import (check_columns, evaluate, evaluation_objects, oracle_translations,
                                   pair_grasps_files, read_translations, write_outputs)  # late: tests patch g2g.eval.evaluate.evaluate

    ecfg = cfg.eval
    try:
        if run is not None:
            folder = Path(run) / "translations"
            if not folder.exists():
                raise EvalError(f"{run}: no translations folder (expected {folder}/<object_id>.npz)")
            items, src, tgt = read_translations(folder)
            _same_hand("--source-hand", source_hand, src, folder)
            _same_hand("--target-hand", target_hand, tgt, folder)
            out = Path(out or run)
        elif grasps is not None and source_grasps is None and _is_translations(Path(grasps)):
            items, src, tgt = read_translations(Path(grasps))  # `g2g translate --out` (or one translations file)
            _same_hand("--source-hand", source_hand, src, grasps)
            _same_hand("--target-hand", target_hand, tgt, grasps)
            out = Path(out or beside(grasps, Path(grasps).stem + ".eval"))
        elif grasps is not None and source_grasps is not None:
            items = pair_grasps_files(Path(grasps), Path(source_grasps))
            src = source_hand or _hand_name(cfg.source_hand)
            tgt = target_hand or _hand_name(cfg.target_hand)
            _same_hand("--target-hand" if target_hand else "[target_hand]", tgt, _file_hand(Path(grasps)), grasps)
            _same_hand("--source-hand" if source_hand else "[source_hand]", src, _file_hand(Path(source_grasps)), source_grasps)
            check_columns(Path(grasps), items, src, tgt)
            out = Path(out or beside(grasps, Path(grasps).stem + ".eval"))
        elif grasps is not None and not Path(grasps).exists():
            raise EvalError(f"--grasps {grasps}: no such file")
        elif grasps is not None:
            raise EvalError(f"--grasps {grasps}: {_what_file(Path(grasps))}, not a `g2g translate --out` file (g of shape "
                            "(S, K, P) with source_hand); a dataset grasps file needs --source-grasps FILE beside it")
        else:
            raise EvalError("g2g eval: give --run RUN, or --grasps FILE (a `g2g translate --out` file, or with "
                            "--source-grasps FILE)")
        _check_names(src, tgt)
        check_output(out, "--out", folder=True)
        want_oracle = ecfg.oracle if oracle is None else oracle
        if oracle:  # asked for on the command line: the dataset must be there, before the work
            _check_oracle_data(Path(getattr(cfg.data, "root", "data/g2g-default")), tgt)
        objects = load_object_set(cfg.objects)
        unknown = [it.object_id for it in items if it.object_id not in objects]
        if unknown:
            raise EvalError(f"object id {unknown[0]!r} (key 'object_id') is not in object set {objects.name!r}")
    except (EvalError, GraspFileError, OutputPathError, RegistryError) as err:
        print(f"g2g: error: {err}", file=sys.stderr)
        return 2
    result = evaluate(ecfg, cfg.physics, src, tgt, objects, items, progress=lambda s: print(s, file=sys.stderr))
    paths = write_outputs(result, out, records=ecfg.records)
    oracle_result = None
    if want_oracle:
        root = Path(getattr(cfg.data, "root", "data/g2g-default"))
        ids = [it.object_id for it in items] or evaluation_objects(objects, ecfg)
        try:
            o_items = oracle_translations(ecfg, root, root, src, tgt, ids)
        except Exception as err:  # noqa: BLE001 - the oracle needs the dataset; say why it is missing
            print(f"warning: no oracle ({err})", file=sys.stderr)
        else:
            oracle_result = evaluate(ecfg, cfg.physics, src, tgt, objects, o_items)
            paths.update({f"oracle_{k}": v for k, v in write_outputs(oracle_result, out, ecfg.records, "oracle").items()})
    if rerun is not None:
        folder = Path(run) / "translations" if run is not None else out / "translations"
        if run is None:
            for it in items:
                write_translations(folder, it, src, tgt)
        rrd = rerun(folder, out / "translations.rrd", objects=objects, records=paths.get("records_file"))
        print(f"rerun recording: {rrd}", file=sys.stderr)
    if json_out:
        data = result.to_json()
        if oracle_result is not None:
            data["oracle"] = oracle_result.to_json()["metrics"]
        print(json.dumps(data, indent=2))
    else:
        print(f"{src} -> {tgt}: {result.info['num_grasps']} grasps on {len(items)} objects")
        print(format_metrics(result, oracle_result))
        print(f"-> {paths['metrics_file']}")
    return 0
