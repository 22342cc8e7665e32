"""The documentation site (docs/, mkdocs.yml): its Python blocks run, its generated tables are complete.

* Every ```python block of every page under docs/ runs. A page's blocks run in order in one
  namespace (a page is one Python session, as a reader copies it), from a temporary working
  folder, twice: the printout must be the same both times (seeded), non-empty for every block and
  free of NaN, and no block imports an old (moved) module path. A block that imports an optional extra that is not installed (torch, SB3, ...)
  skips the rest of its page, naming the extra.
* The tables that ``docs/hooks.py`` renders at build time: every ``<!-- gen:NAME -->`` marker of a
  page is known, and the config reference lists every key of a scenario file with its docstring
  entry (a field without one fails the build).
* The shell commands of the site never rewrite tracked files (only the maintainers' page does).
* Every page is in the nav of mkdocs.yml (``mkdocs build --strict`` checks the rest in CI).
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import io
import pathlib
import re
import sys
import typing
import warnings

import pytest
import yaml

ROOT = pathlib.Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
sys.path.insert(0, str(DOCS))

import hooks  # noqa: E402  (docs/hooks.py)
from griffe_rst import rst_to_markdown, split_grouped_entries  # noqa: E402

_BLOCK = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)
#: modules of optional extras -> the extra that installs them
EXTRAS = {"torch": "rl", "stable_baselines3": "rl", "ray": "ray", "optuna": "tune", "minari": "demos",
          "torchrl": "torchrl", "benchmarl": "benchmarl", "supersuit": "test"}
PAGES = sorted(p for p in DOCS.rglob("*.md"))
CODE_PAGES = [p for p in PAGES if _BLOCK.search(p.read_text(encoding="utf-8"))]


def python_blocks(text: str) -> list[str]:
    return [m.group(1) for m in _BLOCK.finditer(text)]


def _missing_extra(code: str) -> tuple[str, str] | None:
    for mod in re.findall(r"^\s*(?:import|from)\s+([A-Za-z_]\w*)", code, re.M):
        if mod in EXTRAS and importlib.util.find_spec(mod) is None:
            return mod, EXTRAS[mod]
    return None


def _run_page(blocks: list[str], name: str) -> tuple[list[str], str | None]:
    """Run the blocks in one namespace; the printout of each, and why the rest was skipped (or None)."""
    ns: dict = {"__name__": "__main__"}
    outs = []
    for k, code in enumerate(blocks):
        missing = _missing_extra(code)
        if missing:
            return outs, f"{name} block {k} and later need {missing[0]} (the '{missing[1]}' extra)"
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf), warnings.catch_warnings():
            # the site shows the current module paths, never the old flat ones (they warn)
            warnings.filterwarnings("error", message=r"rise_formation_env\.\S+ moved to ", category=DeprecationWarning)
            exec(compile(code, f"{name} python block {k}", "exec"), ns)
        outs.append(buf.getvalue())
    return outs, None


def test_site_has_python_blocks_and_the_extractor_finds_them():
    assert {p.name for p in CODE_PAGES} >= {"getting-started.md", "environment.md", "config.md", "tutorial.md"}
    assert python_blocks("x\n```python\nprint(1)\n```\n```bash\nls\n```\n```python\nprint(2)\n```\n") == [
        "print(1)\n", "print(2)\n"]


@pytest.mark.parametrize("page", CODE_PAGES, ids=[p.stem for p in CODE_PAGES])
def test_page_python_blocks_run_and_are_reproducible(page, tmp_path, monkeypatch):
    blocks = python_blocks(page.read_text(encoding="utf-8"))
    name = str(page.relative_to(ROOT))
    runs = []
    for attempt in ("first", "second"):
        work = tmp_path / attempt
        work.mkdir()
        monkeypatch.chdir(work)
        runs.append(_run_page(blocks, name))
    (first, skipped), (second, _) = runs
    for k, out in enumerate(first):
        assert out.strip(), f"{name} python block {k} prints nothing"
        assert "nan" not in out.lower(), f"{name} python block {k}:\n{out}"
    assert first == second, f"{name}: the printout differs between two runs"
    if skipped:
        pytest.skip(skipped)


def test_every_generated_table_marker_is_known_and_rendered():
    seen = set()
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        seen |= set(re.findall(r"^<!-- gen:([a-z0-9-]+) -->$", text, re.M))
        out = hooks.render(text, page.name)
        assert not re.search(r"^<!-- gen:", out, re.M)
    assert seen == set(hooks.GENERATORS), (seen, set(hooks.GENERATORS))
    with pytest.raises(ValueError, match="unknown generated table 'nope'"):
        hooks.render("<!-- gen:nope -->\n")


def _keys(cls: type, prefix: str = "") -> list[str]:
    """Every dotted key of a scenario file below ``cls`` (``[]``/``<name>`` for list and mapping entries)."""
    out = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        out.append(key)
        tp = hints[f.name]
        origin = typing.get_origin(tp)
        for sub in hooks._dataclass_args(tp):
            out += _keys(sub, f"{key}[]" if origin is tuple else f"{key}.<name>" if origin is dict else key)
    return out


def test_config_reference_lists_every_scenario_key_with_its_docstring():
    from rise_formation_env.sim.config import ScenarioConfig, load_scenario, to_dict

    ref = hooks.config_reference()
    keys = _keys(ScenarioConfig)
    assert len(keys) > 100
    sections = {m.group(1) for m in re.finditer(r"^#+ `([^`]+)` \{#", ref, re.M)}
    for key in keys:
        section, _, name = key.rpartition(".")
        assert section == "" or section in sections, f"config reference has no section {section!r}"
        assert f"| `{name}` |" in ref, f"config reference lacks {key!r}"
    # every key of a shipped scenario file is documented
    data = to_dict(load_scenario("paper_scenario2"))
    for sec, body in data.items():
        if isinstance(body, dict) and sec in sections:
            for k in body:
                assert f"| `{k}` |" in ref, f"{sec}.{k}"
    # the defaults come from the dataclasses, the meaning from the docstrings
    assert re.search(r"^\| `dt` \| float \| `0.001` \| physics step, s, in \(0, 0.1\]", ref, re.M)
    assert re.search(r"^\| `tau_max` \| float \| `300.0` \| wheel torque bound", ref, re.M)


def test_attribute_docs_parse_wrapped_names_and_continuations():
    class Demo:
        """Demo.

        Attributes:
            a: first, m,
                continued.
            b, c,
            d: shared text.
        """

    assert hooks.attribute_docs(Demo) == {"a": "first, m, continued.", "b": "shared text.", "c": "shared text.",
                                         "d": "shared text."}


def test_docstring_rst_becomes_markdown():
    doc = ("Intro, see :func:`~rise_formation_env.bench.evaluation.evaluate`.\n\n"
           "=====  ==========\nkey    content\n=====  ==========\n``a``  first |x|\n"
           "       continued\n``b``  second\n=====  ==========\n\nUsage::\n\n    x = 1\n    print(x)\n\nEnd.")
    md = rst_to_markdown(doc)
    assert "see `evaluate`." in md
    assert "| key | content |" in md and "| ``a`` | first \\|x\\| continued |" in md and "| ``b`` | second |" in md
    assert "Usage:\n\n```\nx = 1\nprint(x)\n```" in md and md.endswith("End.")
    headerless = rst_to_markdown("T.\n\n====  ====\nA     one\nB     two\n      more\n====  ====\n")
    assert "| A | one |" in headerless and "| B | two more |" in headerless
    assert rst_to_markdown('Intro.\n>>> d["a"]["b"]\n1\n\nText.') == 'Intro.\n\n```pycon\n>>> d["a"]["b"]\n1\n```\n\nText.'


def test_grouped_docstring_entries_become_one_per_name():
    doc = "F.\n\nArgs:\n    v, omega: velocities,\n        m/s and rad/s.\n    x: one.\n    a, b,\n    c: wrapped.\n\nReturns:\n    y."
    assert split_grouped_entries(doc) == (
        "F.\n\nArgs:\n    v: velocities,\n        m/s and rad/s.\n    omega: velocities,\n        m/s and rad/s.\n"
        "    x: one.\n    a: wrapped.\n    b: wrapped.\n    c: wrapped.\n\nReturns:\n    y.")


def test_site_shell_commands_never_rewrite_tracked_files():
    for page in PAGES:
        if page.name == "MAINTAINING.md":  # the maintainers' step regenerates tracked files by design
            continue
        text = re.sub(r"<!-- (\w+):begin -->.*?<!-- \1:end -->", "", page.read_text(encoding="utf-8"), flags=re.S)
        shell = "\n".join(re.findall(r"```bash\n(.*?)```", text, re.S))
        assert "--readme" not in shell, page.name
        assert "docs/" not in shell and "benchmarks/results" not in shell, page.name


def _nav_files(nav) -> list[str]:
    out = []
    for item in nav:
        value = next(iter(item.values())) if isinstance(item, dict) else item
        out += _nav_files(value) if isinstance(value, list) else [value]
    return out


def test_every_page_is_in_the_nav():
    cfg = yaml.load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"), Loader=yaml.SafeLoader)
    nav = set(_nav_files(cfg["nav"]))
    pages = {str(p.relative_to(DOCS)) for p in PAGES}
    assert pages == nav, {"not in the nav": sorted(pages - nav), "missing": sorted(nav - pages)}


def test_readme_links_to_the_site_resolve():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    links = [t for t in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text) if "://" not in t]
    assert {"docs/getting-started.md", "docs/environment.md", "docs/tutorial.md", "docs/config.md"} <= set(links)
    for target in links:
        assert (ROOT / target).exists(), f"README links to {target}, which does not exist"
