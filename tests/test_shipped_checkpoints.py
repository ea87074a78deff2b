"""The shipped checkpoints reproduce the validation metrics recorded beside them."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

CHECKPOINTS = Path(__file__).resolve().parents[1] / "graph_covis_pyg" / "weights"
SHIPPED = sorted(p for p in CHECKPOINTS.glob("*.pt") if p.with_suffix(".json").is_file())


@pytest.fixture(scope="module")
def val_split(tmp_path_factory):
    """``(seed, homes, width) -> root`` of the regenerated val split, rendered once per dataset
    (both checkpoints were trained on the same data)."""
    from graph_covis_pyg.synthetic import generate_dataset

    roots: dict[tuple[int, int, int, str], Path] = {}

    def get(seed: int, homes: int, width: int, style: str = "basic") -> Path:
        if (seed, homes, width, style) not in roots:
            out = tmp_path_factory.mktemp(f"val-s{seed}-h{homes}-w{width}-{style}")
            roots[seed, homes, width, style] = generate_dataset(out, homes=homes, seed=seed, width=width,
                                                                progress=False, splits=("val",), style=style)
        return roots[seed, homes, width, style]

    return get


@pytest.mark.parametrize("path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_checkpoint_reproduces_its_metadata(path, val_split):
    from graph_covis_pyg.synthetic.generate import STYLE_VERSIONS
    from graph_covis_pyg.training import evaluate_checkpoint

    meta = json.loads(path.with_suffix(".json").read_text())
    assert path.stat().st_size <= 15 * 2**20, f"{path.name} is over 15 MB"
    # the val split the recorded metrics were measured on (``val_data``, written by `graph-covis
    # revalidate` after a generator change), else the training data's own val split
    syn = meta.get("val_data", meta["data"])["synthetic"]
    # the render style: recorded by `graph-covis export --synthetic`, else told by the version
    style = syn.get("style") or next((s for s, v in STYLE_VERSIONS.items() if v == syn["generator_version"]), "basic")
    assert syn["generator_version"] == STYLE_VERSIONS[style], (
        "the generator changed since the metrics were recorded: `graph-covis revalidate` the checkpoint")
    # with partition_homes, the val homes are those of the dataset of partition_homes homes
    root = val_split(syn["seed"], syn.get("partition_homes") or syn["homes"], syn["width"], style)
    val, _ = evaluate_checkpoint(path, root)
    for k, v in meta["val_metrics"].items():
        assert val[k] == pytest.approx(v, abs=1e-4), k


def test_no_shipped_checkpoint_without_metadata():
    lonely = [p.name for p in CHECKPOINTS.glob("*.pt") if not p.with_suffix(".json").is_file()]
    assert not lonely, f"checkpoints without metadata: {lonely}"
