"""The benchmark script runs end to end with tiny arguments and writes its report."""

import json

import pytest


def test_benchmark_writes_a_report(tmp_path, experiment):
    out = tmp_path / "performance.md"
    assert experiment("benchmark").main(["--smoke", "--sizes", "500", "--runs", "1", "--skip-sections", "--out",
                                         str(out)]) == 0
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


def _cold_start_rows(cold_start, monkeypatch):
    """`bench_cold_start.run` on two cases with the fresh processes faked: (rows, the caches each case saw)."""
    caches = []

    def process(command, cache, cwd=None, timeout=1800):
        caches.append(cache)
        fresh = caches.count(cache) == 1
        steps = dict(import_s=0.5, load_s=0.25, build_s=0.5, bind_s=4.0 if fresh else 0.25, deform_s=0.5, points=9)
        return (9.0 if fresh else 2.0), "compiling...\n" + json.dumps(steps) + "\n"

    monkeypatch.setattr(cold_start, "_process", process)
    rows = cold_start.run(1, 2, cases={"a": "lt.Twist('z')", "b": "lt.Twist('x')"}, commands=False)
    return rows, caches


def test_cold_start_runs_each_case_on_a_cache_of_its_own_then_warm(experiment, monkeypatch):
    cold_start = experiment("bench_cold_start")
    rows, caches = _cold_start_rows(cold_start, monkeypatch)
    assert len(caches) == 6 and len(set(caches)) == 2                  # one empty cache per case, reused warm
    assert caches[:3] == [caches[0]] * 3 and caches[3:] == [caches[3]] * 3
    a = rows[0]
    assert a["case"] == "a" and a["cold_first_s"] == 5.0 and a["warm_first_s"] == 1.25 and a["met"]
    assert a["cold_process_s"] == 9.0 and a["warm_process_s"] == 2.0
    lines = cold_start.section_lines(rows, 1, 2, "a machine")
    assert lines[0] == "## Cold start" and "one run per case" in lines[2] and "the median of 2" in lines[2]
    assert "| a | 5.0 | 1.25 | 0.5 / 4.0 / 0.5 | 0.8 | 9.0 | 2.0 | 10 | yes |" in lines
    for name in ("parallelepiped, Bernstein 5^3", "parallelepiped, cubic B-spline 8^3", "extended", "tetrahedral",
                 "catmull_clark", "dirichlet", "wire", "wrap", "rbf", "cage", "Barr twist", "axial"):
        assert name in cold_start.CASES                                 # every family of the issue


def test_cold_start_section_is_replaced_in_place(experiment, monkeypatch, tmp_path):
    benchmark, cold_start = experiment("benchmark"), experiment("bench_cold_start")
    rows, _ = _cold_start_rows(cold_start, monkeypatch)
    report = tmp_path / "performance.md"
    report.write_text("# Performance\n\n## Targets\n\nt\n\n## Cold start\n\nold figures\n\n## Wires\n\nw\n")
    def run(cold_runs, warm_runs, cases=None, on_row=None):
        on_row(rows[:1])                                    # the section is written as the run goes
        assert "Not measured in this run: parallelepiped, Bernstein 5^3" in report.read_text()
        return rows

    monkeypatch.setattr(cold_start, "run", run)
    assert benchmark.main(["--cold-start", "--out", str(report)]) == 0
    text = report.read_text()
    assert "old figures" not in text and text.count("## Cold start") == 1
    assert text.index("## Targets") < text.index("## Cold start") < text.index("## Wires") and "\nw\n" in text
    assert "| a | 5.0 |" in text
    assert cold_start.replace_section("# P\n", ["## Cold start", "", "x", ""]) == "# P\n\n## Cold start\n\nx\n"


@pytest.mark.slow
def test_cold_start_measures_a_real_fresh_process(experiment):
    """One case for real: a fresh process with an empty numba cache, then a warm one."""
    cold_start = experiment("bench_cold_start")
    rows = cold_start.run(1, 1, cases={"Barr twist": cold_start.CASES["Barr twist"]}, commands=False)
    row = rows[0]
    assert row["case"] == "Barr twist" and row["cold_process_s"] > row["cold_first_s"] > 0
    assert row["warm_process_s"] > row["warm_first_s"] > 0
