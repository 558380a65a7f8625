"""README.md and the guide stay true: their Python examples run, their links and the repository paths
they name exist, and the README's install/test commands are CI's."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs" / "guide").glob("*.md")), ROOT / "docs" / "performance.md"]
BLOCKS = [(doc, i, block) for doc in DOCS
          for i, block in enumerate(re.findall(r"```python\n(.*?)```", doc.read_text(), flags=re.S))]
#: a path in backticks that starts at one of the repository's top-level folders
PATH_RE = re.compile(r"`((?:prism_rl|conf|docs|tests|\.ci)/[A-Za-z0-9_./-]*)`")
LINK_RE = re.compile(r"\]\(([^)\s]+)\)")


def _anchor(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_readme_is_short_and_has_examples():
    assert len(README.splitlines()) <= 250
    assert sum(doc.name == "README.md" and doc.parent == ROOT for doc, _, _ in BLOCKS) >= 2


@pytest.mark.parametrize("doc,index,block", BLOCKS, ids=[f"{d.relative_to(ROOT)}:{i}" for d, i, _ in BLOCKS])
def test_python_example_runs(doc, index, block):
    exec(compile(block, f"{doc.relative_to(ROOT)} python block {index}", "exec"), {"__name__": "readme"})


@pytest.mark.parametrize("doc", DOCS, ids=[str(d.relative_to(ROOT)) for d in DOCS])
def test_links_and_paths_exist(doc):
    text = doc.read_text()
    missing = []
    for target in LINK_RE.findall(text):
        if re.match(r"[a-z]+://", target) or target.startswith("mailto:"):
            continue
        path, _, anchor = target.partition("#")
        file = (doc.parent / path).resolve() if path else doc
        if not file.exists():
            missing.append(f"link {target}")
        elif anchor and file.suffix == ".md":
            anchors = {_anchor(h) for h in re.findall(r"^#+ (.*)$", file.read_text(), flags=re.M)}
            if anchor not in anchors:
                missing.append(f"anchor {target}")
    for path in PATH_RE.findall(text):
        if re.search(r"-v\d+$", path):  # a gymnasium id such as prism_rl/CrowdNav-v0
            continue
        if not (ROOT / path.rstrip("/.")).exists():
            missing.append(f"path {path}")
    assert not missing, f"{doc.relative_to(ROOT)} names what does not exist: {missing}"


def test_nothing_points_outside_the_repository():
    outside = "../" + "shared"  # the folder beside a development checkout, not in a user's clone
    for doc in DOCS:
        assert outside not in doc.read_text(), doc


def test_ci_runs_the_readme_commands():
    ci = (ROOT / ".ci" / "run").read_text()
    install = re.search(r"## Install\n\n```bash\n(.*?)\n```", README, flags=re.S).group(1).strip()
    test = re.search(r"## Test\n\n```bash\n(.*?)\n```", README, flags=re.S).group(1).strip()
    assert install in ci and test in ci
