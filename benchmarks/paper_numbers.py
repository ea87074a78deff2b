"""The Graph-CoVis paper's published numbers on the ZInD test split, as one table.

Transcribed from the paper: Table 1 (by group size), Table 2 (fully / partially connected groups;
#Test) and supplementary Table 1 (connectivity %; #Test). tests/benchmarks/test_tables.py checks
every row against the paper's .tex source when it is at hand.
"""
from __future__ import annotations

from typing import Any

__all__ = ["PAPER_SOURCE", "PAPER_METHOD_ORDER", "PUBLISHED", "PAPER"]

#: Label of the published numbers in the tables.
PAPER_SOURCE = "paper (ZInD test)"
#: The methods of each row of :data:`PUBLISHED`, in column order.
PAPER_METHOD_ORDER = ("greedy", "pgo", "graphcovis")

#: ``(table, cell keys, #Test groups, CoVisPose + Greedy, CoVisPose + PGO, Graph-CoVis)``, each
#: method as (ARE mean, median, std in degrees, ATE mean, median, std in metres).
PUBLISHED: tuple[tuple[str, tuple[str, ...], int, tuple[float, ...], tuple[float, ...], tuple[float, ...]], ...] = (
    ("by_size", ("Three",), 1255,
     (2.648, 1.028, 11.425, 0.093, 0.052, 0.244),
     (3.156, 0.984, 12.272, 0.109, 0.047, 0.354),
     (2.001, 0.845, 9.146, 0.081, 0.038, 0.292)),
    ("by_size", ("Four",), 545,
     (3.908, 1.161, 16.557, 0.142, 0.068, 0.370),
     (6.034, 1.310, 17.773, 0.218, 0.067, 0.581),
     (3.192, 0.941, 13.359, 0.153, 0.061, 0.430)),
    ("by_size", ("Five",), 352,
     (3.490, 1.257, 13.928, 0.154, 0.078, 0.344),
     (8.281, 1.715, 18.830, 0.282, 0.089, 0.619),
     (3.294, 1.073, 12.037, 0.172, 0.082, 0.384)),
    ("by_connection", ("Three", "Partially"), 52,
     (7.849, 1.991, 18.743, 0.308, 0.095, 0.641),
     (15.744, 7.971, 21.691, 0.685, 0.283, 1.218),
     (5.362, 1.364, 15.923, 0.340, 0.124, 0.993)),
    ("by_connection", ("Three", "Fully"), 1203,
     (2.423, 1.007, 10.944, 0.084, 0.051, 0.205),
     (2.612, 0.948, 11.386, 0.084, 0.046, 0.228),
     (1.856, 0.833, 8.706, 0.069, 0.037, 0.208)),
    ("by_connection", ("Four", "Partially"), 108,
     (6.776, 1.671, 21.307, 0.267, 0.089, 0.638),
     (16.573, 6.070, 25.851, 0.585, 0.215, 1.061),
     (9.008, 1.403, 25.240, 0.386, 0.137, 0.811)),
    ("by_connection", ("Four", "Fully"), 437,
     (3.199, 1.069, 15.071, 0.111, 0.064, 0.256),
     (3.429, 1.045, 13.949, 0.127, 0.056, 0.319),
     (1.754, 0.870, 7.397, 0.095, 0.052, 0.226)),
    ("by_connection", ("Five", "Partially"), 133,
     (4.996, 1.575, 16.529, 0.210, 0.095, 0.459),
     (16.371, 6.528, 23.914, 0.518, 0.229, 0.838),
     (4.713, 1.320, 13.568, 0.246, 0.126, 0.462)),
    ("by_connection", ("Five", "Fully"), 219,
     (2.584, 1.107, 11.986, 0.120, 0.070, 0.244),
     (3.368, 1.028, 12.599, 0.139, 0.063, 0.367),
     (2.433, 0.948, 10.915, 0.128, 0.064, 0.319)),
    ("by_connectivity", ("Three", "66%"), 52,
     (7.849, 1.991, 18.743, 0.308, 0.095, 0.641),
     (15.744, 7.971, 21.691, 0.685, 0.283, 1.218),
     (5.362, 1.364, 15.923, 0.340, 0.124, 0.993)),
    ("by_connectivity", ("Three", "100%"), 1203,
     (2.423, 1.007, 10.944, 0.084, 0.051, 0.205),
     (2.612, 0.948, 11.386, 0.084, 0.046, 0.228),
     (1.856, 0.833, 8.706, 0.069, 0.037, 0.208)),
    ("by_connectivity", ("Four", "50%"), 3,
     (53.348, 34.067, 60.672, 1.908, 1.642, 1.856),
     (51.777, 25.058, 59.321, 1.614, 0.867, 1.936),
     (45.675, 27.136, 57.675, 2.638, 2.113, 2.478)),
    ("by_connectivity", ("Four", "66%"), 38,
     (7.048, 1.920, 22.248, 0.248, 0.099, 0.598),
     (21.626, 8.032, 28.184, 0.671, 0.277, 1.156),
     (10.694, 2.099, 25.795, 0.391, 0.166, 0.567)),
    ("by_connectivity", ("Four", "83%"), 67,
     (4.536, 1.413, 13.568, 0.204, 0.081, 0.418),
     (12.131, 4.962, 19.478, 0.490, 0.180, 0.910),
     (6.411, 1.204, 20.784, 0.282, 0.110, 0.603)),
    ("by_connectivity", ("Four", "100%"), 437,
     (3.199, 1.069, 15.071, 0.111, 0.064, 0.256),
     (3.429, 1.045, 13.949, 0.127, 0.056, 0.319),
     (1.754, 0.870, 7.397, 0.095, 0.052, 0.226)),
    ("by_connectivity", ("Five", "50%"), 3,
     (2.739, 2.472, 2.053, 0.140, 0.115, 0.083),
     (26.961, 5.718, 35.364, 0.830, 0.559, 0.777),
     (8.262, 1.046, 10.001, 0.504, 0.418, 0.412)),
    ("by_connectivity", ("Five", "60%"), 14,
     (10.203, 2.961, 18.762, 0.539, 0.145, 0.994),
     (27.103, 12.960, 34.467, 0.810, 0.478, 0.956),
     (9.439, 3.542, 18.216, 0.528, 0.217, 0.924)),
    ("by_connectivity", ("Five", "70%"), 26,
     (8.096, 2.114, 26.835, 0.196, 0.132, 0.212),
     (20.244, 11.380, 23.232, 0.721, 0.267, 1.190),
     (8.303, 1.889, 17.971, 0.341, 0.162, 0.627)),
    ("by_connectivity", ("Five", "80%"), 44,
     (4.155, 1.211, 14.433, 0.169, 0.080, 0.285),
     (18.725, 8.783, 24.781, 0.471, 0.232, 0.658),
     (3.311, 1.236, 13.439, 0.181, 0.106, 0.218)),
    ("by_connectivity", ("Five", "90%"), 46,
     (2.611, 1.516, 7.474, 0.160, 0.078, 0.408),
     (7.975, 3.258, 13.829, 0.339, 0.138, 0.639),
     (2.354, 1.022, 6.865, 0.151, 0.098, 0.181)),
    ("by_connectivity", ("Five", "100%"), 219,
     (2.584, 1.107, 11.986, 0.120, 0.070, 0.244),
     (3.368, 1.028, 12.599, 0.139, 0.063, 0.367),
     (2.433, 0.948, 10.915, 0.128, 0.064, 0.319)),
)


def _by_table() -> dict[str, dict[tuple, dict[str, Any]]]:
    out: dict[str, dict[tuple, dict[str, Any]]] = {}
    for table, keys, groups, *methods in PUBLISHED:
        for method, v in zip(PAPER_METHOD_ORDER, methods):
            stats = {"are_deg": dict(zip(("mean", "median", "std"), v[:3])),
                     "ate_m": dict(zip(("mean", "median", "std"), v[3:]))}
            out.setdefault(table, {})[(*keys, method)] = {"groups": groups, "stats": stats}
    return out


#: :data:`PUBLISHED` by table, keyed by ``(*cell keys, method)``: ``{"groups", "stats"}`` with
#: ``stats`` as a table row's (``{"are_deg": {"mean", "median", "std"}, "ate_m": {...}}``).
PAPER: dict[str, dict[tuple, dict[str, Any]]] = _by_table()
