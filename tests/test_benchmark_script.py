"""The benchmark script runs end to end with tiny arguments and writes its report."""

import pytest


def test_benchmark_writes_a_report(tmp_path, experiment):
    out = tmp_path / "performance.md"
    assert experiment("benchmark").main(["--sizes", "500", "--runs", "1", "--skip-sections", "--out", str(out)]) == 0
    text = out.read_text()
    assert "| bernstein | 5x5x5 | 500 |" in text and "| bspline | 8x8x8 | 500 |" in text
    assert "agree to 1e-10 on every case checked: True" in text


def test_naive_reference_is_the_bernstein_ffd(experiment):
    import numpy as np

    import lattices as lt

    benchmark = experiment("benchmark")
    lattice = lt.Parallelepiped([0.1, 0.2, 0.3], np.diag([1.0, 2.0, 0.5]), (4, 3, 5))
    rng = np.random.default_rng(0)
    points = lattice.origin + rng.uniform(-0.2, 1.2, (300, 3)) * [1.0, 2.0, 0.5]
    pose = lattice.rest + rng.normal(0, 0.05, lattice.rest.shape)
    naive = benchmark.naive_ffd(points, lattice.origin, lattice.axes, lattice.shape, pose)
    np.testing.assert_allclose(naive, lattice(points, pose), atol=1e-12)


@pytest.mark.slow
def test_tetrahedral_section_has_rows_against_every_target(experiment):
    rows = experiment("bench_tetrahedral").run(quick=True)
    cases = [row["case"] for row in rows]
    assert any(case.startswith("build") for case in cases)
    assert {f"bind 1e5 points ({name})" for name in ("grid", "aabb", "kdtree")} <= set(cases)
    assert {f"re-pose 1e5 points, degree {d}" for d in (1, 2, 3)} <= set(cases)
    build = rows[0]
    assert build["tets"] <= build["max_tets"] and build["target_ms"] == 20_000
    assert all(row["binding_bytes_per_point"] < 100 for row in rows if "binding_bytes_per_point" in row)
    assert all(row["inside_share"] == 1.0 for row in rows if "inside_share" in row)


@pytest.mark.slow
def test_scattered_section_rows(experiment):
    rows = experiment("bench_scattered").run(quick=True)
    assert {row["section"] for row in rows} == {experiment("bench_scattered").SECTION}
    assert all(row["bind_ms"] > 0 and row["re-pose_ms"] > 0 for row in rows)
    assert any("mean value" in row["case"] for row in rows) and any("neighbours" in row["case"] for row in rows)


@pytest.mark.slow
def test_dask_section_streams_and_matches_bit_for_bit(experiment):
    rows = experiment("bench_dask").run(quick=True)
    assert [row["case"] for row in rows][:2] == ["in-memory call", "deform_chunked"]
    assert all(row["bit_identical"] in (None, True) for row in rows)
    assert rows[1]["peak_bytes_per_point"] < rows[0]["peak_bytes_per_point"]


def test_every_section_runs_from_its_command_line_through_the_shared_table(experiment, capsys):
    benchmark = experiment("benchmark")
    seen = []

    def run(quick):
        seen.append(quick)
        return [{"section": "Demo section", "case": "a", "median_ms": 1.25, "runs": 3},
                {"section": "Demo section", "case": "b", "median_ms": None, "runs": 3, "extra": "x"}]

    assert benchmark.section_main(run, "Demo.\n\nMore.", "small sizes", ["--quick"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert seen == [True]
    assert lines[:3] == ["## Demo section", "", "| case | median ms | runs | extra |"]
    assert lines[4].startswith("| a | ") and lines[5].startswith("| b | ") and lines[5].rstrip().endswith("| x |")
    for name in benchmark.SECTIONS:                   # every section's command line is the shared one
        source = (benchmark.Path(benchmark.__file__).parent / f"{name}.py").read_text()
        assert "section_main(run, __doc__" in source, name
