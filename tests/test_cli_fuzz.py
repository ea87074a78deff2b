"""Seeded fuzzing of the command lines: random bad values for every option of every subcommand,
random damaged images and tours.

Every case must exit with code 2, print exactly one error line on stderr (argparse's usage block
allowed before it), no traceback and no warning, and change no file (the fixture folder is
snapshotted: names, sizes, mtimes and sha256). The cases run in this process through each
command's ``main`` (imports paid once); Ctrl-C and warnings that only a fresh interpreter shows
run as a few subprocesses.
"""
from __future__ import annotations

import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

REPO = Path(__file__).resolve().parents[1]
SEED = 45


# ---------------------------------------------------------------------------
# Fixture: a folder with everything a command reads, good and damaged
# ---------------------------------------------------------------------------
def _damaged_images(d: Path, rng: random.Random) -> list[str]:
    """Random damaged panoramas: truncated, corrupted headers, wrong aspect, tiny, float, folder, FIFO."""
    good = (d / "p0.jpg").read_bytes()
    names = []
    for i in range(3):  # truncated inside the header, or bytes flipped in it
        cut = rng.randrange(2, 60)
        (d / f"trunc{i}.jpg").write_bytes(good[:cut])
        flipped = bytearray(good)
        for _ in range(4):
            flipped[rng.randrange(0, 12)] ^= 0xFF
        (d / f"flip{i}.jpg").write_bytes(bytes(flipped))
        names += [f"trunc{i}.jpg", f"flip{i}.jpg"]
    (d / "text.jpg").write_text("not an image\n")
    w = rng.randrange(40, 90)
    Image.new("RGB", (w, w // 3 + 1)).save(d / "aspect.png")
    Image.new("RGB", (2, 1)).save(d / "tiny.png")
    Image.new("RGB", (16, 8)).save(d / "small.png")  # 2:1, below any model's input
    Image.fromarray(np.zeros((32, 64), np.float32)).save(d / "float.tif")
    (d / "folder.jpg").mkdir()
    os.mkfifo(d / "fifo.jpg")
    (d / "empty.jpg").write_bytes(b"")
    names += ["text.jpg", "aspect.png", "tiny.png", "small.png", "float.tif", "folder.jpg", "fifo.jpg", "empty.jpg",
              "missing.jpg"]
    return names


def _damaged_roots(d: Path, data: Path, rng: random.Random) -> list[str]:
    """Copies of the data root with every tour damaged the same random way."""
    import shutil

    edits = {
        "dotdot": lambda n, j: n.__setitem__("image_path", "../" * rng.randrange(2, 5) + "p0.jpg"),
        "absolute": lambda n, j: n.__setitem__("image_path", str(d / "p0.jpg")),
        "no_image_path": lambda n, j: n.pop("image_path"),
        "string_height": lambda n, j: n.__setitem__("camera_height", "tall"),
        "zero_scale": lambda n, j: n["floor_plan_transformation"].__setitem__("scale", 0),
        "huge_scale": lambda n, j: j.__setitem__("scale_meters_per_coordinate",
                                                 {k: 10.0 ** rng.randrange(300, 308) for k in j["scale_meters_per_coordinate"]}),
        "two_vertices": lambda n, j: n["layout_complete"].__setitem__("vertices", [[0, 0], [1, 1]]),
        "nan_rotation": lambda n, j: n["floor_plan_transformation"].__setitem__("rotation", float("nan")),
    }
    names = []
    for name, edit in edits.items():
        root = d / f"root_{name}"
        shutil.copytree(data, root)
        for tour in sorted(p for p in root.iterdir() if p.is_dir()):
            path = tour / "zind_data.json"
            j = json.loads(path.read_text())
            for floor in j["merger"].values():
                for room in floor.values():
                    for partial in room.values():
                        for node in partial.values():
                            edit(node, j)
            path.write_text(json.dumps(j))
        names.append(root.name)
    root = d / "root_malformed"
    shutil.copytree(data, root)
    for tour in sorted(p for p in root.iterdir() if p.is_dir()):
        text = (tour / "zind_data.json").read_text()
        (tour / "zind_data.json").write_text(text[: rng.randrange(1, len(text) - 1)])
    names.append(root.name)
    return names


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> dict:
    import torch

    from graph_covis_pyg.synthetic import generate_dataset
    from graph_covis_pyg.testing import save_tiny_checkpoints

    rng = random.Random(SEED)
    d = tmp_path_factory.mktemp("fuzz")
    data = generate_dataset(d / "data", 3, 0, width=16, progress=False)
    ckpts = save_tiny_checkpoints(d, suffix="")
    npr = np.random.default_rng(SEED)
    for i in range(3):
        Image.fromarray(npr.integers(0, 256, (32, 64, 3), dtype=np.uint8)).save(d / f"p{i}.jpg")
    os.symlink(d / "p0.jpg", d / "p0_link.jpg")
    (d / "afile.txt").write_text("x")
    (d / "cfg_bad.toml").write_text("[train\nlr = ")
    (d / "cfg_key.toml").write_text("[train]\nno_such_key = 1\n")
    (d / "cfg_range.toml").write_text("[model]\nnum_layers = -1\n")
    blob = (d / "graphcovis.pt").read_bytes()
    (d / "truncated.pt").write_bytes(blob[: rng.randrange(100, len(blob) // 2)])
    (d / "text.pt").write_text("not a checkpoint")
    (d / "empty.pt").write_bytes(b"")
    ck = torch.load(d / "graphcovis.pt", weights_only=True)
    name = rng.choice([k for k, v in ck["model"].items() if v.is_floating_point()])
    ck["model"][name] = torch.full_like(ck["model"][name], float("nan"))
    torch.save(ck, d / "nan.pt")
    (d / "ckdir").mkdir()
    images = _damaged_images(d, rng)
    roots = _damaged_roots(d, data, rng)
    return {"dir": d, "data": str(data), "g": str(ckpts["graphcovis"]), "c": str(ckpts["covispose"]),
            "images": images, "roots": roots,
            "bad_ckpts": ["truncated.pt", "text.pt", "empty.pt", "nan.pt", "missing.pt", "ckdir", "p0.jpg"]}


def _snapshot(folder: Path) -> dict[str, tuple]:
    """Every entry under ``folder``: files by size, mtime and sha256, links by target, folders by
    name (a folder's mtime changes when a command probes it for writing, which writes no file)."""
    out: dict[str, tuple] = {}
    for p in sorted(folder.rglob("*")):
        if p.is_symlink():
            out[str(p.relative_to(folder))] = ("link", os.readlink(p))
        elif p.is_file():
            st = p.stat()
            out[str(p.relative_to(folder))] = (st.st_size, st.st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
        else:
            out[str(p.relative_to(folder))] = ("folder" if p.is_dir() else "special",)
    return out


# ---------------------------------------------------------------------------
# Random bad values
# ---------------------------------------------------------------------------
def _bad_ints(rng: random.Random, minimum: int) -> list[str]:
    return [str(minimum - rng.randrange(1, 1000)), rng.choice(["nan", "1.5", "x", "", "1e3", "0x10", "--"])]


def _bad_floats(rng: random.Random) -> list[str]:
    return [rng.choice(["nan", "inf", "-inf", "NaN", "1e999"]), rng.choice(["x", "", "1,5", "--1"]),
            str(-rng.uniform(0.001, 100))]


def _bad_outputs(rng: random.Random, w: dict, *, folder: bool = False) -> list[str]:
    d = w["dir"]
    inputs = ["afile.txt"] if folder else [rng.choice(["p0.jpg", "p0_link.jpg"])]
    return [f"/proc/{rng.randrange(10**6)}/out" + ("" if folder else ".json"), str(d / "afile.txt" / "o"),
            *(str(d / name) for name in inputs)]


def _cases(w: dict) -> list[tuple[str, list[str]]]:
    """``(command, argv)`` pairs: a valid base command with one option replaced by a bad value."""
    rng = random.Random(SEED)
    d, data, g, c = w["dir"], w["data"], w["g"], w["c"]
    img = lambda name: str(d / name)  # noqa: E731
    cases: list[tuple[str, list[str]]] = []

    def add(cmd: str, base: list[str], option: str, values: list[str]) -> None:
        for v in values:
            cases.append((cmd, [*base, option, v] if option else [*base, v]))

    # graph-covis train
    train = ["train", "graphcovis", "--data", data, "--out", str(d / "run")]
    for opt, minimum in (("--epochs", 1), ("--epoch-size", 1), ("--batch-size", 1), ("--warmup-steps", 0),
                         ("--val-groups", 1), ("--workers", 0), ("--seed", 0), ("--val-seed", 0)):
        add("gc", train, opt, _bad_ints(rng, minimum))
    for opt in ("--lr", "--init-lr-scale", "--grown-lr-scale"):
        add("gc", train, opt, _bad_floats(rng))
    add("gc", train, "--group-sizes", ["1,2", "3,x", str(rng.randrange(6, 99))])
    add("gc", train, "--val-group-sizes", ["0", "9"])
    add("gc", train, "--preset", ["gpu", "CPU"])
    add("gc", train, "--init-from", [img(n) for n in rng.sample(w["bad_ckpts"], 4)])
    add("gc", train, "--config", [img("cfg_bad.toml"), img("cfg_key.toml"), img("cfg_range.toml"), img("nope.toml")])
    keys = ["model.num_layers", "model.nhead", "model.max_nodes", "model.feature.num_columns", "model.feature.dropout",
            "model.feature.image_height", "loss.beta_r", "loss.beta_match", "train.adam_eps", "train.grad_clip",
            "train.min_pair_score", "train.feature_variants", "model.pose_input", "train.kind"]
    add("gc", train, "--set", [f"{k}={rng.choice(['-3', 'nan', '-0.5', '1e999', '[]', 'x'])}" for k in keys]
        + ["model.no_such=1", "nosection=1", "train.lr", "=1"])
    add("gc", ["train", "graphcovis", "--data", data], "--out", _bad_outputs(rng, w, folder=True))
    add("gc", ["train", "graphcovis", "--out", str(d / "run")], "--data",
        [str(d / "missing"), img("afile.txt"), *(img(r) for r in rng.sample(w["roots"], 3))])
    add("gc", ["train", "covispose", "--data", data, "--out", str(d / "run")], "--init-from", [c])
    add("gc", ["train", "covispose", "--data", data, "--out", str(d / "run")], "--group-sizes", ["3,4"])
    add("gc", ["train", "covispose", "--data", data, "--out", str(d / "run")], "--resume", [])
    cases.append(("gc", ["train", "covispose", "--data", data, "--out", str(d / "run"), "--resume"]))
    cases.append(("gc", ["train", "tensorflow", "--data", data, "--out", str(d / "run")]))
    # graph-covis evaluate
    evaluate = ["evaluate", g, "--data", data]
    add("gc", evaluate, "--val-groups", _bad_ints(rng, 1))
    add("gc", evaluate, "--seed", ["x", "1.5"])
    add("gc", evaluate, "--json", _bad_outputs(rng, w) + [g])
    add("gc", ["evaluate", "--data", data], "", [img(n) for n in w["bad_ckpts"]])
    add("gc", ["evaluate", g, "--data"], "", [str(d / "missing"), *(img(r) for r in w["roots"])])
    # graph-covis export
    export = ["export", g, "--out", str(d / "e.pt"), "--data", data]
    add("gc", export, "--dtype", ["int8", "float64"])
    add("gc", export, "--synthetic", ["1,2", "a,b,c", "1,2,3,4,5"])
    add("gc", export, "--style", ["real", "fancy"])
    add("gc", ["export", g, "--data", data], "--out", _bad_outputs(rng, w) + [g, str(d / "e.json")])
    add("gc", ["export", "--out", str(d / "e.pt"), "--data", data], "", [img(n) for n in rng.sample(w["bad_ckpts"], 4)])
    # graph-covis revalidate
    add("gc", ["revalidate", "--data", data], "", [img(n) for n in rng.sample(w["bad_ckpts"], 3)] + [g])
    # graph-covis soup
    add("gc", ["soup", g, c, "--data", data], "--out", _bad_outputs(rng, w, folder=True))
    add("gc", ["soup", "--out", str(d / "s"), "--data", data], "", [g])
    add("gc", ["soup", g, "--out", str(d / "s"), "--data", data], "", [img(n) for n in rng.sample(w["bad_ckpts"], 3)])
    add("gc", ["soup", g, g, "--out", str(d / "s"), "--data"], "", [str(d / "missing"), img("afile.txt")])
    # graph-covis predict
    predict = ["predict", img("p0.jpg"), img("p1.jpg"), "--checkpoint", g]
    add("gc", predict, "--method", ["best", "GREEDY"])
    add("gc", predict, "--knn", _bad_ints(rng, 1))
    add("gc", predict, "--camera-height", _bad_floats(rng) + ["0"])
    add("gc", predict, "--device", ["tpu", "cuda:9"])
    add("gc", predict, "--origins", ["mean"])
    add("gc", predict, "--json", _bad_outputs(rng, w) + [img("p1.jpg"), g])
    add("gc", predict, "--plot", _bad_outputs(rng, w) + [img("o.xyz")])
    add("gc", ["predict", img("p0.jpg"), img("p1.jpg")], "--checkpoint", [img(n) for n in w["bad_ckpts"]])
    add("gc", ["predict", img("p0.jpg"), "--checkpoint", g], "", [img(n) for n in w["images"]])
    cases.append(("gc", ["predict", img("p0.jpg"), "--checkpoint", g]))
    cases.append(("gc", ["predict", img("p0.jpg"), img("p0_link.jpg"), "--checkpoint", g]))
    cases.append(("gc", ["predict", img("p0.jpg"), img("p1.jpg"), "--checkpoint", g, "--knn", "2", "--method", "pgo"]))
    cases.append(("gc", ["frobnicate"]))
    # python -m datasets.synthetic
    syn = ["--out", str(d / "syn"), "--homes", "1", "--seed", "0", "--width", "16"]
    for opt, minimum in (("--homes", 1), ("--seed", 0), ("--workers", 1), ("--partition-homes", 1)):
        add("syn", syn, opt, _bad_ints(rng, minimum))
    add("syn", syn, "--width", ["7", "9", str(rng.randrange(4097, 10**6) // 2 * 2), "x"])
    add("syn", syn, "--partition-homes", ["2"])
    add("syn", syn, "--splits", ["dev"])
    add("syn", syn, "--style", ["photo"])
    add("syn", ["--homes", "1", "--seed", "0", "--width", "16"], "--out", [img("afile.txt"), f"/proc/{rng.randrange(10**6)}/o", data])
    # python -m benchmarks.zind: bad values that argument parsing alone refuses
    zind = ["--smoke", "--out", str(d / "bench")]
    for opt, minimum in (("--groups-per-size", 1), ("--homes", 3), ("--threads", 1)):
        add("zind", zind, opt, _bad_ints(rng, minimum))
    add("zind", zind, "--width", ["7", "x"])
    add("zind", zind, "--seed", ["x"])
    add("zind", zind, "--preset", ["gpu"])
    add("zind", zind, "--split", ["dev"])
    add("zind", zind, "--device", ["tpu"])
    add("zind", zind, "--origins", ["mean"])
    add("zind", zind, "--matching", ["maybe"])
    add("zind", ["--smoke", "--zind-root", str(d), "--out", str(d / "bench")], "--homes", ["4"])
    return cases


# Cases that refuse only once benchmarks.zind checks its --out with io.check_output_path.
def _zind_out_cases(w: dict) -> list[list[str]]:
    d = w["dir"]
    return [
        ["--smoke", "--out", w["data"], "--data-dir", w["data"]],  # publishing would replace the data
        ["--smoke", "--out", str(d / "bench"), "--data-dir", str(d / "bench" / "data")],  # data inside --out
        ["--smoke", "--out", str(d / "ckdir"), "--checkpoint-dir", str(d / "ckdir")],
        ["--smoke", "--out", f"/proc/{random.Random(SEED).randrange(10**6)}/bench"],
    ]


def _run(command: str, argv: list[str], capsys) -> tuple[int, str]:
    from benchmarks import zind
    from datasets import synthetic
    from graph_covis_pyg import cli

    main = {"gc": cli.main, "syn": synthetic.main, "zind": zind.main}[command]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")  # every warning counts (the entry point's own filters come first)
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
    err = capsys.readouterr().err
    for w in caught:  # what the terminal would show
        err += warnings.formatwarning(w.message, w.category, w.filename, w.lineno)
    return code, err


def _one_error_line(err: str) -> list[str]:
    """The stderr lines that are not argparse's usage block."""
    lines = err.splitlines()
    if lines and lines[0].startswith("usage:"):
        lines = lines[1:]
        while lines and lines[0].startswith(" "):
            lines = lines[1:]
    return lines


def test_random_bad_input_exits_2_with_one_line_and_changes_nothing(work, capsys, monkeypatch):
    from graph_covis_pyg.training import loop

    # None of these may reach training; if one did, it must fail here, not train for minutes.
    monkeypatch.setattr(loop, "train", lambda *a, **k: pytest.fail("a bad input reached training"))
    monkeypatch.setenv("GRAPH_COVIS_CHECKPOINT_DIR", str(work["dir"] / "no_shipped"))
    monkeypatch.chdir(work["dir"])
    cases = _cases(work)
    assert len(cases) > 200
    before = _snapshot(work["dir"])
    t0 = time.time()
    failures = []
    for command, argv in cases:
        code, err = _run(command, argv, capsys)
        lines = _one_error_line(err)
        ok = (code == 2 and len(lines) == 1 and "error:" in lines[0] and "Traceback" not in err
              and "Warning" not in err)
        if not ok:
            failures.append(f"{command} {' '.join(argv)}\n  -> exit {code}, stderr: {err!r}")
    assert not failures, f"{len(failures)} of {len(cases)} cases:\n" + "\n".join(failures[:20])
    after = _snapshot(work["dir"])
    assert after == before, {k: (before.get(k), after.get(k)) for k in set(before) | set(after)
                             if before.get(k) != after.get(k)}
    assert time.time() - t0 < 60


def test_benchmark_out_that_holds_or_is_an_input_is_refused_before_work(work, capsys, monkeypatch):
    from benchmarks import zind

    monkeypatch.setattr(zind, "run", lambda *a, **k: pytest.fail("the benchmark started"))
    before = _snapshot(work["dir"])
    for argv in _zind_out_cases(work):
        code, err = _run("zind", argv, capsys)
        lines = _one_error_line(err)
        assert code == 2 and len(lines) == 1 and "--out" in lines[0], (argv, err)
    assert _snapshot(work["dir"]) == before


# ---------------------------------------------------------------------------
# What only a fresh process shows: Ctrl-C, warnings before the first filter
# ---------------------------------------------------------------------------
def _env() -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    env.pop("PYTHONWARNINGS", None)
    return env


def test_ctrl_c_during_a_command_is_one_line_and_exit_130(work):
    """SIGINT once torch is loaded (the command is at work): no traceback, one line, 130."""
    d = work["dir"]
    commands = [
        ["-m", "graph_covis_pyg", "predict", str(d / "p0.jpg"), str(d / "p1.jpg"), str(d / "p2.jpg"),
         "--checkpoint", work["g"]],
        ["-m", "graph_covis_pyg", "predict", str(d / "p0.jpg"), str(d / "p1.jpg"), str(d / "p2.jpg"),
         "--method", "pgo", "--checkpoint", work["c"]],
    ]
    for argv in commands:
        p = subprocess.Popen([sys.executable, *argv], cwd=REPO, env=_env(), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
        deadline = time.time() + 60
        while p.poll() is None and time.time() < deadline:
            try:
                if "libtorch" in Path(f"/proc/{p.pid}/maps").read_text():
                    break
            except OSError:
                break
            time.sleep(0.05)
        time.sleep(0.3)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=120)
        if p.returncode == 0:  # finished before the signal: nothing to check on this machine
            continue
        assert p.returncode == 130, (argv, err)
        assert err.splitlines() == [f"graph-covis {argv[2]}: interrupted"], err


def test_train_errors_and_raw_pickles_print_no_warning_before_the_error_line(work, tmp_path):
    import pickle

    raw = tmp_path / "raw.pt"
    with open(raw, "wb") as f:
        pickle.dump({"x": 1}, f, protocol=4)
    commands = [
        ["-m", "graph_covis_pyg", "train", "covispose", "--data", work["data"], "--out", str(work["dir"] / "afile.txt")],
        ["-m", "graph_covis_pyg", "evaluate", str(raw), "--data", work["data"]],
    ]
    procs = [subprocess.Popen([sys.executable, *c], cwd=REPO, env=_env(), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for c in commands]
    for c, p in zip(commands, procs):
        _, err = p.communicate(timeout=180)
        assert p.returncode == 2 and len(err.splitlines()) == 1 and "Warning" not in err, (c, err)
