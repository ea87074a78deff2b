r"""Synthetic homes in ZInD's own on-disk format, for training and benchmarking without ZInD.

Full ZInD (~40 GB, behind a registration) is not on a fresh machine. This subpackage writes
procedurally generated unfurnished homes as ZInD tours (``<tour>/zind_data.json``,
``<tour>/panos/*.jpg``, ``zind_partition.json``), so the same reader
(:func:`graph_covis_pyg.data.read_zind_tour`), labels and training code serve both.

* :mod:`.layouts`: spaces (rectangles, L, T, U, some with 135° corners), occluders, doors,
  windows and camera poses, in metres;
* :mod:`.render`: textured equirectangular panoramas (the default ``"basic"`` style);
  :mod:`.materials`, :mod:`.shading` and :mod:`.photo` the opt-in ``"real"`` style; both cast
  their column rays with :mod:`.columns` (the labels' ray caster) and share :mod:`.texture`;
* :mod:`.writer`: ZInD JSON and JPEG files, one tour written atomically;
* :mod:`.generate`: homes -> dataset folder, partition and co-visibility statistics.

The code lives in the package (not in the repository's ``datasets/`` folder) because the
benchmark (``python -m benchmarks.zind``) and the tests import it, while ``datasets/`` stays a
repo-root folder of command-line entry points only: an installed top-level ``datasets``
package would shadow HuggingFace ``datasets``. Command line: ``python -m datasets.synthetic``.
"""
from .generate import (
    GENERATOR_VERSION,
    MANIFEST_FILE,
    PARTITION_FILE,
    SAME_HOMES,
    SyntheticHome,
    data_record,
    dataset_stats,
    format_stats,
    generate_dataset,
    make_partition,
    render_home,
    same_homes,
    synthesize_home,
    tour_name,
)
from .layouts import FloorLayout, HomeLayout, SpaceLayout, WallOpening, sample_home, sample_space
from .render import RenderScene, build_scene, render_classes, render_panorama
from .writer import pano_ids, tour_json, write_tour

__all__ = [
    "GENERATOR_VERSION",
    "MANIFEST_FILE",
    "PARTITION_FILE",
    "SAME_HOMES",
    "FloorLayout",
    "HomeLayout",
    "RenderScene",
    "SpaceLayout",
    "SyntheticHome",
    "WallOpening",
    "data_record",
    "build_scene",
    "dataset_stats",
    "format_stats",
    "generate_dataset",
    "make_partition",
    "pano_ids",
    "render_classes",
    "render_home",
    "render_panorama",
    "same_homes",
    "sample_home",
    "sample_space",
    "synthesize_home",
    "tour_json",
    "tour_name",
    "write_tour",
]
