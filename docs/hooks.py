"""MkDocs hooks: the site's generated tables, rendered at build time from the package itself.

A page asks for a table with a marker line ``<!-- gen:NAME -->``; :func:`on_page_markdown`
replaces it with the Markdown of ``GENERATORS[NAME]``. Nothing generated is committed, so the
tables cannot drift from the code:

* ``config-reference``: every field of a scenario file, section by section, from the frozen
  config dataclasses (``dataclasses.fields``: dotted key, type, default) and the ``Attributes:``
  entries of their docstrings (unit, range, meaning);
* ``observation-fields`` / ``knn-observation-fields``: the observation layout tables
  (``OBSERVATION_FIELDS``, ``KNN_FIELDS``: name, size, unit, content);
* ``scenarios``: the shipped scenarios and their descriptions;
* ``controllers``: every controller, its variants and the parameters each variant sets;
* ``aliases``: the short keyword overrides of ``parallel_env``;
* ``feature-fields``: the rotation-invariant features for learning (``features.feature_table``).

Pages are also read as CommonMark reads them on GitHub where Python-Markdown differs
(:func:`commonmark_brackets`). An unknown marker fails the build (``mkdocs build --strict`` is what CI runs).
"""

from __future__ import annotations

import dataclasses
import inspect
import os
import re
import sys
import types
import typing
from typing import Any, Callable

_DOCS = os.path.dirname(os.path.abspath(__file__))
_ROOT = os.path.dirname(_DOCS)
for _p in (_ROOT, _DOCS):  # the checkout's package (not another installed copy) and griffe_rst
    if _p not in sys.path:
        sys.path.insert(0, _p)

from griffe_rst import escape_cell, rst_to_markdown  # noqa: E402

_MARKER = re.compile(r"^<!-- gen:([a-z0-9-]+) -->$", re.M)


# ---------------------------------------------------------------------------
# Docstring "Attributes:" sections
# ---------------------------------------------------------------------------


def attribute_docs(cls: type) -> dict[str, str]:
    """``name -> description`` from the ``Attributes:`` section of ``cls``'s docstring.

    An entry is ``name: text`` (or ``a, b: text`` for several names) indented under the
    section header; deeper-indented lines continue it.
    """
    doc = inspect.cleandoc(cls.__doc__ or "")
    lines = doc.splitlines()
    out: dict[str, str] = {}
    try:
        start = next(i for i, ln in enumerate(lines) if ln.strip() == "Attributes:")
    except StopIteration:
        return out
    base = None
    names: list[str] = []
    pending: list[str] = []  # "a, b, c," at the entry indent: a list of names wrapped onto the next line
    for ln in lines[start + 1:]:
        if not ln.strip():
            continue
        ind = len(ln) - len(ln.lstrip())
        if ind == 0:
            break
        if base is None:
            base = ind
        m = re.match(r"^([A-Za-z_][\w]*(?:,\s*[A-Za-z_]\w*)*):\s*(.*)$", ln.strip())
        if ind == base and re.fullmatch(r"(?:[A-Za-z_]\w*,\s*)+", ln.strip() + " "):
            pending += [n.strip() for n in ln.split(",") if n.strip()]
            continue
        if ind == base and m:
            names = pending + [n.strip() for n in m.group(1).split(",")]
            pending = []
            for n in names:
                out[n] = m.group(2).strip()
        elif names:  # continuation (deeper indent, or a wrapped list of names)
            for n in names:
                out[n] = f"{out[n]} {ln.strip()}".strip()
    return out


def summary(cls: type) -> str:
    """The docstring's text before its first Google section, one paragraph."""
    doc = inspect.cleandoc(cls.__doc__ or "")
    head = re.split(r"\n\s*(?:Attributes|Args|Returns|Raises|Example|Examples):\s*\n", doc, maxsplit=1)[0]
    return " ".join(head.split())


# ---------------------------------------------------------------------------
# Types and defaults
# ---------------------------------------------------------------------------


def _dataclass_args(tp: Any) -> list[type]:
    """The dataclasses a field type holds: ``X``, ``X | None``, ``tuple[X, ...]``, ``dict[str, X]``."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return [tp]
    if origin in (typing.Union, types.UnionType, tuple, dict):
        return [c for a in args if a is not type(None) and a is not Ellipsis for c in _dataclass_args(a)]
    return []


def type_name(tp: Any) -> str:
    """A short, YAML-minded spelling of a field type."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is type(None):
        return "null"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(type_name(a) for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {type_name(args[0])}"
        return "[" + ", ".join(type_name(a) for a in args) + "]"
    if origin is dict:
        return f"mapping {type_name(args[0])} -> {type_name(args[1])}"
    if tp is Any:
        return "any"
    if dataclasses.is_dataclass(tp):
        return f"section {tp.__name__}"
    return getattr(tp, "__name__", str(tp))


def default_text(f: dataclasses.Field) -> str:
    """The field's default as YAML flow text (``—`` when the field is required)."""
    import yaml

    from rise_formation_env.sim.config import to_dict

    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        value = f.default_factory()  # type: ignore[misc]
    else:
        return "required"
    if dataclasses.is_dataclass(value):
        return "(section)"
    text = yaml.safe_dump(to_dict(value), default_flow_style=True, width=10**6).strip()
    if text.endswith("\n..."):
        text = text[:-4].strip()
    text = text.removesuffix("...").strip()
    return f"`{text}`"


# ---------------------------------------------------------------------------
# The config reference
# ---------------------------------------------------------------------------


def anchor(path: str) -> str:
    """The HTML id of a config section's heading (``randomize.reference`` -> ``key-randomize-reference``)."""
    return "key-" + (re.sub(r"[^a-z0-9]+", "-", path.lower()).strip("-") or "top")


def _section(path: str, cls: type, level: int) -> list[str]:
    hints = typing.get_type_hints(cls)
    docs = attribute_docs(cls)
    out = [f"{'#' * level} `{path}` {{#{anchor(path)}}}" if path else f"{'#' * level} Top level {{#{anchor(path)}}}",
           ""]
    out += [f"{rst_to_markdown(summary(cls))} (`{cls.__module__}.{cls.__qualname__}`)", ""]
    out += ["| key | type | default | meaning |", "|---|---|---|---|"]
    subs: list[tuple[str, type]] = []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        key = f"{path}.{f.name}" if path else f.name
        desc = docs.get(f.name, "")
        for sub in _dataclass_args(tp):
            origin = typing.get_origin(tp)
            if origin is tuple:
                subs.append((f"{key}[]", sub))
            elif origin is dict:
                subs.append((f"{key}.<name>", sub))
            else:
                subs.append((key, sub))
        if _dataclass_args(tp):
            what = "entries" if typing.get_origin(tp) in (tuple, dict) else "section"
            desc = f"{desc} ({what}: [`{subs[-1][0]}`](#{anchor(subs[-1][0])}))" if desc and not \
                desc.startswith("the sections") else f"{what}: [`{subs[-1][0]}`](#{anchor(subs[-1][0])})"
        if not desc:
            raise ValueError(f"{cls.__qualname__}.{f.name}: no entry in the docstring's Attributes: section")
        cells = [f"`{f.name}`", escape_cell(type_name(tp)), escape_cell(default_text(f)),
                 escape_cell(rst_to_markdown(desc))]
        out.append("| " + " | ".join(cells) + " |")
    out.append("")
    for sub_path, sub in subs:
        out += _section(sub_path, sub, min(level + 1, 4) if "." in sub_path or "[" in sub_path else level)
    return out


def config_reference() -> str:
    """Every scenario-file key, one table per section, from :class:`ScenarioConfig` down."""
    from rise_formation_env.sim.config import ScenarioConfig

    return "\n".join(_section("", ScenarioConfig, 3))


# ---------------------------------------------------------------------------
# Other tables
# ---------------------------------------------------------------------------


def _field_table(fields: Any, per_slot: bool = False) -> str:
    rows = ["| field | size | unit | content |", "|---|---|---|---|"]
    for name, size, unit, doc in fields:
        shown = (f"{size}k" if size > 1 else "k") if per_slot else size
        rows.append(f"| `{name}` | {shown} | {escape_cell(unit) or '—'} | {escape_cell(rst_to_markdown(doc))} |")
    return "\n".join(rows)


def observation_fields() -> str:
    from rise_formation_env.sim.core import OBSERVATION_FIELDS

    return _field_table(OBSERVATION_FIELDS)


def knn_observation_fields() -> str:
    from rise_formation_env.sim import layouts

    return _field_table(layouts.KNN_FIELDS, per_slot=True)


def scenarios() -> str:
    from rise_formation_env import available_scenarios, load_scenario

    rows = ["| scenario | agents | episode | description |", "|---|---|---|---|"]
    for name in available_scenarios():
        cfg = load_scenario(name)
        length = cfg.sim.max_cycles * cfg.sim.dt * cfg.sim.physics_steps_per_action
        agents = ", ".join(cfg.controlled) if cfg.controlled is not None else "all robots"
        rows.append(f"| `{name}` | {agents} | {length:g} s, {cfg.action.mode} | {escape_cell(cfg.description)} |")
    return "\n".join(rows)


def controllers() -> str:
    from rise_formation_env.controllers import VARIANTS, _REGISTRY

    rows = ["| controller | class | variant | parameters the variant sets |", "|---|---|---|---|"]
    for name, variants in VARIANTS.items():
        cls = _REGISTRY[name]
        for k, (variant, params) in enumerate(variants.items()):
            shown = ", ".join(f"`{p}={v!r}`" for p, v in params.items()) or "— (the laws as printed)"
            first = (f"`{name}`", f"`{cls.__name__}`") if k == 0 else ("", "")
            rows.append(f"| {first[0]} | {first[1]} | `{variant}` | {escape_cell(shown)} |")
    return "\n".join(rows)


def feature_fields() -> str:
    from rise_formation_env.learning.features import feature_table

    return feature_table()


def aliases() -> str:
    from rise_formation_env.sim.config import ALIASES

    rows = ["| keyword | config field |", "|---|---|"]
    rows += [f"| `{k}` | `{v}` |" for k, v in ALIASES.items()]
    return "\n".join(rows)


GENERATORS: dict[str, Callable[[], str]] = {
    "config-reference": config_reference,
    "observation-fields": observation_fields,
    "knn-observation-fields": knn_observation_fields,
    "scenarios": scenarios,
    "controllers": controllers,
    "aliases": aliases,
    "feature-fields": feature_fields,
}


def render(markdown: str, where: str = "page") -> str:
    """``markdown`` with every ``<!-- gen:NAME -->`` marker line replaced by its table."""

    def sub(m: re.Match) -> str:
        name = m.group(1)
        if name not in GENERATORS:
            raise ValueError(f"{where}: unknown generated table {name!r}; known: {sorted(GENERATORS)}")
        return GENERATORS[name]().rstrip()

    return _MARKER.sub(sub, markdown)


_SPACED_REF = re.compile(r"\]([ \t]+)\[([^\]\[]+)\]")


def commonmark_brackets(markdown: str) -> str:
    """``NN [15] [paper]`` stays text, as CommonMark (GitHub) reads it.

    Python-Markdown takes ``[a] [b]`` (a space between the brackets) for a reference link to ``b``,
    and mkdocs-autorefs then reports ``b`` as an unknown cross-reference; CommonMark allows no
    space there. Outside code, the second bracket pair of such a sequence is escaped.
    """
    out, fence = [], False
    for ln in markdown.split("\n"):
        if ln.lstrip().startswith(("```", "~~~")):
            fence = not fence
        if not fence and "] [" in ln.replace("\t", " "):
            parts = re.split(r"(`+[^`]*`+)", ln)
            ln = "".join(p if p.startswith("`") else _SPACED_REF.sub(r"]\1\\[\2\\]", p) for p in parts)
        out.append(ln)
    return "\n".join(out)


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:  # noqa: D103 (MkDocs hook)
    return commonmark_brackets(render(markdown, page.file.src_path))
