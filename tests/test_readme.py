"""The README's newcomer path holds: every shipped scenario is presented with
a picture, and the tables that point into the tree (seed method → module →
system, the layout) name paths and systems that exist."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _section(title):
    start = README.index(f"\n## {title}")
    end = README.find("\n## ", start + 1)
    return README[start : end if end > 0 else None]


def _table_rows(section):
    rows = [
        [cell.strip() for cell in line.strip().strip("|").split("|")]
        for line in section.splitlines()
        if line.startswith("|")
    ]
    return rows[2:]  # below the header and its separator


def test_every_scenario_has_a_subsection_with_a_picture():
    section = _section("Scenarios")
    subsections = re.split(r"\n### ", section)[1:]
    for yaml in sorted((ROOT / "diagrams" / "scenarios").glob("*.yaml")):
        name = yaml.stem
        # A heading names the scenario, or its family: `nsb_case1` …
        # `nsb_case4` presents nsb_case2 too.
        family = re.sub(r"\d.*$", "", name)
        matches = [
            s
            for s in subsections
            if re.search(rf"\b{name}\b|`{family}\d", s.split("\n")[0])
        ]
        assert matches, f"scenario {name} is not presented in the README"
        images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", matches[0])
        assert images, f"scenario {name}'s subsection has no picture"
        for image in images:
            assert (ROOT / image).exists(), image


def _top_level_names(path):
    tree = ast.parse(path.read_text())
    return {
        node.name
        for node in tree.body
        if isinstance(node, (ast.ClassDef, ast.FunctionDef))
    }


def test_each_seed_method_names_an_existing_module_and_system():
    rows = _table_rows(_section("Where each seed method lives"))
    assert len(rows) >= 20
    for seed, method, module, systems in rows:
        path = ROOT / module.strip("`")
        assert path.is_file(), f"{seed} {method}: no {module}"
        defined = _top_level_names(path)
        for system in re.findall(r"`([A-Za-z_]+)`", systems):
            assert system in defined, f"{system} is not defined in {module}"


def test_the_layout_table_shows_the_tree():
    rows = _table_rows(_section("Layout"))
    listed = {row[0].strip("`").rstrip("/") for row in rows}
    for path in listed:
        assert (ROOT / path).is_dir(), path
    subpackages = {
        f"systems/{p.parent.name}"
        for p in (ROOT / "systems").glob("*/__init__.py")
    }
    assert subpackages <= listed, subpackages - listed
