"""The command lines as users meet them: help, version, argparse errors, no upstream warnings."""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

import graph_covis_pyg
from graph_covis_pyg._warnings import quiet_upstream_warnings
from graph_covis_pyg.cli import build_parser, int_at_least, main, positive_int

REPO = Path(__file__).resolve().parents[1]
SUBCOMMANDS = ("train", "export", "revalidate", "evaluate", "soup", "predict")


def _run_all(commands: list[list[str]], python: bool = True) -> list[subprocess.CompletedProcess]:
    """Each ``python ARGS`` (each command, without ``python``) of ``commands`` from the repo root,
    where ``benchmarks`` and ``datasets`` are importable; concurrently (import time dominates)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "COLUMNS": "100"}
    env.pop("PYTHONWARNINGS", None)  # the default warning filters, as a user's shell has them
    procs = [subprocess.Popen([sys.executable, *c] if python else c, cwd=REPO, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for c in commands]
    out = []
    for c, p in zip(commands, procs):
        stdout, stderr = p.communicate(timeout=180)
        out.append(subprocess.CompletedProcess(c, p.returncode, stdout, stderr))
    return out


HELPS = [
    ["-m", "graph_covis_pyg.cli", "--help"],
    ["-m", "graph_covis_pyg", "predict", "--help"],
    ["-m", "benchmarks.speed", "--help"],  # imports torch_geometric before parsing
    ["-m", "benchmarks.zind", "--help"],
    ["-m", "benchmarks.compare", "--help"],
    ["-m", "benchmarks.plot_curves", "--help"],
    ["-m", "datasets.synthetic", "--help"],
]


def test_entry_points_print_no_upstream_or_runpy_warnings(tmp_path):
    # evaluate imports the trainer, and so torch_geometric, before it finds no checkpoint
    runs = HELPS + [["-m", "graph_covis_pyg", "evaluate", str(tmp_path / "nope.pt"), "--data", str(tmp_path)]]
    *helps, evaluate = _run_all(runs)
    for res in helps:
        assert res.returncode == 0, (res.args, res.stderr)
        assert res.stdout.startswith("usage: "), res.args
        assert "Warning" not in res.stderr and res.stderr == "", (res.args, res.stderr)
    assert evaluate.returncode == 2 and "Warning" not in evaluate.stderr, evaluate.stderr
    (line,) = evaluate.stderr.splitlines()
    assert line.startswith("graph-covis evaluate: error: ") and "nope.pt" in line


def test_the_warning_filtered_is_the_one_torch_geometric_triggers():
    """Without the filter, importing torch_geometric in a fresh process shows the warning (so the
    test above would catch a filter that stopped matching); with it, nothing."""
    code = ("import warnings; warnings.simplefilter('default'); {quiet}"
            "import torch_geometric.nn, graph_covis_pyg.models.graphcovis")
    plain, quiet = _run_all([
        ["-c", code.format(quiet="")],
        ["-c", code.format(quiet="from graph_covis_pyg._warnings import quiet_upstream_warnings; "
                                 "quiet_upstream_warnings(); ")],
    ])
    assert plain.returncode == quiet.returncode == 0, (plain.stderr, quiet.stderr)
    if "torch.jit.script" not in plain.stderr:
        pytest.skip("this torch does not warn about torch.jit.script: nothing to filter")
    assert "FutureWarning" in plain.stderr
    assert quiet.stderr == ""


def test_filter_silences_only_that_warning():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        quiet_upstream_warnings()
        warnings.warn_explicit("`torch.jit.script` is deprecated. Please switch to `torch.compile`.",
                               FutureWarning, "_script.py", 1, module="torch.jit._script")
        warnings.warn_explicit("`torch.jit.script` is deprecated.", FutureWarning, "x.py", 1, module="mylib")
        warnings.warn_explicit("something else is deprecated", FutureWarning, "_script.py", 1,
                               module="torch.jit._script")
        warnings.warn_explicit("`torch.jit.script` is deprecated.", DeprecationWarning, "_script.py", 1,
                               module="torch.jit._script")
    assert [(str(w.message), w.category) for w in caught] == [
        ("`torch.jit.script` is deprecated.", FutureWarning),  # another module's: kept
        ("something else is deprecated", FutureWarning),
        ("`torch.jit.script` is deprecated.", DeprecationWarning),
    ]


def test_importing_the_package_silences_nothing():
    """Only the entry points filter: a library user still sees the upstream warning."""
    (res,) = _run_all([["-c", "import warnings, graph_covis_pyg, graph_covis_pyg.cli, graph_covis_pyg.predict_cli; "
                              "print([str(f[1].pattern) for f in warnings.filters if f[1] is not None])"]])
    assert res.returncode == 0, res.stderr
    assert "jit" not in res.stdout and "[" in res.stdout


def test_help_lists_every_subcommand_on_one_line_each(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: graph-covis [-h] [--version] COMMAND ...")
    listed = {}
    for line in out.splitlines():
        m = re.fullmatch(r" {4}(\S+) +(\S.*)", line)
        if m:
            listed[m.group(1)] = m.group(2)
    assert tuple(listed) == SUBCOMMANDS, out  # each name with its help on the same line
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert set(sub.choices) == set(SUBCOMMANDS)  # nothing registered but unlisted


def test_version_of_the_module_and_benchmark():
    version = graph_covis_pyg.__version__
    module, zind = _run_all([["-m", "graph_covis_pyg", "--version"], ["-m", "benchmarks.zind", "--version"]])
    assert (module.returncode, module.stdout, module.stderr) == (0, f"graph-covis {version}\n", "")
    assert (zind.returncode, zind.stdout, zind.stderr) == (0, f"python -m benchmarks.zind (graph-covis-pyg {version})\n", "")


def test_version_of_the_console_script():
    script = shutil.which("graph-covis", path=str(Path(sys.executable).parent))
    if script is None:
        pytest.skip("the graph-covis console script is not installed next to this python (pip install -e .)")
    (res,) = _run_all([[script, "--version"]], python=False)
    assert (res.returncode, res.stdout, res.stderr) == (0, f"graph-covis {graph_covis_pyg.__version__}\n", "")


def test_a_bad_choice_exits_2_with_usage_and_one_error_line():
    (res,) = _run_all([["-m", "graph_covis_pyg", "predict", "a.jpg", "b.jpg", "--method", "ransac"]])
    assert res.returncode == 2 and res.stdout == ""
    lines = res.stderr.splitlines()
    assert lines[0].startswith("usage: graph-covis predict ")
    assert [ln for ln in lines if "error" in ln] == [lines[-1]]
    assert lines[-1] == ("graph-covis predict: error: argument --method: invalid choice: 'ransac' "
                         "(choose from 'graphcovis', 'greedy', 'pgo', 'matches', 'hybrid', 'geometric')")


@pytest.mark.parametrize("argv,expect", [
    (["export", "r/best.pt", "--out", "x.pt", "--data", "d", "--dtype", "int8"], "argument --dtype: invalid choice"),
    (["export", "r/best.pt", "--out", "x.pt", "--data", "d", "--synthetic", "1,2"],
     "argument --synthetic: expected SEED,HOMES,WIDTH[,PARTITION_HOMES], got '1,2'"),
    (["evaluate", "c.pt", "--data", "d", "--val-groups", "0"], "argument --val-groups: expected a whole number >= 1"),
    (["soup", "a.pt", "--out", "o", "--data", "d"], "a soup needs two or more checkpoints, got 1"),
    (["train", "pairs", "--data", "d", "--out", "o"], "argument kind: invalid choice: 'pairs'"),
    (["predict", "a.jpg", "b.jpg", "--knn", "3", "--method", "greedy"], "--knn applies to --method graphcovis only"),
], ids=["dtype", "synthetic", "val-groups", "soup-one", "train-kind", "knn-greedy"])
def test_bad_values_and_combinations_exit_2_through_argparse(capsys, tmp_path, monkeypatch, argv, expect):
    monkeypatch.chdir(tmp_path)  # nothing may be written, nor read from the test folder
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    out = capsys.readouterr()
    assert exit_info.value.code == 2 and out.out == ""
    lines = out.err.splitlines()
    assert lines[0].startswith(f"usage: graph-covis {argv[0]} ")
    assert lines[-1].startswith(f"graph-covis {argv[0]}: error: ") and expect in lines[-1], out.err
    assert not list(tmp_path.iterdir())


def test_errors_found_in_files_are_one_line(capsys, tmp_path):
    code = main(["soup", str(tmp_path / "a.pt"), str(tmp_path / "b.pt"), "--out", str(tmp_path / "o"),
                 "--data", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1
    assert err.startswith("graph-covis soup: error: ") and "zind_partition.json" in err


def test_int_types():
    assert positive_int("3") == 3
    assert int_at_least(0)("0") == 0
    assert int_at_least(8, even=True)("256") == 256
    for parse, text in [(positive_int, "0"), (positive_int, "-2"), (positive_int, "1.5"), (positive_int, "x"),
                        (int_at_least(8, even=True), "255"), (int_at_least(8, even=True), "6")]:
        with pytest.raises(argparse.ArgumentTypeError, match=re.escape(repr(text))):
            parse(text)


def test_synthetic_cli_checks_combinations_before_work(tmp_path):
    (res,) = _run_all([["-m", "datasets.synthetic", "--out", str(tmp_path / "o"), "--homes", "2", "--seed", "0",
                        "--partition-homes", "3"]])
    assert res.returncode == 2
    (line,) = res.stderr.splitlines()
    assert line == "python -m datasets.synthetic: error: --partition-homes 3 must be <= --homes 2"
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------------------
# Bad input: one line, exit 2, before any work
# ---------------------------------------------------------------------------
def test_every_bad_checkpoint_command_prints_exactly_one_stderr_line(tmp_path):
    """A raw pickle (torch warns about its protocol before refusing it) and a NaN-weight file
    through every command that reads a checkpoint: one line each, no warning."""
    import pickle

    from graph_covis_pyg.synthetic import generate_dataset
    from graph_covis_pyg.testing import save_tiny_checkpoints

    data = generate_dataset(tmp_path / "data", 3, 0, width=16, progress=False)
    good = save_tiny_checkpoints(tmp_path)["graphcovis"]
    raw = tmp_path / "raw.pt"
    with open(raw, "wb") as f:
        pickle.dump({"x": 1}, f, protocol=4)
    from PIL import Image

    for i in range(2):
        Image.new("RGB", (64, 32), (i, 0, 0)).save(tmp_path / f"p{i}.jpg")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "last.pt").write_bytes(raw.read_bytes())
    gc = ["-m", "graph_covis_pyg"]
    commands = [
        gc + ["evaluate", str(raw), "--data", str(data)],
        gc + ["export", str(raw), "--out", str(tmp_path / "e.pt"), "--data", str(data)],
        gc + ["predict", str(tmp_path / "p0.jpg"), str(tmp_path / "p1.jpg"), "--checkpoint", str(raw)],
        gc + ["revalidate", str(raw), "--data", str(data)],
        gc + ["soup", str(raw), str(good), "--out", str(tmp_path / "soup"), "--data", str(data)],
        gc + ["train", "graphcovis", "--init-from", str(raw), "--data", str(data), "--out", str(tmp_path / "t")],
        gc + ["train", "covispose", "--resume", "--data", str(data), "--out", str(tmp_path / "run")],
    ]
    for res in _run_all(commands):
        lines = res.stderr.splitlines()
        assert res.returncode == 2 and len(lines) == 1, (res.args, res.stderr)
        assert "error:" in lines[0] and "Warning" not in res.stderr, res.stderr
    assert not (tmp_path / "soup").exists() and not (tmp_path / "t").exists() and not (tmp_path / "e.pt").exists()


def test_init_from_a_checkpoint_of_another_model_config_is_one_line_before_any_work(tmp_path, capsys, monkeypatch):
    from graph_covis_pyg.synthetic import generate_dataset
    from graph_covis_pyg.training import loop
    from graph_covis_pyg.weights import shipped_checkpoint

    data = generate_dataset(tmp_path / "data", 3, 0, width=16, progress=False)
    monkeypatch.setattr(loop, "train", lambda *a, **k: pytest.fail("trained"))
    argv = ["train", "graphcovis", "--init-from", str(shipped_checkpoint("graphcovis")), "--preset", "lite0",
            "--data", str(data), "--out", str(tmp_path / "r")]
    assert main(argv) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("graph-covis train: error: ") and "model_config differs" in line
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("flag,value", [("--init-from", "x.pt"), ("--init-lr-scale", "0.5"),
                                        ("--grown-lr-scale", "2"), ("--group-sizes", "4,5")])
def test_covispose_refuses_the_graph_covis_options_it_would_ignore(capsys, flag, value):
    with pytest.raises(SystemExit) as info:
        main(["train", "covispose", flag, value, "--data", "d", "--out", "o"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert f"error: {flag} applies to train graphcovis only" in err


@pytest.mark.parametrize("command", ["evaluate", "export", "soup", "train"])
@pytest.mark.parametrize("out", ["/proc/x/o", "INPUT"])
def test_unwritable_or_input_outputs_fail_before_the_work(tmp_path, capsys, monkeypatch, command, out):
    import graph_covis_pyg.training as training
    from graph_covis_pyg.synthetic import generate_dataset
    from graph_covis_pyg.testing import save_tiny_checkpoints
    from graph_covis_pyg.training import export, loop, soup

    for mod, name in ((training, "evaluate_checkpoint"), (training, "train"), (loop, "train"),
                      (export, "export_checkpoint"), (soup, "make_soup")):
        monkeypatch.setattr(mod, name, lambda *a, **k: pytest.fail("the work started"))
    data = generate_dataset(tmp_path / "data", 3, 0, width=16, progress=False)
    ckpts = save_tiny_checkpoints(tmp_path, suffix="")
    ckpt = str(ckpts["graphcovis"])
    if out == "INPUT":  # an output that is an input: the checkpoint itself, or its run folder
        out = ckpt if command in ("evaluate", "export") else str(tmp_path)
        if command == "train":
            (tmp_path / "best.pt").write_bytes(b"")
            os.replace(ckpt, tmp_path / "best.pt")
            ckpt = str(tmp_path / "best.pt")
        if command == "soup":
            os.replace(ckpt, tmp_path / "best.pt")
            ckpt = str(tmp_path / "best.pt")
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    argv = {"evaluate": ["evaluate", ckpt, "--data", str(data), "--json", out + ".json" if out.startswith("/proc")
                         else out],
            "export": ["export", ckpt, "--out", out if not out.startswith("/proc") else out + ".pt", "--data", str(data)],
            "soup": ["soup", ckpt, str(ckpts["covispose"]), "--out", out, "--data", str(data)],
            "train": ["train", "graphcovis", "--init-from", ckpt, "--data", str(data), "--out", out]}[command]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert ("cannot write there" in err) if out.startswith("/proc") else ("input" in err or "exists" in err), err
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")} == before


def test_ctrl_c_is_one_line_and_exit_130(capsys, monkeypatch):
    import graph_covis_pyg.predict_cli as predict_cli

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(predict_cli, "run_predict", interrupted)
    assert main(["predict", "a.jpg", "b.jpg"]) == 130
    assert capsys.readouterr().err == "graph-covis predict: interrupted\n"


def test_synthetic_width_is_capped_up_front_with_a_reason_and_no_folder(tmp_path, capsys):
    from datasets.synthetic import MAX_WIDTH, main as synthetic_main

    with pytest.raises(SystemExit) as info:
        synthetic_main(["--out", str(tmp_path / "o"), "--homes", "1", "--seed", "0", "--width", "100000"])
    assert info.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert f"<= {MAX_WIDTH}, got '100000' (rendering needs about" in line
    assert not (tmp_path / "o").exists()


def test_warnings_of_a_command_are_one_line_each(monkeypatch, capsys):
    """A warning while a command runs (e.g. a ZInD floor skipped for its null scale) is one
    ``graph-covis COMMAND: warning: ...`` line, not Python's two with a file and source line."""
    import warnings

    from graph_covis_pyg import cli

    def run(args):
        warnings.warn("ZInD tour 000: floor floor_01 has no metric scale\n  (null); skipping that floor", UserWarning)
        return 0

    monkeypatch.setattr(cli, "_run_evaluate", run)
    before = warnings.showwarning
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        assert cli.main(["evaluate", "x.pt", "--data", "d"]) == 0
    err = capsys.readouterr().err
    assert err.splitlines() == ["graph-covis evaluate: warning: ZInD tour 000: floor floor_01 has no metric scale "
                                "(null); skipping that floor"]
    assert warnings.showwarning is before  # restored after the command
