"""`snn-arm bench` measures; here it runs at a tiny size and its table must hold sane numbers
(timings are never asserted: only that each measurement ran and printed a ratio)."""

import json
import re

from snn_arm import cli


def test_bench_prints_every_measurement(capsys, tmp_path, monkeypatch):
    from snn_arm import bench

    # Rendering at a tiny size too: 200 frames and 3 episodes at 480 x 480 were most of the test's time.
    render_rate = bench.render_rate
    monkeypatch.setattr(bench, "render_rate", lambda: render_rate(size=(64, 64), frames=20))
    assert cli.main(["bench", "--decisions", "40", "--json", str(tmp_path / "bench.json")]) == 0
    out = capsys.readouterr().out
    settling = [float(e) for e in re.findall(r"worst joint error (\S+) rad", out)]
    assert len(settling) == 6 and settling[-1] < 1e-4 < settling[0]  # the servos settle within the window
    ratios = re.findall(r"^\s+(reach/constant|navigate/default)\s.* (\d+)%$", out, re.M)
    assert {task for task, _ in ratios} == {"reach/constant", "navigate/default"}
    assert all(0 < int(r) < 1000 for _, r in ratios)
    assert len(re.findall(r"^\s+\S+\s+(vf_global|reinforce|cma_es)\s", out, re.M)) >= 5
    assert re.search(r"a hidden-layer decision \(8 hidden populations\) costs \d+\.\d+ two-layer decisions", out)
    assert "Rendering" in out
    # --json keeps the rows docs/results.md's bench table is generated from
    record = json.loads((tmp_path / "bench.json").read_text())
    assert [r["task"] for r in record["physics"]] == [r["task"] for r in record["vector"]] == \
        ["reach/constant", "navigate/default"]
    assert {"traces_over_one_step_default_sparse", "hidden_8_over_two_layer_complex_xor"} <= set(record["ratios"])
    assert len(record["learners"]) >= 10 and len(record["loadavg_before"]) == 3


def test_bench_refuses_a_folder_without_results(tmp_path, capsys):
    assert cli.main(["bench", "--decisions", "40", "--results", str(tmp_path)]) == 2
    assert "no */results.json in" in capsys.readouterr().err


def test_every_planted_bug_of_the_mutation_benchmark_still_matches_the_code():
    # benchmarks/mutants.py plants each bug by replacing a text that must occur exactly once; a text
    # the code no longer holds would make the benchmark stop before it counts anything
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).parents[1] / "benchmarks" / "mutants.py"
    module_spec = importlib.util.spec_from_file_location("mutants", path)
    mutants = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(mutants)
    mutants.check(mutants.MUTANTS)  # SystemExit naming the first stale one
    assert len(mutants.MUTANTS) >= 30
    # the benchmark leaves this very test out of its suite runs (every planted bug fails it)
    this = test_every_planted_bug_of_the_mutation_benchmark_still_matches_the_code.__name__
    assert mutants.LIST_TEST == f"tests/{pathlib.Path(__file__).name}::{this}"
