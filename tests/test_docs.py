"""Every model unit has its docs page with the headings of a LAMMPS style page, and the page names
every config key of the law with its default (docs/design.md, "Laws as units")."""
from pathlib import Path

import pytest

from taichi_dem.physics import registry

DOCS = Path(__file__).resolve().parent.parent / "docs" / "models"
HEADINGS = ("## Syntax", "## Equations", "## Parameters", "## Restrictions", "## Tests", "## References")
UNITS = [law.__name__.rsplit(".", 1)[-1] for law in registry.LAWS] + ["sinter_bridge", "walls", "background_damping"]


@pytest.mark.parametrize("unit", UNITS)
def test_every_unit_has_a_page_with_the_headings(unit):
    text = (DOCS / f"{unit}.md").read_text(encoding="utf-8")
    missing = [h for h in HEADINGS if h not in text]
    assert not missing, f"docs/models/{unit}.md lacks {missing}"


@pytest.mark.parametrize("law", registry.LAWS, ids=lambda law: law.__name__.rsplit(".", 1)[-1])
def test_every_key_of_a_law_is_documented_on_its_page(law):
    text = (DOCS / f"{law.__name__.rsplit('.', 1)[-1]}.md").read_text(encoding="utf-8")
    keys = list(law.Config.model_fields)
    assert [k for k in keys if f"`{k}`" not in text] == []


def test_the_tests_a_page_cites_exist():
    """A page's "Tests" section names test functions that are in the suite."""
    root = DOCS.parent.parent / "tests"
    for page in DOCS.glob("*.md"):
        section = page.read_text(encoding="utf-8").split("## Tests", 1)[1].split("## ", 1)[0]
        for ref in section.replace("\n", " ").split("`"):
            if "::" in ref:
                path, name = ref.split("::", 1)
                assert f"def {name}(" in (root.parent / path).read_text(encoding="utf-8"), f"{page.name}: {ref}"


def test_every_test_file_the_docs_name_exists():
    """Paths `tests/...py` (and `tests/...py::name`) in README.md and docs/ are in the suite: a
    moved or renamed test leaves no stale reference."""
    import re

    root = DOCS.parent.parent
    for page in [root / "README.md", *root.glob("docs/**/*.md")]:
        for path, name in re.findall(r"(tests/[\w/]+\.py)(?:::(\w+))?", page.read_text(encoding="utf-8")):
            assert (root / path).is_file(), f"{page.name}: {path}"
            assert not name or f"def {name}(" in (root / path).read_text(encoding="utf-8"), f"{page.name}: {name}"
