"""The evidence in docs/ is generated: every result table sits in a block a
producer writes, and the mechanism rewrites exactly that block.

The structure test runs on the real pages (no producer runs: those take
minutes, ``make evidence``); the mechanism is tested on small pages in a
temporary tree, with a real producer (the skin timing table) fed a
hand-written ``bench.json``.
"""

import json

import pytest

from closerange.analysis import evidence
from closerange.analysis.evidence import (
    EvidenceContext,
    EvidenceError,
    check,
    generated_line,
    parse_blocks,
    replace_block,
    untracked_table_rows,
)
from closerange.analysis.evidence_index import Producer


def test_every_result_in_the_docs_is_generated():
    """Blocks, producers, result tables and figures of README.md and
    docs/*.md agree; every producer's function imports."""
    problems = check()
    assert not problems, "\n".join(problems)


def _block(name, *body):
    return [
        f"<!-- evidence:{name} -->",
        generated_line(name),
        *body,
        f"<!-- /evidence:{name} -->",
    ]


def test_replace_block_changes_only_that_block():
    lines = [
        "# Page",
        "before",
        *_block("a", "| x | 1 |"),
        "between",
        *_block("b", "old b"),
        "after",
    ]
    text = "\n".join(lines) + "\n"
    new = replace_block(text, "b", "| y |\n|---|\n| 2 |\n")
    assert (
        new
        == "\n".join(
            lines[:-3] + ["| y |", "|---|", "| 2 |", lines[-2], lines[-1]]
        )
        + "\n"
    )
    assert [b.name for b in parse_blocks("page", new.splitlines())] == [
        "a",
        "b",
    ]
    with pytest.raises(EvidenceError, match="found 0"):
        replace_block(text, "c", "x")


@pytest.mark.parametrize(
    "lines, message",
    [
        (["<!-- evidence:a -->", "x"], "never closed"),
        (
            ["<!-- evidence:a -->", "<!-- evidence:b -->"],
            "opens inside block a",
        ),
        (
            ["<!-- evidence:a -->", "<!-- /evidence:b -->"],
            "closes no open block",
        ),
        (
            ["<!-- evidence:a -->", "<!-- /history:a -->"],
            "closes no open block",
        ),
    ],
)
def test_malformed_blocks_are_errors(lines, message):
    with pytest.raises(EvidenceError, match=message):
        parse_blocks("page.md", lines)


def test_result_tables_outside_blocks_are_found():
    lines = [
        "| step | median [ms] |",  # 1: a result table
        "|---|---|",
        "| fusion | 1.2 |",  # 3
        "| distance | `n/a` |",  # digits only in the header: fine
        "",
        "| key | shape | meaning |",  # a descriptive table
        "|---|---|---|",
        "| `t` | (T,) | sample times, 0.05 s apart |",
        "",
        "| quantity | source |",  # numbers in words, not number cells
        "|---|---|",
        "| v_h = 1.6 m/s | ISO 13855:2010, 1.6 m/s |",
        "",
        "```",
        "| inside | 3 |",  # a code fence is not a table
        "```",
        *_block("a", "| step | median |", "|---|---|", "| fusion | 1.3 |"),
        "| image | |",
        "|---|---|",
        "| ![](images/case_2.png) | `bench_2` |",  # digits in link, code
        "| exact | **0** / **0** |",  # 26: bold numbers are numbers
    ]
    found = untracked_table_rows("page.md", lines)
    assert found == [(3, "| fusion | 1.2 |"), (26, lines[25])]


def _tree(tmp_path, page_lines, images=()):
    (tmp_path / "docs" / "images").mkdir(parents=True)
    (tmp_path / "README.md").write_text("# readme\n")
    (tmp_path / "docs" / "page.md").write_text("\n".join(page_lines) + "\n")
    for image in images:
        (tmp_path / "docs" / "images" / image).write_bytes(b"png")
    return tmp_path


def test_check_names_every_kind_of_problem(tmp_path):
    root = _tree(
        tmp_path,
        [
            *_block("known", "x"),
            "<!-- evidence:orphan -->",  # no producer, no generated line
            "typed",
            "<!-- /evidence:orphan -->",
            "<!-- history:old -->",
            "<!-- measured at commit 0000000 by python -m x; not rerun by "
            "make evidence -->",
            "<!-- /history:old -->",
            "![figure](images/hand_made.png)",
        ],
        images=("hand_made.png",),
    )
    producers = (
        Producer("known", "docs/page.md", "timing_tables:skin"),
        Producer("elsewhere", "docs/page.md", "timing_tables:nothing"),
    )
    (root / ".git").mkdir()  # an empty repository: no commit exists
    problems = "\n".join(check(root, producers))
    assert "block orphan has no producer" in problems
    assert "block orphan does not start with" in problems
    assert "history old: no commit 0000000" in problems
    assert "shows images/hand_made.png, which no producer writes" in problems
    assert "hand_made.png: no producer writes it" in problems
    assert "producer elsewhere: no block in docs/page.md" in problems
    assert "producer elsewhere: module" in problems  # no such function
    assert "known" not in problems


SKIN_RESULTS = {
    "speed_scaler_step_us": 12.5,
    "python_leafsystem_step_us": 5.0,
    "skin_sample_us": 130.0,
    "skin_measure_point_queries_us": 260.0,
    # speed_scaler_ruckig_us and skin_sample_far_us missing: rows dropped.
}


def test_a_timing_block_is_written_from_bench_json(tmp_path, capsys):
    root = _tree(tmp_path, ["# Skin", "", *_block("skin_timing"), "end"])
    bench = root / "bench.json"
    bench.write_text(
        json.dumps(
            {
                "machine": {"cpus": 2},
                "runs": {
                    "bench_skin": {
                        "started_utc": "2026-12-18 09:00",
                        "commit": "abc1234",
                        "load_average": [1.5, 2.25],
                        "seconds": 30.0,
                    }
                },
                "results": {"bench_skin": SKIN_RESULTS},
            }
        )
    )
    producers = (
        Producer("skin_timing", "docs/page.md", "timing_tables:skin"),
    )
    context = EvidenceContext(root, bench_json=bench)
    assert evidence.run(["skin_timing"], context, producers) == {}
    page = (root / "docs" / "page.md").read_text()
    (block,) = parse_blocks("page.md", page.splitlines())
    body = "\n".join(block.body)
    assert block.body[0] == generated_line("skin_timing")
    assert "2026-12-18 09:00 UTC at commit `abc1234`" in body
    assert "load average 1.5 → 2.25 on 2 cores" in body
    # 12.5 / 5.0 and 130 / 260, as the table's ratio column.
    assert (
        "| `speed_scaler_step_us` (one update through the Simulator) "
        "| 12.5 | 5 (Python LeafSystem step) | 2.50 |" in body
    )
    assert "| 130 | 260 (Drake point queries) | 0.50 |" in body
    assert "ruckig" not in body
    assert "speed_scaler_ruckig_us" in capsys.readouterr().err
    assert page.startswith("# Skin\n\n<!-- evidence:skin_timing -->")
    assert page.endswith("<!-- /evidence:skin_timing -->\nend\n")
    # A merge that rewrote the page: --reapply puts the last output back.
    path = root / "docs" / "page.md"
    path.write_text("# Merged\n" + "\n".join(_block("skin_timing", "x")))
    assert evidence.reapply([], context, producers) == ["skin_timing"]
    block_text = page[page.index("<!-- evidence") : page.index("\nend\n")]
    assert path.read_text() == "# Merged\n" + block_text


def test_a_producer_without_its_input_fails_alone(tmp_path):
    root = _tree(tmp_path, [*_block("skin_timing", "kept")])
    producers = (
        Producer("skin_timing", "docs/page.md", "timing_tables:skin"),
    )
    before = (root / "docs" / "page.md").read_text()
    context = EvidenceContext(root, bench_json=root / "missing.json")
    failed = evidence.run(["skin_timing"], context, producers)
    assert "run `make bench` first" in failed["skin_timing"]
    assert (root / "docs" / "page.md").read_text() == before


def test_readme_timing_shows_the_running_cycle_and_the_peers(tmp_path):
    from closerange.analysis.timing_tables import CYCLE_STAGES, readme_timing

    monitor = {"cycle_ms": 40.0, "cycle_cpu_ms": 30.0, "cycle_p99_ms": 60.0}
    for k, (stage, _) in enumerate(CYCLE_STAGES):
        monitor[f"cycle_{stage}_ms"] = float(k + 1)
        monitor[f"cycle_{stage}_cpu_ms"] = 0.5 * (k + 1)
    monitor["cycle_mean_ms"] = sum(range(1, len(CYCLE_STAGES) + 1))
    peers = {
        "kinect_sets_ms": 4.0,
        "kinect_sets_cpu_ms": 3.0,
        "octomap_same_points_ms": 400.0,
        "octomap_same_points_cpu_ms": 300.0,
        "open3d_missing": 1.0,
    }
    bench = tmp_path / "bench.json"
    bench.write_text(
        json.dumps(
            {
                "machine": {"cpus": 2},
                "runs": {},
                "results": {
                    "bench_monitor": monitor,
                    "bench_peers": peers,
                },
            }
        )
    )
    body = readme_timing(EvidenceContext(tmp_path, bench_json=bench))
    assert "| self-filters, 2 Kinects (virtual renders) | 1 | 0.5 |" in body
    assert "| **cycle, mean** (sum of the stages) | **36** |" in body
    assert "| **cycle, median** (`cycle_ms`) | **40** | 30 |" in body
    assert "| cycle, p99 | 60 |" in body
    # ours / OctoMap in CPU time: 3 / 300.
    assert "(`discretize=False`) | 400 | 300 | 0.01 |" in body
    assert "| Open3D TSDF | not installed" in body
    assert "real time" not in body  # no bench_realtime results: no line
