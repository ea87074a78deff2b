"""End-to-end training on tiny synthetic data: both stages, resume after a kill, refusals."""
from __future__ import annotations

import csv
import dataclasses
import sys
from pathlib import Path

import pytest
import torch

from graph_covis_pyg.training import CheckpointError, load_checkpoint, load_model, train
from graph_covis_pyg.training import loop as loop_mod


def test_both_stages_run(tiny_root, tiny_config, tmp_path):
    best = train(tiny_config("covispose"), tiny_root, tmp_path / "cp", progress=False)
    assert best.is_file() and (tmp_path / "cp" / "last.pt").is_file()
    rows = list(csv.DictReader(open(tmp_path / "cp" / "metrics.csv")))
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    assert all(float(r["train_loss"]) > 0 for r in rows)
    if sys.platform.startswith("linux"):  # resident memory per epoch, to watch a long run's growth
        assert all(0.1 < float(r["rss_gb"]) <= float(r["peak_rss_gb"]) < 64 for r in rows)
    assert any((tmp_path / "cp" / "tb").iterdir())
    ckpt = load_checkpoint(best, kind="covispose")  # weights_only=True inside
    assert ckpt["epoch"] in (1, 2) and "val" in ckpt

    gbest = train(tiny_config("graphcovis", init_from=str(best), epochs=1), tiny_root, tmp_path / "gcv",
                  progress=False)
    g = load_model(gbest, kind="graphcovis")
    c = load_model(best, kind="covispose")
    # the second stage started from the first: after one tiny epoch ψ is still close to it,
    # while a fresh initialisation would be far away
    a = dict(g.features.named_parameters())
    b = dict(c.features.named_parameters())
    name = next(k for k in a if k.endswith("weight") and a[k].dim() == 4)
    assert (a[name] - b[name]).abs().max() < 0.05 * b[name].abs().max()


def test_resume_after_kill_is_bit_exact(tiny_root, tiny_config, tmp_path, monkeypatch):
    cfg = tiny_config("covispose", epochs=3)
    train(cfg, tiny_root, tmp_path / "full", progress=False)
    full = load_checkpoint(tmp_path / "full" / "last.pt")

    real_eval = loop_mod.evaluate
    calls = {"n": 0}

    def dying_eval(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:  # killed in epoch 2, after epoch 1's checkpoint was written
            raise KeyboardInterrupt
        return real_eval(*args, **kwargs)

    monkeypatch.setattr(loop_mod, "evaluate", dying_eval)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tiny_root, tmp_path / "killed", progress=False)
    assert load_checkpoint(tmp_path / "killed" / "last.pt")["epoch"] == 1
    monkeypatch.setattr(loop_mod, "evaluate", real_eval)
    train(cfg, tiny_root, tmp_path / "killed", resume=True, progress=False)
    resumed = load_checkpoint(tmp_path / "killed" / "last.pt")
    assert resumed["epoch"] == 3 and resumed["step"] == full["step"]
    for k, v in full["model"].items():
        assert torch.equal(v, resumed["model"][k]), k
    assert [r["val_score"] for r in resumed["history"]] == [r["val_score"] for r in full["history"]]


def test_refusals(tiny_root, tiny_config, tmp_path):
    cfg = tiny_config("covispose", epochs=1)
    train(cfg, tiny_root, tmp_path / "run", progress=False)
    with pytest.raises(FileExistsError):
        train(cfg, tiny_root, tmp_path / "run", progress=False)
    with pytest.raises(CheckpointError, match="lr"):
        train(tiny_config("covispose", epochs=1, lr=1e-3), tiny_root, tmp_path / "run", resume=True,
              progress=False)
    other = dict(cfg.model_overrides, num_layers=2)
    with pytest.raises(CheckpointError, match="num_layers"):
        train(tiny_config("covispose", epochs=1, model_overrides=other), tiny_root, tmp_path / "run",
              resume=True, progress=False)
    with pytest.raises(CheckpointError, match="expected 'graphcovis'"):
        load_checkpoint(tmp_path / "run" / "last.pt", kind="graphcovis")
    bad = tmp_path / "bad.pt"
    torch.save({"format": "something-else/0"}, bad)
    with pytest.raises(CheckpointError, match="format"):
        load_checkpoint(bad)


def test_init_lr_scale_slows_only_the_copied_parameters(tiny_root, tiny_config, tmp_path):
    best = train(tiny_config("covispose", epochs=1), tiny_root, tmp_path / "cp", progress=False)
    cfg = tiny_config("graphcovis", init_from=str(best), init_lr_scale=0.25)
    model = loop_mod.GraphCoVis.from_covispose(load_model(best, kind="covispose"), cfg.model_config())
    fresh, copied = loop_mod._param_groups(model, cfg)
    assert copied["lr"] == pytest.approx(0.25 * cfg.lr) and "lr" not in fresh
    ids = {id(p) for p in copied["params"]}
    assert ids == {id(p) for n, p in model.named_parameters() if n in set(model.covispose_parameter_names())}
    assert len(fresh["params"]) + len(copied["params"]) == len(list(model.parameters()))
    # the default keeps one group
    assert len(loop_mod._param_groups(model, tiny_config("graphcovis", init_from=str(best)))) == 1
    with pytest.raises(ValueError, match="init_lr_scale"):
        tiny_config("graphcovis", init_lr_scale=0)


def test_init_from_a_graphcovis_checkpoint_continues_its_weights(tiny_root, tiny_config, tmp_path):
    cp = train(tiny_config("covispose", epochs=1), tiny_root, tmp_path / "cp", progress=False)
    g1 = train(tiny_config("graphcovis", init_from=str(cp), epochs=1), tiny_root, tmp_path / "g1",
               progress=False)
    cfg = tiny_config("graphcovis", init_from=str(g1), epochs=1)
    start = loop_mod.init_graphcovis(g1, cfg.model_config())
    first = load_model(g1, kind="graphcovis")
    assert start.training
    # every weight comes from the Graph-CoVis checkpoint, the node and pose modules included
    for (n, a), (_, b) in zip(start.state_dict().items(), first.state_dict().items()):
        assert torch.equal(a, b), n
    from graph_covis_pyg.training import checkpoint as checkpoint_mod

    reads: list[str] = []

    def counting(read):
        return lambda path, *a, **kw: reads.append(str(path)) or read(path, *a, **kw)

    with pytest.MonkeyPatch.context() as mp:  # the init checkpoint is read once, for weights and lineage
        mp.setattr(loop_mod, "load_checkpoint", counting(loop_mod.load_checkpoint))
        mp.setattr(checkpoint_mod, "load_checkpoint", counting(checkpoint_mod.load_checkpoint))
        g2 = train(cfg, tiny_root, tmp_path / "g2", progress=False)
    assert [Path(r).resolve() for r in reads].count(Path(g1).resolve()) == 1, reads
    # each checkpoint records the stages its weights came from, with their histories
    lineage = load_checkpoint(g2)["lineage"]
    assert [(st["name"], st["kind"]) for st in lineage] == [("cp", "covispose"), ("g1", "graphcovis")]
    assert lineage[0]["history"] == load_checkpoint(cp)["history"]
    assert lineage[1]["history"] == load_checkpoint(g1)["history"] and lineage[1]["train_config"]["init_from"] == str(cp)
    assert load_checkpoint(cp)["lineage"] == []
    second = load_model(g2, kind="graphcovis")
    pose_w = [n for n, _ in second.named_parameters() if n.startswith("pose_decoder.")]
    p1, p2 = dict(first.named_parameters()), dict(second.named_parameters())
    moved = max(float((p2[n] - p1[n]).detach().abs().max()) for n in pose_w)
    assert 0 < moved < 0.05 * max(float(p1[n].detach().abs().max()) for n in pose_w)
    other = tiny_config("graphcovis", init_from=str(g1), model_overrides=dict(cfg.model_overrides, pose_hidden=16))
    with pytest.raises(ValueError, match="model_config differs .* in pose_hidden;"):
        loop_mod.init_graphcovis(g1, other.model_config())
    # a new schedule may change the loss weights: same weights, the new loss config
    reweighted = tiny_config("graphcovis", init_from=str(g1), model_overrides=dict(cfg.model_overrides, loss={"beta_nt": 0.1}))
    start2 = loop_mod.init_graphcovis(g1, reweighted.model_config())
    assert start2.cfg.loss.beta_nt == 0.1 and first.cfg.loss.beta_nt == 1.0
    for (n, a), (_, b) in zip(start2.state_dict().items(), first.state_dict().items()):
        assert torch.equal(a, b), n
    # and max_nodes, to train on larger groups: the trained identity rows kept, new ones start as
    # the mean of the non-origin rows; a run on groups of 6 then trains from there
    rows = first.state_dict()["node_embedding.weight"]  # [5, d]
    bigger = tiny_config("graphcovis", init_from=str(g1), epochs=1, group_sizes=[5, 6],
                         model_overrides=dict(cfg.model_overrides, max_nodes=6))
    start3 = loop_mod.init_graphcovis(g1, bigger.model_config())
    grown = start3.state_dict()["node_embedding.weight"]
    assert grown.shape == (6, rows.shape[1]) and torch.equal(grown[:5], rows)
    assert torch.allclose(grown[5], rows[1:].mean(0)) and not torch.allclose(grown[5], rows[0])
    for n, a in start3.state_dict().items():
        if n != "node_embedding.weight":
            assert torch.equal(a, first.state_dict()[n]), n
    g6 = train(bigger, tiny_root, tmp_path / "g6", progress=False)
    assert load_model(g6, kind="graphcovis").cfg.max_nodes == 6
    # and a larger num_layers: the trained layer copied, the appended one an exact identity, so
    # the grown model starts as the source's function; a run then trains the new layer
    deeper = tiny_config("graphcovis", init_from=str(g1), epochs=1,
                         model_overrides=dict(cfg.model_overrides, num_layers=2))
    start4 = loop_mod.init_graphcovis(g1, deeper.model_config())
    assert len(start4.convs) == 2
    for n, a in first.state_dict().items():
        assert torch.equal(start4.state_dict()[n], a), n
    assert not start4.convs[1].mcm.ff.linear2.weight.any() and start4.convs[1].mcm.ff.linear1.weight.any()
    from torch_geometric.data import Batch

    from graph_covis_pyg.testing import random_group

    f = first.cfg.feature
    batch = Batch.from_data_list([random_group(3, 1, image_height=f.image_height, width=f.num_columns),
                                  random_group(4, 2, image_height=f.image_height, width=f.num_columns)])
    with torch.no_grad():
        ref, out = first.eval()(batch), start4.eval()(batch)
    for k in ("pose", "boundary", "covis_logit"):
        torch.testing.assert_close(out[k], ref[k], rtol=0, atol=1e-6)
    # --grown-lr-scale puts the appended layer (its EFM too, though EFMs count as pairwise parts)
    # in a group of its own; without growth there is no such group
    scaled = dataclasses.replace(deeper, grown_lr_scale=6.0, init_lr_scale=0.5)
    fresh, copied, grown_group = loop_mod._param_groups(start4, scaled, grown_from=1)
    names = {id(p): n for n, p in start4.named_parameters()}
    assert {names[id(p)] for p in grown_group["params"]} == {n for n, _ in start4.named_parameters()
                                                             if n.startswith("convs.1.")}
    assert grown_group["lr"] == pytest.approx(6 * scaled.lr) and copied["lr"] == pytest.approx(0.5 * scaled.lr)
    assert "convs.0.efm.ff.linear2.weight" in {names[id(p)] for p in copied["params"]}
    assert len(fresh["params"]) + len(copied["params"]) + len(grown_group["params"]) == len(list(start4.parameters()))
    assert len(loop_mod._param_groups(start4, scaled, grown_from=None)) == 2
    with pytest.raises(ValueError, match="grown_lr_scale"):
        tiny_config("graphcovis", grown_lr_scale=0)
    g_deep = train(dataclasses.replace(deeper, grown_lr_scale=6.0), tiny_root, tmp_path / "g_deep", progress=False)
    trained = load_model(g_deep, kind="graphcovis")
    assert trained.cfg.num_layers == 2 and trained.convs[1].mcm.ff.linear2.weight.any()
    lrs = [g["lr"] for g in load_checkpoint(tmp_path / "g_deep" / "last.pt")["optimizer"]["param_groups"]]
    assert len(lrs) == 2 and lrs[1] == pytest.approx(6 * lrs[0])  # fresh, grown (init_lr_scale 1)
    with pytest.raises(ValueError, match="in num_layers;"):  # fewer layers would drop trained ones
        loop_mod.init_graphcovis(g_deep, cfg.model_config())
    smaller = tiny_config("graphcovis", init_from=str(g1), group_sizes=[2, 3],
                          model_overrides=dict(cfg.model_overrides, max_nodes=3))
    assert torch.equal(loop_mod.init_graphcovis(g1, smaller.model_config()).state_dict()["node_embedding.weight"],
                       rows[:3])


def test_training_attention_uses_the_math_kernel_on_cpu_with_the_same_gradients():
    from torch.profiler import ProfilerActivity, profile
    from torch_geometric.data import Batch

    from graph_covis_pyg.losses import graph_covis_loss
    from graph_covis_pyg.models import GraphCoVis, GraphCoVisConfig
    from graph_covis_pyg.testing import TINY_MODEL, random_group

    torch.manual_seed(0)
    model = GraphCoVis(GraphCoVisConfig.from_dict(TINY_MODEL)).train()
    for m in model.modules():  # dropout off: both runs must see the same function
        if isinstance(m, torch.nn.Dropout):
            m.p = 0.0
    batch = Batch.from_data_list([random_group(n, seed=n, image_height=32, width=16) for n in (3, 4)])

    def grads(ctx):
        model.zero_grad(set_to_none=True)
        with profile(activities=[ProfilerActivity.CPU]) as prof, ctx:
            loss, _ = graph_covis_loss(model(batch), batch, model.cfg.loss)
            loss.backward()
        names = {e.key for e in prof.key_averages()}
        return {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}, names

    from contextlib import nullcontext

    ref, ref_ops = grads(nullcontext())
    got, ops = grads(loop_mod.training_attention(torch.device("cpu")))
    assert any("flash_attention" in n for n in ref_ops)  # the default kernel, as profiled
    assert not any("flash_attention" in n for n in ops)
    assert ref.keys() == got.keys()
    for n in ref:
        torch.testing.assert_close(got[n], ref[n], rtol=1e-3, atol=1e-5, msg=n)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="malloc_trim and /proc/self/statm are Linux's")
def test_release_freed_memory_hands_heap_holes_back():
    # 100 kB buffers interleaved with 20 kB ones that stay alive: freeing the former leaves holes
    # in the middle of the heap, which glibc keeps (resident) until malloc_trim hands them back.
    big, small = [], []
    for _ in range(2000):
        big.append(b"x" * 100_000)
        small.append(b"y" * 20_000)
    del big
    held = loop_mod.resident_memory_gb()
    assert loop_mod.release_freed_memory()
    after = loop_mod.resident_memory_gb()
    assert held - after > 0.1, (held, after)  # ~0.19 GiB were freed
    assert len(small) == 2000


def test_bf16_falls_back_to_float32_where_it_has_no_fast_kernels(tiny_root, tiny_config, tmp_path, monkeypatch,
                                                                  capsys):
    """``bf16=True`` on a device without fast bf16 (an AVX2-only CPU): trains in float32, exactly as
    ``bf16=False``, says so in one line beside the progress bars (not a warning: it is the documented
    behaviour), and records it; where bf16 is fast it is used (other weights)."""
    import json
    import warnings

    fp32 = train(tiny_config("covispose", epochs=1), tiny_root, tmp_path / "fp32", progress=False)
    monkeypatch.setattr(loop_mod, "bf16_autocast_supported", lambda device: False)
    capsys.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        fell_back = train(tiny_config("covispose", epochs=1, bf16=True), tiny_root, tmp_path / "fb", progress=True)
    notes = [line for line in capsys.readouterr().err.splitlines() if "training in float32" in line]
    assert len(notes) == 1 and "bfloat16" in notes[0]
    info = [json.loads(line) for line in (tmp_path / "fb" / "run_info.jsonl").read_text().splitlines()]
    assert info[-1]["bf16"] is False
    assert load_checkpoint(fell_back)["train_config"]["bf16"] is True  # the config stays as asked
    a, b = load_checkpoint(fp32)["model"], load_checkpoint(fell_back)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    monkeypatch.setattr(loop_mod, "bf16_autocast_supported", lambda device: True)
    used = train(tiny_config("covispose", epochs=1, bf16=True), tiny_root, tmp_path / "bf16", progress=False)
    assert json.loads((tmp_path / "bf16" / "run_info.jsonl").read_text().splitlines()[-1])["bf16"] is True
    c = load_checkpoint(used)["model"]
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_bf16_autocast_supported_reads_the_device():
    assert loop_mod.bf16_autocast_supported(torch.device("meta")) is False
    if torch.backends.cpu.get_cpu_capability() in ("AVX2", "DEFAULT", "NO AVX"):  # no AVX-512: reference bf16
        assert loop_mod.bf16_autocast_supported(torch.device("cpu")) is False


def _record_group_sizes(monkeypatch) -> list[tuple[str, tuple[int, ...]]]:
    """A list that fills with ``(mode, group_sizes)`` of every GroupDataset the training loop makes."""
    seen: list[tuple[str, tuple[int, ...]]] = []

    class Recording(loop_mod.GroupDataset):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            seen.append((kw["mode"], self.group_sizes))

    monkeypatch.setattr(loop_mod, "GroupDataset", Recording)
    return seen


def test_group_sizes_flag_reaches_the_config_and_the_drawn_groups(tiny_root, tiny_config, tmp_path, monkeypatch):
    from graph_covis_pyg.cli import UsageError, parse_train_config

    base = ["train", "graphcovis", "--data", "d", "--out", "o"]
    assert parse_train_config(base + ["--group-sizes", "4,5"]).group_sizes == [4, 5]
    six = base + ["--group-sizes", "3,4,5,6", "--set", "model.max_nodes=6"]
    assert parse_train_config(six).group_sizes == [3, 4, 5, 6]
    assert parse_train_config(base).group_sizes == [3, 4, 5]  # the default is untouched
    for bad in ("3,1", "4,4", "3,4,5,6"):  # 6: above the cpu model's max_nodes=5
        with pytest.raises(UsageError, match="group_sizes"):
            parse_train_config(base + ["--group-sizes", bad])
    with pytest.raises(SystemExit):  # argparse: not integers
        parse_train_config(base + ["--group-sizes", "three"])
    # the sizes trained and validated on are the ones asked for
    seen = _record_group_sizes(monkeypatch)
    train(tiny_config("graphcovis", epochs=1, group_sizes=[3, 2]), tiny_root, tmp_path / "run", progress=False)
    assert sorted(seen) == [("eval", (2, 3)), ("train", (2, 3))]


def test_val_group_sizes_choose_the_validation_groups_and_best_pt(tiny_root, tiny_config, tmp_path, monkeypatch):
    from graph_covis_pyg.cli import UsageError, parse_train_config
    from graph_covis_pyg.training import evaluate_checkpoint

    base = ["train", "graphcovis", "--data", "d", "--out", "o"]
    cfg = parse_train_config(base + ["--group-sizes", "4,5", "--val-group-sizes", "3,4,5"])
    assert (cfg.sizes, cfg.val_sizes) == ((4, 5), (3, 4, 5))
    assert parse_train_config(base + ["--group-sizes", "4,5"]).val_sizes == (4, 5)  # default: the same
    for bad in ("3,1", "4,4", "3,6"):  # 6: above the cpu model's max_nodes=5
        with pytest.raises(UsageError, match="val_group_sizes"):
            parse_train_config(base + ["--val-group-sizes", bad])
    with pytest.raises(UsageError, match="val_group_sizes.*Graph-CoVis only"):
        parse_train_config(["train", "covispose", "--data", "d", "--out", "o", "--val-group-sizes", "3"])
    seen = _record_group_sizes(monkeypatch)
    run = tmp_path / "run"
    train(tiny_config("graphcovis", epochs=1, group_sizes=[3], val_group_sizes=[2, 3]), tiny_root, run,
          progress=False)
    assert sorted(seen) == [("eval", (2, 3)), ("train", (3,))]
    # the metrics recorded for best.pt are those of the validation sizes, and an export recomputes them
    row = list(csv.DictReader((run / "metrics.csv").open()))[-1]
    val, used = evaluate_checkpoint(run / "best.pt", tiny_root)
    assert used.val_sizes == (2, 3)
    assert val["rot_err_mean_deg"] == pytest.approx(float(row["val_rot_err_mean_deg"]), abs=1e-4)


def test_val_seed_fixes_the_validation_groups_across_training_seeds(tiny_root, tiny_config, tmp_path):
    from graph_covis_pyg.cli import parse_train_config
    from graph_covis_pyg.training import evaluate_checkpoint
    from graph_covis_pyg.training.loop import validation_dataset

    base = ["train", "graphcovis", "--data", "d", "--out", "o"]
    assert parse_train_config(base + ["--seed", "2", "--val-seed", "7"]).val_draw_seed == 7
    assert parse_train_config(base + ["--seed", "2"]).val_draw_seed == 2  # default: the training seed
    groups = lambda **kw: validation_dataset(tiny_config("graphcovis", **kw), tiny_root).groups  # noqa: E731
    assert groups(seed=1, val_seed=5) == groups(seed=2, val_seed=5)  # another training seed, the same groups
    assert groups(seed=1) != groups(seed=2)  # without it, each seed validates on its own draw
    assert groups(seed=5) == groups(seed=1, val_seed=5)
    # a run validates on (and evaluate_checkpoint reproduces) the val_seed draw
    run = tmp_path / "run"
    train(tiny_config("graphcovis", epochs=1, seed=1, val_seed=5), tiny_root, run, progress=False)
    row = list(csv.DictReader((run / "metrics.csv").open()))[-1]
    val, used = evaluate_checkpoint(run / "best.pt", tiny_root)
    assert used.val_draw_seed == 5
    assert val["rot_err_mean_deg"] == pytest.approx(float(row["val_rot_err_mean_deg"]), abs=1e-4)
    other, _ = evaluate_checkpoint(run / "best.pt", tiny_root, seed=1)  # evaluate --seed replaces it
    assert other["rot_err_mean_deg"] != pytest.approx(val["rot_err_mean_deg"], abs=1e-4)


def test_a_val_split_emptied_by_skipped_floors_says_why_in_its_one_error(tiny_root, tiny_config, tmp_path):
    """Floors skipped for a null metric scale: the error that no val space is left names them
    (one line, not a warning and then an error)."""
    import json
    import shutil
    import warnings

    from graph_covis_pyg.errors import DataRootError
    from graph_covis_pyg.training.loop import validation_dataset

    root = tmp_path / "data"
    shutil.copytree(tiny_root, root)
    for tour in json.loads((root / "zind_partition.json").read_text())["val"]:
        path = root / tour / "zind_data.json"
        data = json.loads(path.read_text())
        data["scale_meters_per_coordinate"] = {k: None for k in data["scale_meters_per_coordinate"]}
        path.write_text(json.dumps(data))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(DataRootError, match=r"no space with at least .*has no metric scale") as err:
            validation_dataset(tiny_config("graphcovis"), root)
    assert "\n" not in str(err.value) and not caught
