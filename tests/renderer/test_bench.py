"""The bench harness (parts, options, the final key=value line) and the speed part's scene."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from renderer import bench
from renderer.bench import speed
from renderer.cli import main
from renderer.scene import load_scene
from renderer.scene.ply import load_ply
from renderer.scene.shapes import face_normals


@pytest.fixture
def tiny_part(monkeypatch):
    def add_arguments(parser):
        parser.add_argument("--n", type=int, default=2)

    def run(args):
        print(f"squares up to {args.n}")
        return {"n": args.n, "sum_of_squares": float(sum(k * k for k in range(args.n + 1)))}

    part = bench.Part("tiny", "a tiny test part", add_arguments, run)
    monkeypatch.setitem(bench._REGISTERED, "tiny", part)
    return part


def test_harness_runs_a_part_and_prints_the_final_line(tiny_part, capsys):
    assert main(["bench", "tiny", "--n", "3"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0] == "squares up to 3"
    assert lines[-1] == "n=3 sum_of_squares=14"


def test_harness_lists_parts(tiny_part, capsys):
    assert main(["bench"]) == 0
    out = capsys.readouterr().out
    assert "speed" in out and "tiny         a tiny test part" in out
    assert "speed" in bench.part_names()


def test_unknown_part_and_bad_figures(tiny_part, capsys):
    assert main(["bench", "nope"]) == 2
    assert "unknown part 'nope'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="not an identifier"):
        bench.format_figures({"bad key": 1})
    assert bench.format_figures({"a": 1.0 / 3.0, "b": "x", "c": math.nan}) == "a=0.333333 b=x c=nan"


def test_speed_options_parse():
    parser = argparse.ArgumentParser()
    speed.add_arguments(parser)
    args = parser.parse_args(["--seconds", "1", "--scenes", "room", "--no-mitsuba"])
    assert args.seconds == 1.0 and args.scenes == "room" and args.no_mitsuba
    with pytest.raises(ValueError, match="unknown scene 'hall'"):
        speed.run(parser.parse_args(["--scenes", "hall", "--no-mitsuba"]))


def test_speed_ratio_is_the_median_of_the_rounds():
    """A round slowed by a burst of load on one renderer does not set the scene's ratio."""
    rounds = [{"spp": 10, "samples_per_second": ours, "mitsuba_samples_per_second": theirs, "relmse": 0.1 * k}
              for k, (ours, theirs) in enumerate([(0.5, 0.5), (1.0, 1.5), (1.5, 2.0)])]
    # ratios 1, 2/3, 3/4: the median (3/4) is neither the first round's, nor the mean, nor the
    # ratio of the median rates (1 / 1.5)
    row = speed._over_rounds(rounds)
    assert row["speed_ratio"] == 0.75 and row["speed_ratio_rounds"] == "1.000,0.667,0.750"
    assert row["samples_per_second"] == 1.0 and row["mitsuba_samples_per_second"] == 1.5
    assert row["relmse"] == 0.0  # the first round's image
    without = speed._over_rounds([{"spp": 1, "samples_per_second": 3.0}, {"spp": 1, "samples_per_second": 1.0}])
    assert without["samples_per_second"] == 2.0 and "speed_ratio" not in without
    parser = argparse.ArgumentParser()
    speed.add_arguments(parser)
    with pytest.raises(ValueError, match="--rounds must be at least 1"):
        speed.run(parser.parse_args(["--rounds", "0", "--no-mitsuba"]))


def test_generated_sphere_is_closed_outward_and_large_enough(tmp_path):
    positions, faces = speed.tessellated_sphere(5000)
    assert len(faces) >= 5000
    normals = face_normals(positions, faces)
    assert np.all(np.linalg.norm(normals, axis=1) > 0)  # no degenerate triangles
    centroids = positions[faces].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", normals, centroids) > 0)  # counter-clockwise from outside
    # Closed: every edge is used once in each direction.
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    forward = {tuple(e) for e in edges}
    assert all((b, a) in forward for a, b in forward)


def test_generated_scene_loads_through_the_ply_reader(tmp_path):
    path = speed.generate_sphere_scene(tmp_path / "gen", 2000)
    scene = load_scene(path)
    sphere = scene.shape_names.index("sphere")
    assert np.sum(scene.mesh.shape == sphere) >= 2000
    mesh = load_ply(tmp_path / "gen" / "sphere.ply")
    np.testing.assert_allclose(mesh.normals, mesh.positions / np.linalg.norm(mesh.positions, axis=1, keepdims=True), atol=1e-6)


def test_speed_part_runs_end_to_end_without_mitsuba(capsys):
    argv = ["--scenes", "cornell-box", "--seconds", "0.05", "--rays", "256", "--no-mitsuba", "--no-startup"]
    figures = bench.run_part("speed", argv)
    assert math.isnan(figures["pt_speed_ratio"])
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1] == "pt_speed_ratio=nan"
    row = next(line for line in lines if line.startswith("# scene=cornell-box"))
    assert "triangles=36" in row and "relmse=" in row and "samples_per_second=" in row


def test_combined_part_runs_small_and_ends_with_its_final_line(capsys):
    """``renderer bench combined`` end to end on one tiny film: the final line's keys and values."""
    argv = ["--scenes", "cornell-box", "--binning", "8", "--seconds", "0.1", "--no-mitsuba", "--weights", "prefix",
            "--patches", "100", "--lines", "16"]
    figures = bench.run_part("combined", argv)
    last = capsys.readouterr().out.strip().splitlines()[-1]
    pairs = [item.split("=") for item in last.split(" ")]
    assert all(len(pair) == 2 and pair[0].isidentifier() for pair in pairs), last
    keys = [key for key, _ in pairs]
    assert keys[0] == "combined_vs_best_single"
    expected = {"cornell_box_vs_best_single", "cornell_box_vs_bdpt", "cornell_box_vs_raybundle", "cornell_box_vs_path",
                "cornell_box_setup_seconds", "cornell_box_pilot_seconds"}
    assert expected <= set(keys) and "cornell_box_vs_mitsuba" not in keys, keys
    values = {key: float(value) for key, value in pairs}
    assert all(math.isfinite(v) and v > 0 for v in values.values()), values
    assert values["combined_vs_best_single"] == pytest.approx(figures["combined_vs_best_single"], rel=1e-5)
    ratio = max(values["cornell_box_vs_bdpt"], values["cornell_box_vs_raybundle"])
    assert values["combined_vs_best_single"] == pytest.approx(ratio, rel=1e-5)
    with pytest.raises(ValueError, match="--binning"):
        bench.run_part("combined", ["--binning", "0", "--no-mitsuba"])
    with pytest.raises(ValueError, match="--seeds"):
        bench.run_part("combined", ["--seeds", "0", "--no-mitsuba"])


def test_combined_part_with_seeds_compares_the_means_of_their_relmse(capsys):
    """``--seeds 2``: every technique renders twice, and the ratios are those of the mean relMSE."""
    argv = ["--scenes", "cornell-box", "--binning", "8", "--seconds", "0.1", "--no-mitsuba", "--weights", "prefix",
            "--patches", "100", "--lines", "16", "--seeds", "2", "--seed", "3"]
    figures = bench.run_part("combined", argv)
    out = capsys.readouterr().out.splitlines()
    relmse = {}
    for line in out:
        if line.startswith("cornell-box"):
            technique, value = line.split()[1], line.split("relMSE ")[1].split(";")[0].split(" ")[0]
            relmse.setdefault(technique, []).append(float(value))
            assert line.rstrip().endswith(("(seed 3)", "(seed 4)")), line
    assert {key: len(values) for key, values in relmse.items()} == {
        "path": 2, "bdpt": 2, "raybundle": 2, "combined-prefix": 2}
    means = {key: np.mean(values) for key, values in relmse.items()}
    assert figures["cornell_box_vs_bdpt"] == pytest.approx(means["combined-prefix"] / means["bdpt"], rel=1e-3)
    assert figures["combined_vs_best_single"] == pytest.approx(
        means["combined-prefix"] / min(means["bdpt"], means["raybundle"]), rel=1e-3)
    assert figures["cornell_box_vs_best_single_se"] > 0
