"""The panorama's angle conventions are written once, in ``geometry/frames.py``.

Every ``arctan2`` / ``arcsin`` (numpy, torch, math, or a tensor's method) in the package and the
benchmarks either lives in :mod:`graph_covis_pyg.geometry.frames` or is listed below with the
reason why it is not a bearing, a pixel or a floor-wall boundary. A new module that turns
bearings into angles itself fails here: call ``frames.bearing_angles``,
``frames.pixels_from_bearings``, ``frames.boundary_from_floor_range`` and friends instead.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCANNED = ("graph_covis_pyg", "benchmarks")
FRAMES = "graph_covis_pyg/geometry/frames.py"
#: Inverse trigonometric calls that read a direction as an angle.
ANGLE_CALLS = {"arctan2", "atan2", "arcsin", "asin", "arccos", "acos"}

#: (file, enclosing function) -> why its angle is not one of the camera conventions.
ALLOWED = {
    ("benchmarks/manhattan.py", "is_axis_aligned"): "angle of floor-plan wall edges (no camera)",
    ("graph_covis_pyg/geometry/alignment.py", "align_se2"): "rotation angle of a 2-D point-set fit",
    ("graph_covis_pyg/geometry/alignment.py", "align_poses"): "rotation angle of a 2x2 rotation matrix",
    ("graph_covis_pyg/geometry/upright.py", "_depths"): "angle between two rays (|cross|, dot)",
    ("graph_covis_pyg/geometry/upright.py", "solve_upright_minimal"): "translation angle phi of a null vector",
    ("graph_covis_pyg/geometry/upright.py", "UprightPose.phi"): "translation angle phi of the unit baseline",
    ("graph_covis_pyg/geometry/upright.py", "solve_direction_known_yaw.solve"): "translation angle phi normal to an epipolar plane",
    ("graph_covis_pyg/geometry/manhattan.py", "line_segments"): "angular length of a segment (|cross|, dot)",
    ("graph_covis_pyg/geometry/manhattan.py", "yaw_from_segments"): "4x angle of floor-plane line directions, circular mean",
    ("graph_covis_pyg/geometry/floor_lines.py", "select_floor_lines"): "angle of floor-plane line directions vs the walls",
    ("graph_covis_pyg/geometry/floor_lines.py", "length_from_floor_lines"): "angle of a 2-D baseline in the walls frame",
    ("graph_covis_pyg/testing.py", "floor_line_segments"): "angular length of a segment (|cross|, dot)",
    ("graph_covis_pyg/geometry/manhattan.py", "mean_mod90"): "circular mean of yaw offsets modulo 90 degrees",
    ("graph_covis_pyg/inference.py", "average_hypotheses"): "circular mean of yaws (mean sin, mean cos)",
    ("graph_covis_pyg/losses.py", "wrapped_angle_error"): "angle of a predicted (cos, sin) vector",
    ("graph_covis_pyg/nn/pose.py", "vec4_to_pose"): "yaw of the model's (cos, sin) pose output",
    ("graph_covis_pyg/synthetic/materials.py", "build_real_scene"): "angle of a window's wall normal (sun)",
}


def _angle_calls(path: Path) -> list[tuple[str, int]]:
    """``(enclosing function qualname, line)`` of each inverse trigonometric call in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: list[tuple[str, int]] = []

    def visit(node: ast.AST, scope: tuple[str, ...]) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                visit(child, scope + (child.name,))
                continue
            if isinstance(child, ast.Call):
                f = child.func
                name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else None
                if name in ANGLE_CALLS:
                    found.append((".".join(scope) or "<module>", child.lineno))
            visit(child, scope)

    visit(tree, ())
    return found


def _scan() -> dict[tuple[str, str], list[int]]:
    hits: dict[tuple[str, str], list[int]] = {}
    for top in SCANNED:
        for path in sorted((ROOT / top).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            for scope, line in _angle_calls(path):
                hits.setdefault((rel, scope), []).append(line)
    return hits


def test_scanner_finds_every_spelling(tmp_path: Path) -> None:
    src = tmp_path / "m.py"
    src.write_text(
        "import math\nimport numpy as np\nfrom math import atan2\n"
        "def f(b, t):\n    return np.arctan2(-b[0], b[1]), np.arcsin(b[2]), math.asin(1.0), atan2(1, 2), t.atan2(t)\n"
        "class C:\n    def g(self, t):\n        return torch.atan2(t, t)\n"
    )
    assert [s for s, _ in _angle_calls(src)] == ["f"] * 5 + ["C.g"]


def test_only_frames_turns_directions_into_angles() -> None:
    hits = _scan()
    assert any(rel == FRAMES for rel, _ in hits), "the scan no longer sees frames.py"
    rogue = {f"{rel}:{lines[0]} ({scope})" for (rel, scope), lines in hits.items()
             if rel != FRAMES and (rel, scope) not in ALLOWED}
    assert not rogue, (
        "these compute an angle of a direction outside geometry/frames.py; use the frames helpers "
        f"(bearing_angles, pixels_from_bearings, boundary_from_floor_range, ...) or, if the angle is "
        f"no camera convention, add it to ALLOWED with the reason: {sorted(rogue)}"
    )


def test_allow_list_has_no_stale_entries() -> None:
    hits = _scan()
    stale = sorted(f"{rel} ({scope})" for rel, scope in ALLOWED if (rel, scope) not in hits)
    assert not stale, f"ALLOWED names functions that no longer compute an angle: {stale}"
