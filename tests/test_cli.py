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
                         "(choose from 'graphcovis', 'greedy', 'pgo', 'matches', 'hybrid')")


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
