"""The README and docs/: short README, every page linked from it, every relative link resolving
(to a file, and to a heading where it names one), the generated configuration reference up to
date, and the README's Python example running as written."""

import re
from pathlib import Path

from dvlprob import config_reference
from tests.conftest import ROOT

README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
#: A newcomer reads the README in five minutes (issue 16).
README_MAX_LINES = 200
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)|!\[[^\]]*\]\(([^)\s]+)\)")


def anchors(path: Path) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to hyphens."""
    heads = re.findall(r"^#+ (.+)$", path.read_text(), re.M)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in heads}


def relative_links(path: Path) -> list[str]:
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)  # not inside code blocks
    return [a or b for a, b in LINK.findall(text) if not re.match(r"[a-z]+:", a or b)]


def test_readme_is_short_and_says_how_to_start():
    text = README.read_text()
    assert len(text.splitlines()) <= README_MAX_LINES
    assert "make run" in text and "make test" in text and "docs/" in text


def test_every_docs_page_is_linked_from_the_readme():
    linked = {(README.parent / link.split("#")[0]).resolve() for link in relative_links(README)}
    assert DOCS and [p for p in DOCS if p.resolve() not in linked] == []


def test_every_relative_link_resolves():
    broken = []
    for page in [README, *DOCS]:
        for link in relative_links(page):
            target, _, anchor = link.partition("#")
            path = (page.parent / target).resolve() if target else page
            if not path.exists() or (anchor and path.suffix == ".md" and anchor not in anchors(path)):
                broken.append(f"{page.relative_to(ROOT)}: {link}")
    assert broken == []


def test_a_broken_link_is_found(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("# Title\n[ok](#title) [gone](missing.md) [bad anchor](#nowhere)\n```\n[code](skipped.md)\n```\n")
    assert relative_links(page) == ["#title", "missing.md", "#nowhere"]
    assert anchors(page) == {"title"}


def test_configuration_reference_is_up_to_date():
    page = (ROOT / "docs" / "configuration.md").read_text()
    assert page == config_reference.markdown(), "run: python -m dvlprob.config_reference > docs/configuration.md"
    for group in ("data", "dvl", "dropout", "ekf", "nav", "error_model", "estimator", "experiment", "tracking"):
        assert f"## `{group}`" in page
    assert "| `ekf.update` |" in page and "| `estimator.trainer.lr` |" in page and "| `seed` |" in page


def test_readme_python_example_runs():
    (code,) = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    exec(compile(code, "README.md", "exec"), {"print": lambda *a: None})


def test_the_reference_attaches_each_comment_to_its_own_key():
    """Every field with a ``#:`` comment directly above it shows that comment in its row, a field
    a subclass overrides without one shows its base's, and a table cell keeps ``|v|`` (issue 32:
    dvl.beam_scale showed the clock offset's text, CalibratedLSConfig's covariance name's, |v| read /v/)."""
    import dataclasses

    from dvlprob import config
    from dvlprob.config_reference import GROUP_SCHEMAS, field_comments, key_comments

    schemas = [config.Config, *(c for group in GROUP_SCHEMAS.values() for c in group)]
    checked = 0
    for cls in schemas:
        meaning = key_comments(cls)
        for c in cls.__mro__:
            if dataclasses.is_dataclass(c):
                own, _ = field_comments(c)
                for name, text in own.items():
                    if c is cls or name not in field_comments(cls)[0]:
                        assert meaning[name] == (field_comments(cls)[0].get(name) or text), (cls.__name__, name)
                        checked += 1
    assert checked > 100
    page = (ROOT / "docs" / "configuration.md").read_text()
    row = lambda key: next(line for line in page.splitlines() if line.startswith(f"| `{key}` |"))  # noqa: E731
    assert "scale error per beam" in row("dvl.beam_scale") and "clock" not in row("dvl.beam_scale")
    assert "clock" not in row("dvl.noise_speed_coeff") and "\\|v\\|" in row("dvl.noise_speed_coeff")
    calibrated = page[page.index("`CalibratedLSConfig`"):]
    assert "propagated" in calibrated[calibrated.index("| `estimator.covariance` |"):].splitlines()[0]
    assert "option family" not in calibrated[calibrated.index("| `estimator.covariance` |"):].splitlines()[0]
