"""The documents a newcomer is sent to exist in the checkout."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _referenced_documents(text: str, markdown: bool = True) -> set[str]:
    """Markdown links (in markdown) and documents named in backticks: by convention a
    document's name is upper case (``README.md``, ``MODEL_CARD.md``), an output's is not
    (``table.md``)."""
    links = re.findall(r"\]\(([^)#\s]+)\)", text) if markdown else []
    named = re.findall(r"`((?:[\w.-]+/)*[A-Z][A-Z_]*\.md)`", text)
    return {ref for ref in links + named if not ref.startswith(("http://", "https://"))}


def test_every_document_the_readme_and_code_name_exists():
    sources = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "arm_nbv").rglob("*.py"))]
    missing = []
    for source in sources:
        for ref in _referenced_documents(source.read_text(), markdown=source.suffix == ".md"):
            if not ((source.parent / ref).exists() or (ROOT / ref).exists() or any(ROOT.rglob(Path(ref).name))):
                missing.append(f"{source.relative_to(ROOT)} -> {ref}")
    assert not missing, missing
    assert (ROOT / "docs" / "architecture.md").is_file()


def test_the_reference_finder_sees_a_missing_document(tmp_path):
    # The check above reads both link forms; a name it cannot see would make it pass vacuously.
    refs = _referenced_documents("see [the design](docs/nowhere.md), `DESIGN.md` and the output `table.md`")
    assert refs == {"docs/nowhere.md", "DESIGN.md"}
