"""Dataset generation: determinism, partition, command line, statistics, photometric labels."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from graph_covis_pyg.data.zind import read_zind_tour
from graph_covis_pyg.geometry.frames import azimuth_to_column, elevation_to_row
from graph_covis_pyg.geometry.labels import boundary_points, pair_score_matrix, pair_labels
from graph_covis_pyg.synthetic import (
    GENERATOR_VERSION,
    dataset_stats,
    format_stats,
    generate_dataset,
)
from graph_covis_pyg.synthetic.generate import (
    MANIFEST_FILE,
    PARTITION_FILE,
    make_partition,
    synthesize_home,
)

REPO = Path(__file__).resolve().parents[2]


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_gives_identical_files_whatever_the_workers(tmp_path):
    a = _files(generate_dataset(tmp_path / "a", homes=2, seed=3, width=32, progress=False))
    b = _files(generate_dataset(tmp_path / "b", homes=2, seed=3, width=32, workers=2, progress=False))
    assert a == b
    assert any(k.endswith(".jpg") for k in a) and "0001/zind_data.json" in a
    c = _files(generate_dataset(tmp_path / "c", homes=2, seed=4, width=32, progress=False))
    assert c["0000/zind_data.json"] != a["0000/zind_data.json"]
    manifest = json.loads(a[MANIFEST_FILE])
    assert manifest["generator_version"] == GENERATOR_VERSION and manifest["seed"] == 3
    # Home i does not depend on how many homes are generated.
    d = _files(generate_dataset(tmp_path / "d", homes=1, seed=3, width=32, progress=False))
    assert d["0000/zind_data.json"] == a["0000/zind_data.json"]


def test_partition_is_seeded_and_covers_every_tour_once():
    ids = [f"{i:04d}" for i in range(20)]
    part = make_partition(ids, seed=1)
    assert [len(part[k]) for k in ("train", "val", "test")] == [16, 2, 2]
    assert sorted(part["train"] + part["val"] + part["test"]) == ids
    assert make_partition(ids, seed=1) == part
    assert make_partition(ids, seed=2) != part
    assert make_partition(["0000"], seed=0) == {"train": ["0000"], "val": [], "test": []}


def test_partition_homes_adds_training_homes_and_keeps_val_and_test():
    ids = [f"{i:04d}" for i in range(40)]
    base = make_partition(ids[:20], seed=1)
    more = make_partition(ids, seed=1, partition_homes=20)
    assert more["val"] == base["val"] and more["test"] == base["test"]
    assert more["train"] == sorted(base["train"] + ids[20:])
    assert make_partition(ids, seed=1, partition_homes=40) == make_partition(ids, seed=1)
    assert make_partition(ids, seed=1)["val"] != base["val"]  # without it, the split moves


def test_partition_homes_dataset_matches_the_smaller_one_and_records_it(tmp_path):
    from graph_covis_pyg.synthetic import data_record

    small = generate_dataset(tmp_path / "s", homes=3, seed=2, width=16, progress=False)
    big = generate_dataset(tmp_path / "b", homes=5, seed=2, width=16, progress=False, partition_homes=3)
    ps, pb = (json.loads((r / PARTITION_FILE).read_text()) for r in (small, big))
    assert pb["val"] == ps["val"] and pb["test"] == ps["test"]
    assert pb["train"] == sorted(ps["train"] + ["0003", "0004"])
    fs, fb = _files(small), _files(big)
    assert all(fb[k] == v for k, v in fs.items() if k.startswith("000"))  # the same homes, byte for byte
    assert data_record(big)["synthetic"]["partition_homes"] == 3
    assert "partition_homes" not in data_record(small)["synthetic"]
    with pytest.raises(ValueError, match="partition_homes"):
        generate_dataset(tmp_path / "x", homes=3, seed=2, width=16, progress=False, partition_homes=4)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "datasets.synthetic", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    "args",
    [
        ["--homes", "0", "--seed", "0"],
        ["--homes", "-3", "--seed", "0"],
        ["--homes", "2", "--seed", "-1"],
        ["--homes", "2", "--seed", "0", "--workers", "0"],
        ["--homes", "2", "--seed", "0", "--width", "33"],
        ["--homes", "2", "--seed", "0", "--partition-homes", "3"],
        ["--homes", "two", "--seed", "0"],
        ["--seed", "0"],
    ],
    ids=["zero-homes", "negative-homes", "negative-seed", "zero-workers", "odd-width", "partition-above-homes", "not-int", "missing"],
)
def test_cli_bad_arguments_exit_2_with_one_line(tmp_path, args):
    res = _cli("--out", str(tmp_path / "out"), *args)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0], res.stderr
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_cli_refuses_a_non_empty_folder_unless_overwrite(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    res = _cli("--out", str(out), "--homes", "1", "--seed", "0", "--width", "16")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    assert "not empty" in res.stderr
    (out / "0007").mkdir()  # a stale tour of an earlier run: --overwrite removes it
    res = _cli("--out", str(out), "--homes", "1", "--seed", "0", "--width", "16", "--overwrite")
    assert res.returncode == 0, res.stderr
    expected = sorted(["0000", MANIFEST_FILE, "notes.txt", PARTITION_FILE])
    assert sorted(p.name for p in out.iterdir()) == expected


def test_stats_count_spaces_and_groups(tmp_path):
    root = generate_dataset(tmp_path / "s", homes=3, seed=11, width=16, progress=False)
    stats = dataset_stats(root, groups_per_space=5, columns=32)
    truth = [s.num_panos for i in range(3) for s in synthesize_home(11, i).layout.spaces()]
    assert stats["spaces"] == len(truth) and stats["panos"] == sum(truth)
    assert stats["group_sizes"] == {n: truth.count(n) for n in sorted(set(truth))}
    assert len(stats["pair_scores"]) == sum(n * (n - 1) // 2 for n in truth)
    for k, g in stats["groups"].items():
        expected = sum(min(5, _comb(n, k)) for n in truth)
        assert g["total"] == expected and g["fully"] + g["partially"] == g["total"]
    text = format_stats(stats)
    assert "panoramas per space" in text and "paper partial" in text


def _comb(n: int, k: int) -> int:
    from math import comb

    return comb(n, k) if n >= k else 0


def test_partially_connected_groups_occur():
    """An L/T/U seen from its arms, or a space split by a block, yields low-score pairs."""
    from types import SimpleNamespace

    low = 0
    for index in range(12):
        for space in synthesize_home(0, index).layout.spaces():
            panos = [
                SimpleNamespace(xy=p[:2], yaw=p[2], camera_height=h)
                for p, h in zip(space.poses, space.camera_heights)
            ]
            scores = pair_score_matrix(space, panos, 32)
            low += int(np.sum(scores[np.triu_indices(len(panos), 1)] <= 0.1))
    assert low > 0


def test_colour_above_the_boundary_matches_at_corresponding_columns(tmp_path):
    """Photometric check of the labels on the written JPEGs (read back with the reader): the
    wall colour 0.3 m above the floor-wall boundary (above the baseboard) at corresponding
    columns of two panoramas agrees far better than at columns shifted by W/3."""
    width = 256
    root = generate_dataset(tmp_path / "p", homes=2, seed=2, width=width, progress=False)
    ratios = []
    for tour_dir in sorted(p for p in root.iterdir() if p.name.isdigit()):
        for space in read_zind_tour(tour_dir).spaces:
            if len(space.panos) < 2:
                continue
            pi, pj = space.panos[0], space.panos[1]
            lab = pair_labels(space, pi, pj, width)
            cols = np.flatnonzero(lab.covis)
            if len(cols) < width // 4:
                continue
            img_i = np.asarray(Image.open(pi.image_path), dtype=np.float64)
            img_j = np.asarray(Image.open(pj.image_path), dtype=np.float64)
            height = img_i.shape[0]
            points, r_i = boundary_points(space, pi, width)
            rows_i = elevation_to_row(np.arctan2(0.3 - pi.camera_height, r_i[cols]), height).astype(int)
            r_j = np.linalg.norm(points[cols] - pj.xy, axis=1)
            rows_j = elevation_to_row(np.arctan2(0.3 - pj.camera_height, r_j), height).astype(int)
            cols_j = azimuth_to_column(lab.corr[cols], width).astype(int) % width
            a = img_i[rows_i, cols]
            same = np.abs(a - img_j[rows_j, cols_j]).sum(-1).mean()
            shifted = np.abs(a - img_j[rows_j, (cols_j + width // 3) % width]).sum(-1).mean()
            ratios.append(same / shifted)
    assert len(ratios) >= 2
    # Real ZInD gives a clear but modest gap; world-anchored textures give a wide one.
    assert np.median(ratios) < 0.4, ratios
