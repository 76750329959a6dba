"""The documents a user reads first: kept in step with the code."""

import re
from pathlib import Path

import pytest

from tribocell.config import Config, flatten_keys

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_no_control_characters(path):
    """A tab or form feed in a formula is a LaTeX escape (\\tag, \\frac) that a Python
    string ate; theory §5.9 lost eqs. 5.9–5.9c that way."""
    text = path.read_text(encoding="utf-8")
    bad = [(text.count("\n", 0, m.start()) + 1, repr(m.group())) for m in re.finditer(r"[\t\f\v\r]", text)]
    assert not bad, f"{path.name}: control characters at lines {bad[:10]}"


def test_default_toml_names_every_key():
    """examples/default.toml 'lists every key with comments' (README): each key of the
    config appears in it, set or commented out (its values are checked in test_config)."""
    text = (ROOT / "examples" / "default.toml").read_text(encoding="utf-8")
    section, named = "", set()
    for line in text.splitlines():
        head = re.match(r"\s*#?\s*\[+([\w.]+)\]+", line)
        if head:
            section = head.group(1)
            named.add(section)
            continue
        key = re.match(r"\s*#?\s*(\w+)\s*=", line)
        if key and section:
            named.add(f"{section}.{key.group(1)}")
    keys = flatten_keys(Config().model_dump(mode="json"))
    missing = [k for k in keys if k not in named and not any(k.startswith(n + ".") for n in named)]
    assert not missing, f"examples/default.toml does not name {missing}"
