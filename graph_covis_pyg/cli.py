"""``graph-covis``: train models and predict poses of your own panoramas.

    graph-covis train covispose  --data DIR --out RUN [--preset cpu|paper] [--resume] [options]
    graph-covis train graphcovis --data DIR --out RUN --init-from RUN_COVISPOSE/best.pt [...]
    graph-covis export RUN/best.pt --out benchmarks/checkpoints/covispose_cpu.pt --data DIR
    graph-covis evaluate CKPT --data DIR [--val-groups N] [--seed S] [--json out.json]
    graph-covis soup RUN_A/best.pt RUN_B/best.pt [...] --out RUN --data DIR
    graph-covis predict a.jpg b.jpg c.jpg [--checkpoint CKPT] [--method graphcovis|greedy|pgo]
                        [--json out.json] [--plot out.png] [--camera-height M] [--device cpu|cuda]
                        [--knn K]

Bad input gives one line on stderr and exit code 2.
"""
from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path


class UsageError(Exception):
    """A user error: printed as one line, exit code 2."""


def _train_parser(sub) -> None:
    p = sub.add_parser("train", help="train CoVisPose (pairs) or Graph-CoVis (groups)")
    p.add_argument("kind", choices=["covispose", "graphcovis"])
    p.add_argument("--data", required=True, help="ZInD or synthetic root (tours + zind_partition.json)")
    p.add_argument("--out", required=True, help="run folder (last.pt, best.pt, metrics.csv, tb/)")
    p.add_argument("--preset", default="cpu", choices=["cpu", "paper"])
    p.add_argument("--resume", action="store_true", help="continue from RUN/last.pt")
    p.add_argument("--init-from", default="",
                   help="Graph-CoVis: checkpoint to start from: CoVisPose (the pairwise parts) "
                        "or Graph-CoVis (every weight, to train it further; same model config, "
                        "but --set loss.* may change the loss weights, --set max_nodes=N the largest "
                        "group size and --set num_layers=N add message-passing layers, which start "
                        "as identities)")
    p.add_argument("--init-lr-scale", type=float,
                   help="Graph-CoVis: learning-rate multiplier for the pairwise parts (those a CoVisPose "
                        "checkpoint gives) when --init-from is set")
    p.add_argument("--grown-lr-scale", type=float,
                   help="Graph-CoVis: learning-rate multiplier for the layers that --init-from a "
                        "Graph-CoVis checkpoint with --set num_layers=N appends (they start as "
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
    p.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                   help="model config override, e.g. --set feature.num_columns=32 (repeatable)")
    p.add_argument("--config", help="TrainConfig JSON file (flags override it)")
    p.add_argument("--max-steps-per-epoch", type=int, help=argparse.SUPPRESS)
    p.add_argument("--no-progress", action="store_true")


def _int_list(text: str) -> list[int]:
    try:
        return [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers such as 3,4,5, got {text!r}") from None


def _parse_overrides(items: list[str]) -> dict:
    out: dict = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep:
            raise UsageError(f"--set {item!r}: expected KEY=VALUE")
        try:
            value = json.loads(val)
        except json.JSONDecodeError:
            value = val
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return out


def train_config_from_args(args: argparse.Namespace):
    """The :class:`~graph_covis_pyg.training.TrainConfig` that ``graph-covis train`` flags ask for.

    Raises:
        UsageError: on an invalid config or model override.
    """
    from .training import TrainConfig
    from .training.config import merge_nested

    base = json.loads(Path(args.config).read_text()) if args.config else {}
    base["kind"] = args.kind
    base["preset"] = args.preset
    for name in ("epochs", "epoch_size", "batch_size", "lr", "warmup_steps", "val_groups_per_size",
                 "num_workers", "seed", "val_seed", "image_cache", "bf16", "channels_last", "init_lr_scale", "grown_lr_scale",
                 "group_sizes",
                 "val_group_sizes"):
        v = getattr(args, name)
        if v is not None:
            base[name] = v
    if args.init_from:
        base["init_from"] = str(Path(args.init_from).resolve())
    if args.set:
        base["model_overrides"] = merge_nested(base.get("model_overrides", {}), _parse_overrides(args.set))
    try:
        cfg = TrainConfig.from_dict(base)
        cfg.model_config()  # validate overrides before any work
    except (TypeError, ValueError) as exc:
        raise UsageError(str(exc)) from exc
    return cfg


def parse_train_config(argv: list[str]):
    """``graph-covis train`` arguments (``["train", kind, ...]``) -> their TrainConfig, without training."""
    parser = argparse.ArgumentParser(prog="graph-covis")
    _train_parser(parser.add_subparsers(dest="command", required=True))
    return train_config_from_args(parser.parse_args(argv))


def _require_data_root(data: str) -> None:
    if not (Path(data) / "zind_partition.json").is_file():
        raise UsageError(f"{data}: not a data root (no zind_partition.json); "
                         "make one with `python -m datasets.synthetic --out DIR --homes N`")


def _run_train(args) -> int:
    from .training import train

    cfg = train_config_from_args(args)
    _require_data_root(args.data)
    best = train(cfg, args.data, args.out, resume=args.resume, progress=not args.no_progress,
                 max_steps_per_epoch=args.max_steps_per_epoch)
    print(best)
    return 0


def _export_parser(sub) -> None:
    p = sub.add_parser("export", help="a run's checkpoint as a small shippable file + metadata JSON")
    p.add_argument("checkpoint", help="RUN/best.pt")
    p.add_argument("--out", required=True, help="e.g. benchmarks/checkpoints/covispose_cpu.pt")
    p.add_argument("--data", required=True, help="the data root the run was validated on")
    p.add_argument("--dtype", default="float16", choices=["float16", "bfloat16", "float32"])
    p.add_argument("--synthetic", metavar="SEED,HOMES,WIDTH[,PARTITION_HOMES]",
                   help="record that the training data is `python -m datasets.synthetic --seed SEED --homes HOMES "
                        "--width WIDTH [--partition-homes PARTITION_HOMES]`, with the generator version of --data's "
                        "manifest where it has one (which must agree) and the current one otherwise (default: the "
                        "checkpoint's own record, else --data's manifest)")


def _run_export(args) -> int:
    from .training.export import export_checkpoint

    data = None
    if args.synthetic:
        from .synthetic import GENERATOR_VERSION, MANIFEST_FILE, data_record

        try:
            values = [int(x) for x in args.synthetic.split(",")]
            if len(values) not in (3, 4):
                raise ValueError
        except ValueError as exc:
            raise UsageError(f"--synthetic {args.synthetic!r}: expected SEED,HOMES,WIDTH[,PARTITION_HOMES]") from exc
        keys = ("seed", "homes", "width", "partition_homes")
        syn = dict(zip(keys, values))
        if syn.get("partition_homes", 0) >= syn["homes"]:
            del syn["partition_homes"]  # every home partitioned: what the generator writes too
        # The version is the data's own (its manifest) where --data is this data, so that data an
        # earlier generator wrote is not recorded as the current generator's output.
        version = GENERATOR_VERSION
        written = data_record(args.data).get("synthetic")
        if written is not None:
            differ = [f"{k} {written.get(k, 'not recorded')}" for k in keys if written.get(k) != syn.get(k)]
            if differ:
                raise UsageError(f"--synthetic {args.synthetic!r}: {Path(args.data) / MANIFEST_FILE} records "
                                 f"{', '.join(differ)}; leave out --synthetic to record the manifest's values")
            version = written.get("generator_version")
        data = {"synthetic": {**syn, "generator_version": version}}
    meta = export_checkpoint(args.checkpoint, args.out, data_root=args.data, dtype=args.dtype, data=data)
    v = meta["val_metrics"]
    print(f"wrote {args.out} ({meta['size_bytes'] / 2**20:.1f} MiB) and its .json: val pos "
          f"{v['pos_err_mean_m']:.3f} m, rot {v['rot_err_mean_deg']:.2f} deg (mean)")
    return 0


def _revalidate_parser(sub) -> None:
    p = sub.add_parser("revalidate", help="recompute a shipped file's recorded validation metrics on another val split "
                                          "(after the synthetic generator's output changed); the weights stay")
    p.add_argument("checkpoint", help="e.g. benchmarks/checkpoints/graphcovis_cpu.pt (its .json is updated)")
    p.add_argument("--data", required=True, help="data root whose val split is evaluated, e.g. `python -m "
                                                 "datasets.synthetic --seed 1 --homes 2400 --width 256 --splits val --out DIR`")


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
    p = sub.add_parser("evaluate", help="a checkpoint's validation metrics, on as many val groups as you like")
    p.add_argument("checkpoint", help="RUN/best.pt or a shipped file")
    p.add_argument("--data", required=True, help="data root whose val split is evaluated")
    p.add_argument("--val-groups", type=int, default=None, metavar="N",
                   help="groups (pairs for CoVisPose) per size (default: the checkpoint's training config, "
                        "64 for the cpu preset; more groups, less noise)")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of the drawn groups (default: the training config's val_seed, else its seed, i.e. training's own val groups)")
    p.add_argument("--json", default=None, help="also write the metrics to this file")


def _run_evaluate(args) -> int:
    from .training import evaluate_checkpoint

    if args.val_groups is not None and args.val_groups < 1:
        raise UsageError(f"--val-groups must be >= 1, got {args.val_groups}")
    val, cfg = evaluate_checkpoint(args.checkpoint, args.data, val_groups_per_size=args.val_groups, seed=args.seed)
    record = {"checkpoint": str(args.checkpoint), "data": str(args.data), "kind": cfg.kind,
              "val_groups_per_size": cfg.val_groups_per_size, "seed": cfg.val_draw_seed, "val_metrics": val}
    if args.json:
        Path(args.json).write_text(json.dumps(record, indent=1))
    print(json.dumps(record, indent=1))
    return 0


def _soup_parser(sub) -> None:
    p = sub.add_parser("soup", help="average the weights of two or more checkpoints of one model (a model soup) "
                                    "into RUN/best.pt, to export or train further")
    p.add_argument("checkpoints", nargs="+", help="RUN/best.pt files of one kind and model config; the last one's "
                                                  "training config (and so its validation groups) is the soup's")
    p.add_argument("--out", required=True, help="the soup's run folder (best.pt, run_info.jsonl)")
    p.add_argument("--data", required=True, help="data root whose val split the soup and each checkpoint are evaluated on")


def _run_soup(args) -> int:
    from .training.soup import make_soup

    _require_data_root(args.data)
    try:
        make_soup(args.checkpoints, args.out, data_root=args.data)
    except ValueError as exc:  # CheckpointError too
        raise UsageError(str(exc)) from exc
    print(Path(args.out) / "best.pt")
    return 0


def main(argv: list[str] | None = None) -> int:
    # torch_geometric imports trigger torch's own deprecation notice; users cannot act on it.
    warnings.filterwarnings("ignore", message=r".*torch\.jit\.script.*", category=FutureWarning)
    parser = argparse.ArgumentParser(prog="graph-covis", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    _train_parser(sub)
    _export_parser(sub)
    _revalidate_parser(sub)
    _evaluate_parser(sub)
    _soup_parser(sub)
    try:
        from .predict_cli import add_predict_parser
    except ImportError:  # predict is optional while it is being built
        add_predict_parser = None
    if add_predict_parser is not None:
        add_predict_parser(sub)
    args = parser.parse_args(argv)
    try:
        if args.command == "train":
            return _run_train(args)
        if args.command == "export":
            return _run_export(args)
        if args.command == "evaluate":
            return _run_evaluate(args)
        if args.command == "revalidate":
            return _run_revalidate(args)
        if args.command == "soup":
            return _run_soup(args)
        return args.func(args)
    except UsageError as exc:
        print(f"graph-covis {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (FileNotFoundError, FileExistsError) as exc:
        print(f"graph-covis {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    # Run the importable module's main, so that its exception classes are the ones that
    # predict_cli and training raise (``python -m`` would otherwise make a second copy).
    from graph_covis_pyg.cli import main as _main

    sys.exit(_main())
