"""The README's Layout section names every module of the package, and only modules that exist."""

import re

from conftest import ROOT


def _named_modules():
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Layout"):]
    start = section.index("```") + 3
    block = section[start:section.index("```", start)]
    named, folders = set(), {}
    for line in block.splitlines():
        if not line.startswith(" "):  # a top-level entry: pairgs_ros/ holds the lines below it
            top = line.split()[0].rstrip("/") if line.strip() else None
            continue
        if top != "pairgs_ros":
            continue
        indent = len(line) - len(line.lstrip())
        first = line.split()[0]
        folder = "pairgs_ros"
        if first.endswith("/"):
            folders[indent] = (folders.get(indent - 2, "pairgs_ros") if indent > 2 else "pairgs_ros") + "/" + first[:-1]
            folder = folders[indent]
        named |= {f"{folder}/{module}" for module in re.findall(r"\b[\w-]+\.py\b", line)}
    return named


def test_layout_names_every_module_and_nothing_else():
    named = _named_modules()
    modules = {str(path.relative_to(ROOT)) for path in (ROOT / "pairgs_ros").rglob("*.py")
               if path.name not in ("__init__.py", "__main__.py")}
    assert sorted(modules - named) == [], "modules missing from the README's layout"
    assert sorted(named - modules) == [], "the README's layout names modules that do not exist"
