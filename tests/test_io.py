"""Atomic writes (:mod:`graph_covis_pyg.io`): content, failure, permissions, SIGKILL, folders."""
from __future__ import annotations

import json
import os
import random
import re
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from graph_covis_pyg.io import (
    TMP_SUFFIX,
    atomic_open,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    cleanup_partials,
    default_file_mode,
    replace_dir,
    sync_tree,
)


def _debris(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(TMP_SUFFIX))


def test_writers_write_the_content_and_create_the_folder(tmp_path):
    atomic_write_bytes(tmp_path / "a" / "b.bin", b"\x00\x01")
    atomic_write_bytes(tmp_path / "c.bin", lambda f: f.write(b"via callback"))
    atomic_write_text(tmp_path / "t.txt", "héllo\n")
    atomic_write_json(tmp_path / "v.json", {"x": [1, 2]})
    assert (tmp_path / "a" / "b.bin").read_bytes() == b"\x00\x01"
    assert (tmp_path / "c.bin").read_bytes() == b"via callback"
    assert (tmp_path / "t.txt").read_bytes() == "héllo\n".encode()
    assert json.loads((tmp_path / "v.json").read_text()) == {"x": [1, 2]}
    assert (tmp_path / "v.json").read_text().endswith("\n")
    atomic_write_text(tmp_path / "t.txt", "shorter")  # replaces, does not append or leave a tail
    assert (tmp_path / "t.txt").read_text() == "shorter"
    assert _debris(tmp_path) == [] and _debris(tmp_path / "a") == []


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_a_failing_writer_leaves_the_old_file_and_no_temporary_file(tmp_path, exc):
    path = tmp_path / "f.txt"
    path.write_text("old complete content")
    with pytest.raises(exc):
        with atomic_open(path, "w") as f:
            f.write("new partial")
            f.flush()
            raise exc("midway")
    assert path.read_text() == "old complete content"
    assert _debris(tmp_path) == []
    with pytest.raises(ValueError):  # a callback that fails midway, via the one-call writer
        atomic_write_bytes(path, lambda f: (f.write(b"partial"), json.loads("{")))
    assert path.read_text() == "old complete content" and _debris(tmp_path) == []


def test_no_destination_is_created_when_the_first_write_fails(tmp_path):
    with pytest.raises(RuntimeError):
        with atomic_open(tmp_path / "new.bin") as f:
            f.write(b"x")
            raise RuntimeError
    assert list(tmp_path.iterdir()) == []


def test_mode_bits_follow_the_umask_or_the_caller(tmp_path):
    old = os.umask(0o027)
    try:
        assert default_file_mode() == 0o640
        atomic_write_text(tmp_path / "umask.txt", "x")
        atomic_write_text(tmp_path / "explicit.txt", "x", file_mode=0o600)
        assert os.umask(0o027) == 0o027  # reading the umask leaves it unchanged
    finally:
        os.umask(old)
    # mkstemp alone would give 0o600: the file must be as readable as one made by open()
    assert stat.S_IMODE((tmp_path / "umask.txt").stat().st_mode) == 0o640
    assert stat.S_IMODE((tmp_path / "explicit.txt").stat().st_mode) == 0o600


def test_bad_mode_is_refused(tmp_path):
    with pytest.raises(ValueError, match="mode"):
        with atomic_open(tmp_path / "x", "a"):
            pass
    assert list(tmp_path.iterdir()) == []


REPO = Path(__file__).resolve().parents[1]

# A writer killed with SIGKILL at a random moment, many times, paying the imports once: a server
# process runs SETUP, then on each "go" line forks a child that calls write(gen) for gen = 0, 1,
# ... forever (printing "ready" after the first complete write), prints the child's pid and
# reaps it once the test has killed it.
_FORK_SERVER = """
import os, sys
{setup}
for line in sys.stdin:
    pid = os.fork()
    if pid == 0:
        gen = 0
        while True:
            write(gen)
            if gen == 0:
                print("ready", flush=True)
            gen += 1
    print(pid, flush=True)
    os.waitpid(pid, 0)
    print("dead", flush=True)
"""


def kill_writer_at_random(tmp_path: Path, setup: str, check, *, rounds: int, seed: int, max_delay_s: float) -> None:
    """Run ``write(gen)`` (defined by the Python code ``setup``) in a fresh process ``rounds``
    times, SIGKILL it a seeded random time after its first complete write, and call ``check()``
    on what it left each time: the kill-during-write test of every writer of the package."""
    script = tmp_path / "killed_writer.py"
    script.write_text(_FORK_SERVER.format(setup=textwrap.dedent(setup)))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
           "OMP_NUM_THREADS": "1"}
    server = subprocess.Popen([sys.executable, str(script)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True, env=env, cwd=tmp_path)
    rng = random.Random(seed)
    try:
        for _ in range(rounds):
            server.stdin.write("go\n")
            server.stdin.flush()
            pid = int(server.stdout.readline())
            try:
                assert server.stdout.readline().strip() == "ready"
                time.sleep(rng.uniform(0.0, max_delay_s))
            finally:
                os.kill(pid, signal.SIGKILL)
            assert server.stdout.readline().strip() == "dead"
            check()
    finally:
        server.kill()
        server.wait(timeout=30)


def test_sigkill_at_a_random_moment_leaves_the_old_or_the_new_complete_file(tmp_path):
    size = 4 << 20  # 4 MiB: a write takes long enough to be killed midway
    path = tmp_path / "data" / "big.bin"
    setup = f"""
        from graph_covis_pyg.io import atomic_open

        def write(gen):
            block = bytes([gen % 251]) * (1 << 16)
            with atomic_open({str(path)!r}, "wb", fsync=gen % 2 == 0) as f:
                for _ in range({size} // len(block)):
                    f.write(block)
    """

    def check():
        data = path.read_bytes()
        assert len(data) == size, "a partial file is visible under the real name"
        assert data.count(data[:1]) == size, "the file mixes two writes"
        # A killed writer cannot remove its temporary file; only those carry the temporary name.
        assert all(p.name.startswith(".big.bin.") for p in path.parent.iterdir() if p != path)

    kill_writer_at_random(tmp_path, setup, check, rounds=6, seed=0, max_delay_s=0.4)
    # Old temporary files are removed; a fresh one (a writer at work) is kept.
    leftover = sorted(path.parent.glob(f".big.bin.*{TMP_SUFFIX}"))
    fresh = path.parent / f".big.bin.live{TMP_SUFFIX}"
    fresh.write_bytes(b"in progress")
    for p in leftover:
        os.utime(p, (time.time() - 7200,) * 2)
    assert sorted(cleanup_partials(path.parent)) == leftover
    assert sorted(p.name for p in path.parent.iterdir()) == sorted(["big.bin", fresh.name])
    assert len(path.read_bytes()) == size


def test_cleanup_partials_by_name_and_missing_folder(tmp_path):
    for name in (".a.pt.x1.tmp", ".b.pt.x2.tmp", "a.pt", ".tmp-0001"):
        (tmp_path / name).write_text("x")
    assert [p.name for p in cleanup_partials(tmp_path, "a.pt", min_age_s=0)] == [".a.pt.x1.tmp"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".b.pt.x2.tmp", ".tmp-0001", "a.pt"]
    assert cleanup_partials(tmp_path / "missing") == []


def test_replace_dir_swaps_a_finished_folder_into_place(tmp_path):
    dst = tmp_path / "0001"
    for content in ("first", "second"):
        src = tmp_path / ".tmp-0001"
        (src / "panos").mkdir(parents=True)
        (src / "panos" / "a.jpg").write_text(content)
        (src / "zind_data.json").write_text("{}")
        sync_tree(src)
        assert replace_dir(src, dst) == dst
        assert (dst / "panos" / "a.jpg").read_text() == content
        assert sorted(p.name for p in tmp_path.iterdir()) == ["0001"]  # no staging or old copy left


def test_replace_dir_keeps_the_old_folder_when_the_move_fails(tmp_path, monkeypatch):
    dst = tmp_path / "0001"
    dst.mkdir()
    (dst / "old.txt").write_text("old")
    src = tmp_path / ".tmp-0001"
    src.mkdir()
    (src / "new.txt").write_text("new")

    def failing(a, b):
        raise OSError("disk trouble")

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(OSError, match="disk trouble"):
        replace_dir(src, dst)
    monkeypatch.undo()
    assert (dst / "old.txt").read_text() == "old" and (src / "new.txt").is_file()


# The package's writers, each killed at random moments: what is on disk under the real name is
# always one complete write (the old or the new one), never a partial one or a mix.
def test_a_killed_save_checkpoint_leaves_a_complete_checkpoint(tmp_path):
    path = tmp_path / "run" / "last.pt"
    setup = f"""
        import torch
        from graph_covis_pyg.models.checkpoint import save_checkpoint

        def write(gen):
            save_checkpoint({str(path)!r}, {{"kind": "covispose", "gen": gen,
                                              "model": {{"w": torch.full((1 << 20,), float(gen))}}}})
    """
    seen = set()

    def check():
        from graph_covis_pyg.models.checkpoint import load_checkpoint

        ckpt = load_checkpoint(path, weights=False)  # loads: not truncated
        w = ckpt["model"]["w"]
        assert w.shape == (1 << 20,) and bool((w == ckpt["gen"]).all()), "a checkpoint mixing two writes"
        seen.add(ckpt["gen"])
        assert all(p.name.startswith(".last.pt.") for p in path.parent.iterdir() if p != path)

    kill_writer_at_random(tmp_path, setup, check, rounds=4, seed=1, max_delay_s=0.5)
    assert len(seen) > 1  # the kills landed at different points, not always before the second write


def test_a_killed_image_cache_leaves_only_complete_entries(tmp_path):
    import numpy as np
    from PIL import Image

    from graph_covis_pyg.data.cache import ImageCache
    from graph_covis_pyg.data.images import load_pano

    img = tmp_path / "pano.png"
    Image.fromarray(np.random.default_rng(0).integers(0, 256, (256, 512, 3), dtype=np.uint8)).save(img)
    cache_dir = tmp_path / "cache"
    setup = f"""
        import os
        from pathlib import Path
        from graph_covis_pyg.data.cache import ImageCache

        def write(gen):
            for p in Path({str(cache_dir)!r}).glob("*.npy"):
                p.unlink()  # force a new write of the entry
            ImageCache(256, {str(cache_dir)!r}).load({str(img)!r})
    """
    want = load_pano(img, 256)

    def check():
        entries = list(cache_dir.glob("*.npy"))
        assert len(entries) <= 1
        for e in entries:  # a visible entry is complete and right
            assert np.array_equal(np.load(e), want)
        assert np.array_equal(ImageCache(256, cache_dir).load(img), want)  # a missing one is rebuilt
        assert all(p.name.endswith(TMP_SUFFIX) for p in cache_dir.iterdir() if p.suffix != ".npy")

    kill_writer_at_random(tmp_path, setup, check, rounds=4, seed=2, max_delay_s=0.2)


def test_a_killed_write_tour_leaves_the_old_or_the_new_complete_tour(tmp_path):
    import hashlib

    root = tmp_path / "data"
    setup = f"""
        import numpy as np
        from graph_covis_pyg.synthetic.layouts import FloorLayout, HomeLayout, SpaceLayout
        from graph_covis_pyg.synthetic.writer import pano_ids, write_tour

        space = SpaceLayout(walls=np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]]), occluders=[],
                            openings=[], ceiling_height=2.7, poses=np.array([[1.0, 1.0, 0.0], [3.0, 2.0, 1.0]]),
                            camera_heights=np.array([1.5, 1.5]), partial_rooms=[[0, 1]], label="room", shape="rect")
        home = HomeLayout([FloorLayout([space], 2.0)])
        ids = [p for floor in pano_ids(home) for s in floor for p in s]

        def write(gen):
            jpegs = {{p: bytes([gen % 251, i]) * (1 << 19) for i, p in enumerate(ids)}}
            write_tour({str(root)!r}, "0000", home, jpegs, overwrite=True)
    """

    def complete(tour: Path) -> int:
        """The generation of a complete tour folder (every pano its json's checksum, one generation)."""
        record = json.loads((tour / "zind_data.json").read_text())
        gens = set()
        for floor in record["merger"].values():
            for room in floor.values():
                for partial in room.values():
                    for pano in partial.values():
                        data = (tour / pano["image_path"]).read_bytes()
                        assert hashlib.md5(data).hexdigest() == pano["checksum"], "a pano of another write"
                        assert len(data) == 2 << 19
                        gens.add(data[0])
        assert len(gens) == 1
        return gens.pop()

    def check():
        tour = root / "0000"
        if tour.exists():
            complete(tour)
        else:  # killed between replace_dir's two renames: the old complete tour is beside it
            complete(root / ".tmp-0000.old")
        # Anything else is a hidden folder of an unfinished write, which no reader takes.
        assert all(p.name.startswith(".tmp-") for p in root.iterdir() if p.name != "0000")

    kill_writer_at_random(tmp_path, setup, check, rounds=4, seed=3, max_delay_s=0.15)


def test_a_killed_benchmark_publish_leaves_one_runs_complete_results(tmp_path):
    import sys as _sys

    if str(REPO) not in _sys.path:
        _sys.path.insert(0, str(REPO))
    from benchmarks import zind

    out = tmp_path / "results"
    setup = f"""
        import json
        from pathlib import Path
        from benchmarks import zind

        out = Path({str(out)!r})

        def write(gen):
            staging = zind.new_staging(out)
            (staging / "figures").mkdir()
            for k in range(3):
                (staging / "figures" / f"f{{k}}.png").write_bytes(bytes([gen % 251]) * (1 << 19))
            (staging / "results.md").write_text(f"run {{gen}}\\n" * 20000)
            (staging / "results.json").write_text(json.dumps({{"run": gen, "pad": "x" * (1 << 19)}}))
            zind.publish(staging, out)
    """

    def check():
        zind.clean_stale_publish(out)  # what the next run does first
        run = json.loads((out / "results.json").read_text())["run"]
        assert (out / "results.md").read_text() == f"run {run}\n" * 20000, "results.md of another run"
        figures = sorted(p.name for p in (out / "figures").iterdir())
        assert figures == ["f0.png", "f1.png", "f2.png"]
        for f in figures:
            assert (out / "figures" / f).read_bytes() == bytes([run % 251]) * (1 << 19), "a figure of another run"
        assert [p.name for p in tmp_path.iterdir() if ".partial-" in p.name] == []  # a dead run's staging is gone

    kill_writer_at_random(tmp_path, setup, check, rounds=4, seed=4, max_delay_s=0.3)


# ---------------------------------------------------------------------------
# check_output_path: an output is never an input, and is checked before any work
# ---------------------------------------------------------------------------
def _inputs(tmp_path):
    src = tmp_path / "in.jpg"
    src.write_bytes(b"panorama")
    os.symlink(src, tmp_path / "link.jpg")
    os.link(src, tmp_path / "hard.jpg")
    return src


@pytest.mark.parametrize("name", ["in.jpg", "link.jpg", "hard.jpg", "./in.jpg", "sub/../in.jpg"])
def test_an_output_that_is_an_input_is_refused(tmp_path, name):
    from graph_covis_pyg.errors import UsageError
    from graph_covis_pyg.io import check_output_path

    src = _inputs(tmp_path)
    (tmp_path / "sub").mkdir()
    with pytest.raises(UsageError, match=f"--json {re.escape(str(tmp_path / name))}: is the input"):
        check_output_path(tmp_path / name, inputs=[src], what="--json")
    assert src.read_bytes() == b"panorama"
    assert check_output_path(tmp_path / "new.json", inputs=[src, None], what="--json") == tmp_path / "new.json"


def test_an_output_folder_refuses_inputs_among_the_files_it_writes(tmp_path):
    from graph_covis_pyg.errors import UsageError
    from graph_covis_pyg.io import check_output_path

    run = tmp_path / "run"
    run.mkdir()
    (run / "best.pt").write_bytes(b"weights")
    (run / "notes.txt").write_text("kept")
    with pytest.raises(UsageError, match="would replace the input"):
        check_output_path(run, inputs=[run / "best.pt"], folder=True, writes=("best.pt",))
    check_output_path(run, inputs=[run / "notes.txt"], folder=True, writes=("best.pt",))  # not written: fine
    with pytest.raises(UsageError, match="would replace the input"):  # the whole folder is replaced
        check_output_path(run, inputs=[run / "notes.txt"], folder=True, writes=None)
    with pytest.raises(UsageError, match="is the input"):
        check_output_path(run, inputs=[run], folder=True)
    with pytest.raises(UsageError, match="exists and is not a folder"):
        check_output_path(run / "notes.txt", folder=True)


def test_an_unwritable_or_missing_place_is_refused_before_any_work(tmp_path):
    from graph_covis_pyg.errors import UsageError
    from graph_covis_pyg.io import check_output_path

    with pytest.raises(UsageError, match="--out /proc/x/o.pt: cannot write there"):
        check_output_path("/proc/x/o.pt")
    with pytest.raises(UsageError, match="cannot write there"):
        check_output_path("/proc/x/run", folder=True)
    (tmp_path / "f").write_text("x")
    with pytest.raises(UsageError, match="is not a folder"):
        check_output_path(tmp_path / "f" / "o.json")
    with pytest.raises(UsageError, match="does not exist"):
        check_output_path(tmp_path / "a" / "b.json", make_parents=False)
    assert check_output_path(tmp_path / "a" / "b" / "c.json") == tmp_path / "a" / "b" / "c.json"
    assert not (tmp_path / "a").exists()  # checking creates nothing
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]  # and leaves no probe behind
    with pytest.raises(UsageError, match="is a folder"):
        check_output_path(tmp_path)


def test_json_is_always_standard_json(tmp_path):
    from graph_covis_pyg.io import json_safe

    with pytest.raises(ValueError):
        atomic_write_json(tmp_path / "v.json", {"x": float("nan")})
    assert not list(tmp_path.iterdir())
    record = json_safe({"a": float("nan"), "b": [1.0, float("inf"), (2, float("-inf"))], "c": "nan", "d": 3})
    assert record == {"a": None, "b": [1.0, None, [2, None]], "c": "nan", "d": 3}
    json.dumps(record, allow_nan=False)
