"""The README and docs/: every scenario key documented, a short front page linking every page, no broken link."""

import re
import types
import typing
from pathlib import Path

from pydantic import BaseModel

from deploy.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
SCENARIOS_PAGE = DOCS / "scenarios.md"
README_MAX_LINES = 300

LINK = re.compile(r"\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")  # [text](target) and ![alt](target)
FENCE = re.compile(r"^(```|~~~).*?^\1", re.DOTALL | re.MULTILINE)
CODE_SPAN = re.compile(r"`[^`\n]*`")


def _models_in(annotation, in_list: bool = False) -> list[tuple[type[BaseModel], bool]]:
    """The pydantic models a field's type holds, each with whether it sits in a list (list[M], Optional[M], unions)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [(annotation, in_list)]
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Annotated:
        return _models_in(args[0], in_list)
    if origin in (list, tuple, set, frozenset):
        return [m for a in args if a is not Ellipsis for m in _models_in(a, True)]
    if origin in (typing.Union, types.UnionType):
        return [m for a in args for m in _models_in(a, in_list)]
    return []  # a leaf: str, float, Literal[...], dict[str, Any] (a free-form table such as control.params)


def scenario_keys(model: type[BaseModel], prefix: str = "") -> list[str]:
    """Every key's dotted path: `agents.count`; entries of a list of tables as `network.links[].src`."""
    keys = []
    for name, field in model.model_fields.items():
        path = prefix + name
        nested = _models_in(field.annotation)
        if not nested:
            keys.append(path)
        for sub, in_list in nested:
            keys += scenario_keys(sub, path + ("[]." if in_list else "."))
    return list(dict.fromkeys(keys))


def missing_keys(model: type[BaseModel], page_text: str) -> list[str]:
    """The keys of `model` whose dotted path does not appear in backticks in the page."""
    return [k for k in scenario_keys(model) if f"`{k}`" not in page_text]


def relative_links(markdown: str) -> list[str]:
    """The link and image targets of a markdown text that point at files: no http(s), mailto or #anchor-only
    targets, and nothing inside code blocks or code spans."""
    text = CODE_SPAN.sub("", FENCE.sub("", markdown))
    targets = []
    for target in LINK.findall(text):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.IGNORECASE) or target.startswith("#"):
            continue
        targets.append(target)
    return targets


def broken_links(page: Path) -> list[str]:
    """The relative links of `page` whose file (the target without its #anchor) does not exist."""
    broken = []
    for target in relative_links(page.read_text(encoding="utf-8")):
        path = target.split("#", 1)[0].split("?", 1)[0]
        if not (page.parent / path).exists():
            broken.append(target)
    return broken


def doc_pages() -> list[Path]:
    return sorted(DOCS.glob("*.md"))


def test_every_scenario_key_is_on_the_scenarios_page():
    keys = scenario_keys(Scenario)
    assert len(keys) > 100 and "agents.count" in keys and "network.links[].src" in keys  # the walker walked
    missing = missing_keys(Scenario, SCENARIOS_PAGE.read_text(encoding="utf-8"))
    assert not missing, f"{SCENARIOS_PAGE.relative_to(ROOT)} does not name these scenario keys: {', '.join(missing)}"


def test_the_key_check_reports_a_key_the_page_does_not_name():
    """Control experiment: a made-up schema with one undocumented key, top level, nested, optional and in a list."""

    class Inner(BaseModel):
        documented: int = 0
        undocumented: int = 0

    class Made(BaseModel):
        name: str = ""
        inner: Inner = Inner()
        maybe: Inner | None = None
        items: list[Inner] = []
        either: typing.Union[Inner, str] = ""
        hidden_top: float = 0.0

    assert scenario_keys(Made) == ["name", "inner.documented", "inner.undocumented", "maybe.documented",
                                   "maybe.undocumented", "items[].documented", "items[].undocumented",
                                   "either.documented", "either.undocumented", "hidden_top"]
    page = "`name` `inner.documented` `maybe.documented` `items[].documented` `either.documented` and hidden_top"
    assert missing_keys(Made, page) == ["inner.undocumented", "maybe.undocumented", "items[].undocumented",
                                        "either.undocumented", "hidden_top"]


def test_readme_is_short_and_links_every_docs_page():
    text = README.read_text(encoding="utf-8")
    lines = len(text.splitlines())
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines, at most {README_MAX_LINES}"
    linked = {target.split("#", 1)[0] for target in relative_links(text)}
    pages = doc_pages()
    assert pages, "docs/ holds no .md page"
    unlinked = [p.name for p in pages if f"docs/{p.name}" not in linked]
    assert not unlinked, f"README.md links no docs/ page named: {', '.join(unlinked)}"


def test_every_relative_link_points_at_a_file():
    broken = {str(page.relative_to(ROOT)): broken_links(page) for page in [README, *doc_pages()]}
    broken = {page: targets for page, targets in broken.items() if targets}
    assert not broken, f"links to missing files: {broken}"


def test_the_link_check_finds_a_broken_link(tmp_path):
    """Control experiment: a page with a good link, a good image, an external link, an anchor, a link inside code
    and one broken link: only the broken one is reported."""
    (tmp_path / "there.md").write_text("# there\n", encoding="utf-8")
    (tmp_path / "shot.png").write_bytes(b"\x89PNG\r\n")
    page = tmp_path / "page.md"
    page.write_text("[ok](there.md#there) ![shot](shot.png) [web](https://example.org/x.md) [top](#top)\n"
                    "`[code](nowhere.md)`\n```\n[fenced](nowhere-either.md)\n```\n"
                    "and [gone](missing/page.md).\n", encoding="utf-8")
    assert relative_links(page.read_text(encoding="utf-8")) == ["there.md#there", "shot.png", "missing/page.md"]
    assert broken_links(page) == ["missing/page.md"]
