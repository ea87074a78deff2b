"""``graph-covis``: train models and predict poses of your own panoramas.

    graph-covis train covispose  --data DIR --out RUN [--config STAGE.toml] [--set SECTION.KEY=VALUE] [--resume]
    graph-covis train graphcovis --data DIR --out RUN --init-from RUN_COVISPOSE/best.pt [...]
    graph-covis train KIND --config STAGE.toml --print-config
    graph-covis export RUN/best.pt --out graph_covis_pyg/weights/covispose_cpu.pt --data DIR
    graph-covis evaluate CKPT --data DIR [--val-groups N] [--seed S] [--json out.json]
    graph-covis soup RUN_A/best.pt RUN_B/best.pt [...] --out RUN --data DIR
    graph-covis revalidate CKPT --data DIR
    graph-covis predict a.jpg b.jpg c.jpg [--checkpoint CKPT] [--method graphcovis|greedy|pgo|matches|hybrid|geometric]
                        [--manhattan auto|on|off] [--json out.json] [--plot out.png] [--camera-height M]
                        [--device cpu|cuda] [--knn K] [--origins select|average]
    graph-covis --version

``python -m graph_covis_pyg`` is the same command. Bad arguments give argparse's usage and one
``graph-covis COMMAND: error: ...`` line on stderr, exit code 2; bad input found in files (a
missing checkpoint, an image that is not 2:1, ...) gives that one error line, exit code 2.
"""
from __future__ import annotations

import argparse
import functools
import json
import signal
import sys
from pathlib import Path

from . import __version__
from ._warnings import one_line_warnings, quiet_upstream_warnings
from .cli_types import int_at_least, positive_int
from .config import PRESETS
from .errors import GraphCovisError, UsageError
from .io import atomic_write_json, check_output_path, json_safe

__all__ = ["UsageError", "build_parser", "int_at_least", "main", "positive_int", "parse_train_config",
           "train_config_from_args"]

#: One-line description of the command, in ``graph-covis --help``.
DESCRIPTION = "Train Graph-CoVis and CoVisPose models and predict the poses of your own 360° panoramas."


def _train_parser(sub) -> None:
    p = sub.add_parser("train", help="train CoVisPose (pairs) or Graph-CoVis (groups)",
                       description=_TRAIN_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("kind", choices=["covispose", "graphcovis"])
    p.add_argument("--data", help="ZInD or synthetic root (tours + zind_partition.json); required to train")
    p.add_argument("--out", help="run folder (last.pt, best.pt, metrics.csv, tb/); required to train")
    p.add_argument("--preset", choices=list(PRESETS), help="model preset (default: the config file's, else cpu)")
    p.add_argument("--resume", action="store_true", help="continue from RUN/last.pt")
    p.add_argument("--init-from", default="",
                   help="Graph-CoVis: checkpoint to start from: CoVisPose (the pairwise parts) "
                        "or Graph-CoVis (every weight, to train it further; same model config, "
                        "but --set loss.KEY=V may change the loss weights, --set model.max_nodes=N the "
                        "largest group size and --set model.num_layers=N add message-passing layers, "
                        "which start as identities)")
    p.add_argument("--init-lr-scale", type=float,
                   help="Graph-CoVis: learning-rate multiplier for the pairwise parts (those a CoVisPose "
                        "checkpoint gives) when --init-from is set")
    p.add_argument("--grown-lr-scale", type=float,
                   help="Graph-CoVis: learning-rate multiplier for the layers that --init-from a "
                        "Graph-CoVis checkpoint with --set model.num_layers=N appends (they start as "
                        "identities; e.g. 6 with --lr 5e-5 trains them at 3e-4)")
    p.add_argument("--epochs", type=int)
    p.add_argument("--epoch-size", type=int)
    p.add_argument("--batch-size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--warmup-steps", type=int)
    p.add_argument("--val-groups", type=int, dest="val_groups_per_size")
    p.add_argument("--group-sizes", type=_int_list, metavar="N,N,...",
                   help="Graph-CoVis: group sizes to train and validate on (default 3,4,5)")
    p.add_argument("--val-group-sizes", type=_int_list, metavar="N,N,...",
                   help="Graph-CoVis: group sizes to validate on (and pick best.pt by), when they "
                        "differ from --group-sizes")
    p.add_argument("--workers", type=int, dest="num_workers")
    p.add_argument("--seed", type=int)
    p.add_argument("--val-seed", type=int,
                   help="draw the validation groups with this seed instead of --seed, so that runs "
                        "with different seeds validate on the same groups")
    p.add_argument("--image-cache", help="folder for decoded images shared across runs")
    p.add_argument("--no-bf16", dest="bf16", action="store_false", default=None)
    p.add_argument("--no-channels-last", dest="channels_last", action="store_false", default=None)
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="set one config key, e.g. --set train.lr=3e-4, --set model.num_layers=4, "
                        "--set model.feature.num_columns=64, --set loss.beta_r=2.0; VALUE is JSON where "
                        "it parses, else a string (repeatable; applied after the other flags)")
    p.add_argument("--config", action="append", default=[], metavar="FILE",
                   help="config file with [train], [model], [model.feature] and [loss] tables (TOML, "
                        "or the same as JSON); repeatable, later files override earlier ones, flags "
                        "and --set override them all")
    p.add_argument("--print-config", action="store_true",
                   help="print the resolved config in the --config file form and exit (no training)")
    p.add_argument("--max-steps-per-epoch", type=int, help=argparse.SUPPRESS)
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(check_args=functools.partial(_check_train_args, parser=p))


_TRAIN_DESCRIPTION = """\
Train CoVisPose (pairs) or Graph-CoVis (groups of panoramas).

The config has three sections: train (how to train: lr, epochs, group_sizes, ...), model (the
model preset's values, e.g. num_layers, and model.feature for the feature extractor) and loss
(the loss weights). Set them with a config file, dedicated flags and --set, in that order:

  graph-covis train graphcovis --data DIR --out RUN --config stage.toml \\
      --lr 3e-4 --set model.num_layers=4 --set model.feature.num_columns=64 --set loss.beta_r=2.0

stage.toml:
  [train]
  epochs = 24
  group_sizes = [4, 5]
  [model]
  num_layers = 3
  [model.feature]
  num_columns = 32
  [loss]
  beta_r = 2.0

--print-config prints the resolved config in that form. The dedicated flags (--lr, --epochs,
--group-sizes, ...) are short for --set train.KEY=VALUE. The repository's recipes/cpu/*.toml
(the shipped weights' training stages) are examples; their [recipe] table, read by
benchmarks/retrain.py, is ignored here.
"""

#: ``graph-covis train`` flags that set a ``train`` key of the same name (``dest``).
_TRAIN_FLAGS = ("epochs", "epoch_size", "batch_size", "lr", "warmup_steps", "val_groups_per_size", "num_workers",
                "seed", "val_seed", "image_cache", "bf16", "channels_last", "init_lr_scale", "grown_lr_scale",
                "group_sizes", "val_group_sizes")


def _check_train_args(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    if args.kind == "covispose":
        # Graph-CoVis options a CoVisPose run would silently ignore (it trains on pairs, from scratch).
        given = [flag for flag, dest in (("--init-from", "init_from"), ("--init-lr-scale", "init_lr_scale"),
                                         ("--grown-lr-scale", "grown_lr_scale"), ("--group-sizes", "group_sizes"))
                 if getattr(args, dest)]
        if given:
            parser.error(f"{given[0]} applies to train graphcovis only (CoVisPose trains on pairs from random "
                         "weights; --resume continues a CoVisPose run)")
    if not args.print_config:
        missing = [f"--{name}" for name in ("data", "out") if getattr(args, name) is None]
        if missing:
            parser.error(f"the following arguments are required: {', '.join(missing)}")


def _int_list(text: str) -> list[int]:
    try:
        return [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers such as 3,4,5, got {text!r}") from None


def _parse_overrides(items: list[str], kind: str = "graphcovis") -> dict:
    """``--set`` items -> ``{"section.key": value}`` (values JSON where they parse, else strings).

    A key without a section whose first part is a model config key (``max_nodes=6``,
    ``feature.num_columns=32``: the form before sections) is read as ``model.<key>``.

    Raises:
        UsageError: an item without ``=``.
    """
    from .config import parse_value
    from .training.config import SECTIONS, TrainConfig

    model_keys = TrainConfig(kind=kind).model_class().field_names()
    out: dict = {}
    for item in items:
        key, sep, val = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UsageError(f"--set {item!r}: expected SECTION.KEY=VALUE, e.g. train.lr=3e-4")
        head = key.split(".")[0]
        if head not in SECTIONS and head in model_keys:
            key = f"model.{key}"
        out[key] = parse_value(val)
    return out


def _read_config_file(cfg, path: str, kind: str):
    """``cfg`` with the config file ``path`` applied (sections, or a flat TrainConfig dict as
    checkpoints store it)."""
    from .config import load_config_file
    from .training.config import SECTIONS, TrainConfig

    try:
        data = load_config_file(path)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    data.pop("recipe", None)  # benchmarks/retrain.py's stage table
    if data and not set(data) & set(SECTIONS) and set(data) <= set(TrainConfig.field_names()):
        # a checkpoint's train_config (model_overrides holds the model and loss sections)
        data = {"train": {k: v for k, v in data.items() if k != "model_overrides"},
                "model": data.get("model_overrides") or {}}
    train = data.get("train")
    if isinstance(train, dict) and train.get("kind", kind) != kind:
        raise UsageError(f"{path}: train.kind is {train['kind']!r}, but this command trains {kind}")
    try:
        return cfg.update_sections(data, where=path)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc


def train_config_from_args(args: argparse.Namespace):
    """The :class:`~graph_covis_pyg.training.TrainConfig` that ``graph-covis train`` flags ask for.

    Applied in order: the ``--config`` files, the dedicated flags (``--lr`` is
    ``--set train.lr``), the ``--set`` items.

    Raises:
        UsageError: on an unknown section or key, a value of the wrong type or an invalid config
            (the message names the key).
    """
    from .training import TrainConfig

    cfg = TrainConfig(kind=args.kind)
    for path in args.config:
        cfg = _read_config_file(cfg, path, args.kind)
    flags = {name: getattr(args, name) for name in _TRAIN_FLAGS if getattr(args, name) is not None}
    flags["kind"] = args.kind
    if args.preset is not None:
        flags["preset"] = args.preset
    if args.init_from:
        flags["init_from"] = args.init_from
    try:
        cfg = cfg.update_sections({"train": flags})
        cfg = cfg.set_keys(_parse_overrides(args.set, args.kind), where="--set")
        if cfg.init_from:
            cfg = cfg.override({"init_from": str(Path(cfg.init_from).resolve())})
        cfg.model_config()  # validate overrides before any work
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    return cfg


def parse_train_config(argv: list[str]):
    """``graph-covis train`` arguments (``["train", kind, ...]``) -> their TrainConfig, without training."""
    parser = argparse.ArgumentParser(prog="graph-covis")
    _train_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    args.check_args(args)
    return train_config_from_args(args)


def _require_data_root(data: str) -> None:
    if not (Path(data) / "zind_partition.json").is_file():
        raise UsageError(f"{data}: not a data root (no zind_partition.json); "
                         "make one with `python -m datasets.synthetic --out DIR --homes N`")


#: What a training run writes in its folder (``--out``).
_RUN_FILES = ("last.pt", "best.pt", "train_config.json", "metrics.csv", "run_info.jsonl", "tb")


def _run_train(args) -> int:
    from .training import train

    cfg = train_config_from_args(args)
    if args.print_config:
        print(cfg.to_toml(), end="")
        return 0
    _require_data_root(args.data)
    written = _RUN_FILES if not args.resume else tuple(n for n in _RUN_FILES if n != "train_config.json")
    check_output_path(args.out, inputs=[args.data, cfg.init_from or None, *args.config], what="--out",
                      folder=True, writes=written)
    if cfg.init_from:  # before the data and the model are built
        from .training.loop import check_init_from

        check_init_from(cfg.init_from, cfg.model_config())
    best = train(cfg, args.data, args.out, resume=args.resume, progress=not args.no_progress,
                 max_steps_per_epoch=args.max_steps_per_epoch)
    print(best)
    return 0


def _synthetic_spec(text: str) -> list[int]:
    """``type=`` of ``export --synthetic``: ``SEED,HOMES,WIDTH[,PARTITION_HOMES]`` -> 3 or 4 ints."""
    try:
        values = [int(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (3, 4):
        raise argparse.ArgumentTypeError(f"expected SEED,HOMES,WIDTH[,PARTITION_HOMES], got {text!r}")
    return values


def _export_parser(sub) -> None:
    p = sub.add_parser("export", help="a run's checkpoint as a small shippable file + JSON",
                       description="Write a run's checkpoint as a small shippable file (weights in --dtype) "
                                   "and its metadata JSON (validation metrics, training data).")
    p.add_argument("checkpoint", help="RUN/best.pt")
    p.add_argument("--out", required=True, help="e.g. graph_covis_pyg/weights/covispose_cpu.pt")
    p.add_argument("--data", required=True, help="the data root the run was validated on")
    p.add_argument("--dtype", default="float16", choices=["float16", "bfloat16", "float32"])
    p.add_argument("--synthetic", type=_synthetic_spec, metavar="SEED,HOMES,WIDTH[,PARTITION_HOMES]",
                   help="record that the training data is `python -m datasets.synthetic --seed SEED --homes HOMES "
                        "--width WIDTH [--partition-homes PARTITION_HOMES]`, with the generator version of --data's "
                        "manifest where it has one (which must agree) and the current one otherwise (default: the "
                        "checkpoint's own record, else --data's manifest)")
    p.add_argument("--style", choices=["basic", "real"],
                   help="with --synthetic: the data's render style (`python -m datasets.synthetic --style`), recorded "
                        "with the style's generator version; --data's manifest must agree (default: the manifest's "
                        "style where there is one, else basic)")


def _run_export(args) -> int:
    from .training.export import export_checkpoint

    data = None
    out = Path(args.out)
    if out.suffix.lower() == ".json":
        raise UsageError(f"--out {args.out}: the metadata goes beside the file as .json; give the weights' "
                         "name, e.g. covispose_cpu.pt")
    for path in (out, out.with_suffix(".json")):  # both written, after minutes of evaluation
        check_output_path(path, inputs=[args.checkpoint, Path(args.checkpoint).with_suffix(".json"), args.data],
                          what="--out" if path == out else f"--out {args.out}: its metadata")
    _require_data_root(args.data)
    if args.style is not None and not args.synthetic:
        raise UsageError("--style says the render style of the --synthetic data; give --synthetic too")
    if args.synthetic:
        from .synthetic import MANIFEST_FILE, data_record
        from .synthetic.generate import STYLE_VERSIONS

        spec = ",".join(map(str, args.synthetic))
        keys = ("seed", "homes", "width", "partition_homes")
        syn = dict(zip(keys, args.synthetic))
        if syn.get("partition_homes", 0) >= syn["homes"]:
            del syn["partition_homes"]  # every home partitioned: what the generator writes too
        # The version is the data's own (its manifest) where --data is this data, so that data an
        # earlier generator wrote is not recorded as the current generator's output.
        style = args.style or "basic"
        version = STYLE_VERSIONS[style]
        written = data_record(args.data).get("synthetic")
        if written is not None:
            written_style = json.loads((Path(args.data) / MANIFEST_FILE).read_text()).get("style", "basic")
            style = args.style or written_style
            differ = [f"{k} {written.get(k, 'not recorded')}" for k in keys if written.get(k) != syn.get(k)]
            if style != written_style:
                differ.append(f"style {written_style}")
            if differ:
                raise UsageError(f"--synthetic {spec}{f' --style {args.style}' if args.style else ''}: "
                                 f"{Path(args.data) / MANIFEST_FILE} records {', '.join(differ)}; leave out "
                                 "--synthetic to record the manifest's values")
            version = written.get("generator_version")
        data = {"synthetic": {**syn, "generator_version": version, **({"style": style} if style != "basic" else {})}}
    meta = export_checkpoint(args.checkpoint, args.out, data_root=args.data, dtype=args.dtype, data=data)
    v = meta["val_metrics"]
    print(f"wrote {args.out} ({meta['size_bytes'] / 2**20:.1f} MiB) and its .json: val pos "
          f"{v['pos_err_mean_m']:.3f} m, rot {v['rot_err_mean_deg']:.2f} deg (mean)")
    return 0


def _revalidate_parser(sub) -> None:
    p = sub.add_parser("revalidate", help="recompute a shipped file's validation metrics",
                       description="Recompute a shipped file's recorded validation metrics on another val split "
                                   "(after the synthetic generator's output changed); the weights stay.")
    p.add_argument("checkpoint", help="e.g. graph_covis_pyg/weights/graphcovis_cpu.pt (its .json is updated)")
    p.add_argument("--data", required=True, help="data root whose val split is evaluated, e.g. `python -m "
                                                 "datasets.synthetic --seed 1 --homes 800 --width 512 --style real --splits val --out DIR`")


def _run_revalidate(args) -> int:
    from .training.export import revalidate_checkpoint

    try:
        meta = revalidate_checkpoint(args.checkpoint, data_root=args.data)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    before, v = meta["val_metrics_before"][-1]["val_metrics"], meta["val_metrics"]
    print(f"{Path(args.checkpoint).with_suffix('.json')}: val rot {before['rot_err_mean_deg']:.5f} -> "
          f"{v['rot_err_mean_deg']:.5f} deg, pos {before['pos_err_mean_m']:.5f} -> {v['pos_err_mean_m']:.5f} m (mean)")
    return 0


def _evaluate_parser(sub) -> None:
    p = sub.add_parser("evaluate", help="a checkpoint's validation metrics",
                       description="A checkpoint's validation metrics, on as many val groups as you like.")
    p.add_argument("checkpoint", help="RUN/best.pt or a shipped file")
    p.add_argument("--data", required=True, help="data root whose val split is evaluated")
    p.add_argument("--val-groups", type=positive_int, default=None, metavar="N",
                   help="groups (pairs for CoVisPose) per size (default: the checkpoint's training config, "
                        "64 for the cpu preset; more groups, less noise)")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of the drawn groups (default: the training config's val_seed, else its seed, i.e. training's own val groups)")
    p.add_argument("--json", default=None, help="also write the metrics to this file")


def _run_evaluate(args) -> int:
    from .training import evaluate_checkpoint

    if args.json is not None:  # before the work: a bad --json would otherwise fail after it
        check_output_path(args.json, inputs=[args.checkpoint, args.data], what="--json")
    val, cfg = evaluate_checkpoint(args.checkpoint, args.data, val_groups_per_size=args.val_groups, seed=args.seed)
    record = json_safe({"checkpoint": str(args.checkpoint), "data": str(args.data), "kind": cfg.kind,
                        "val_groups_per_size": cfg.val_groups_per_size, "seed": cfg.val_draw_seed, "val_metrics": val})
    if args.json:
        atomic_write_json(args.json, record)
    print(json.dumps(record, indent=1, allow_nan=False))
    return 0


def _soup_parser(sub) -> None:
    p = sub.add_parser("soup", help="average the weights of checkpoints (a model soup)",
                       description="Average the weights of two or more checkpoints of one model (a model soup) "
                                   "into RUN/best.pt, to export or train further.")
    p.add_argument("checkpoints", nargs="+", help="RUN/best.pt files of one kind and model config; the last one's "
                                                  "training config (and so its validation groups) is the soup's")
    p.add_argument("--out", required=True, help="the soup's run folder (best.pt, run_info.jsonl)")
    p.add_argument("--data", required=True, help="data root whose val split the soup and each checkpoint are evaluated on")
    p.set_defaults(check_args=functools.partial(_check_soup_args, parser=p))


def _check_soup_args(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    if len(args.checkpoints) < 2:
        parser.error(f"a soup needs two or more checkpoints, got {len(args.checkpoints)}")


def _run_soup(args) -> int:
    from .training.soup import make_soup

    check_output_path(args.out, inputs=[*args.checkpoints, args.data], what="--out", folder=True,
                      writes=("best.pt", "run_info.jsonl"))
    _require_data_root(args.data)
    try:
        make_soup(args.checkpoints, args.out, data_root=args.data)
    except ValueError as exc:  # CheckpointError too
        raise UsageError(str(exc)) from exc
    print(Path(args.out) / "best.pt")
    return 0


class _CommandListFormatter(argparse.HelpFormatter):
    """Argparse's help formatter, with the subcommand names measured at the indent they are
    printed at, so that each subcommand's help starts on its own line (Python < 3.13 measures
    them one indent short and moves a long name's help to the next line)."""

    def add_argument(self, action: argparse.Action) -> None:
        super().add_argument(action)
        if action.help is not argparse.SUPPRESS and hasattr(action, "_get_subactions"):
            indent = self._current_indent + self._indent_increment
            for sub in action._get_subactions():
                width = len(self._format_action_invocation(sub)) + indent
                self._action_max_length = max(self._action_max_length, width)


def build_parser(prog: str = "graph-covis") -> argparse.ArgumentParser:
    """The ``graph-covis`` argument parser, with every subcommand.

    A subcommand's ``func`` default runs it (``func(args) -> exit code``); its optional
    ``check_args(args)`` default checks the parsed arguments as a whole and calls the
    subcommand parser's ``error`` on a bad combination.
    """
    from .predict_cli import add_predict_parser

    parser = argparse.ArgumentParser(prog=prog, description=DESCRIPTION, formatter_class=_CommandListFormatter,
                                     epilog=f"Run '{prog} COMMAND --help' for the options of a command.")
    parser.add_argument("--version", action="version", version=f"graph-covis {__version__}")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND", dest="command", required=True)
    _train_parser(sub)
    _export_parser(sub)
    _revalidate_parser(sub)
    _evaluate_parser(sub)
    _soup_parser(sub)
    add_predict_parser(sub)
    for name, run in (("train", _run_train), ("export", _run_export), ("revalidate", _run_revalidate),
                      ("evaluate", _run_evaluate), ("soup", _run_soup)):
        sub.choices[name].set_defaults(func=run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``graph-covis`` with ``argv`` (default: ``sys.argv[1:]``); returns the exit code.

    Bad arguments exit through ``parser.error`` (``SystemExit(2)``); a :class:`UsageError`, any
    other of the package's own errors (:class:`~graph_covis_pyg.errors.GraphCovisError`: a
    corrupt or wrong-kind checkpoint, a ZInD file off the format) or a missing or existing file
    while running prints one ``graph-covis COMMAND: error: ...`` line on stderr and returns 2.
    Ctrl-C (``KeyboardInterrupt``) prints one ``graph-covis COMMAND: interrupted`` line and
    returns 130 (the shell's code for SIGINT); files are written atomically, so none is left half
    written.
    """
    command = "graph-covis"
    try:
        quiet_upstream_warnings()  # before anything imports torch_geometric
        parser = build_parser()
        args = parser.parse_args(argv)
        command = f"graph-covis {args.command}"
        check = getattr(args, "check_args", None)
        if check is not None:
            check(args)
        try:
            with one_line_warnings(command):
                return args.func(args)
        except (GraphCovisError, FileNotFoundError, FileExistsError) as exc:
            # Library messages (torch's unpickling errors) can span lines; the contract is one line.
            print(f"{command}: error: " + " ".join(str(exc).split()), file=sys.stderr)
            return 2
    except KeyboardInterrupt:
        if argv is None:  # the process is the command: a second Ctrl-C (or one still pending in
            # a library) must not kill it during shutdown; the exit code is 130, not death by SIGINT
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        print(f"{command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    # `python -m graph_covis_pyg.cli` runs this file as `__main__`, a second copy of the module:
    # run the importable module's main, as `graph-covis` and `python -m graph_covis_pyg` do.
    from graph_covis_pyg.cli import main as _main

    sys.exit(_main())
