"""The docs' generated pages, written at build time by the ``mkdocs-gen-files`` plugin (``mkdocs.yml``), never
committed, so they cannot drift from what they describe:

- ``reference/config.md``: every field of the config dataclasses under `pico_dist.train.config.JobConfig` (the YAML
  schema `pico_dist.train.config.load_config` reads), with its YAML key, type, default and attribute docstring, all
  read statically by griffe (nothing is imported);
- ``benchmarks.md``: a section per ``benchmarks/results/**/*.json`` with its figures and the machine, date, commit
  and CPU flags it recorded. A date or commit the file lacks is taken from git, labelled as such ("committed in
  <sha7> on <date>": the commit that last changed the file, not the measurement's own stamp); "not recorded" where
  git cannot say (no git, an untracked file) and for a machine or CPU flags the file lacks.

The functions above `main` are pure but for `git_stamp`, which asks git (tests/test_docs.py calls them).
"""

from __future__ import annotations

import ast
import json
import math
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import griffe
import yaml

ROOT = Path(__file__).resolve().parents[1]
#: The dataclass whose fields are the config's top-level sections.
CONFIG_ROOT = "pico_dist.train.config.JobConfig"
NOT_RECORDED = "not recorded"
UNDOCUMENTED = "*undocumented*"
#: The facts every benchmark figure is read with; `benchmarks/_results.py` writes them (top level or in a block).
FACTS = ("machine", "date", "commit", "cpu_flags")
FACT_BLOCKS = ("facts", "meta", "machine")
#: Rows of figures shown per results file; the rest stay in the file (the page says how many).
MAX_ROWS = 150
#: A list of at most this many scalars is shown whole, a longer one as its length and range.
MAX_INLINE = 8
#: Records with at most this many figures become the rows of one table.
MAX_COLUMNS = 14
PAIRS = ("figure", "value")


# ---------------------------------------------------------------------------------------------- config reference


@dataclass(frozen=True)
class ConfigField:
    key: str  # the YAML key path, e.g. "train.optimizer.lr"
    type: str
    default: str
    doc: str | None  # the attribute docstring, None when the field has none


@dataclass(frozen=True)
class ConfigSection:
    key: str  # "" for the root, else e.g. "data.augment"
    path: str  # the dataclass, e.g. "pico_dist.data.config.AugmentConfig"
    doc: str | None
    fields: list[ConfigField]


def load_package(name: str = "pico_dist", search_paths: list[Path] | None = None) -> griffe.Module:
    """The package, read statically (no import, so no torch)."""
    return griffe.load(name, search_paths=[str(p) for p in (search_paths or [ROOT])], allow_inspection=False)


def resolve(package: griffe.Module, path: str | None) -> griffe.Object | None:
    """The object at a dotted path inside ``package`` (through re-exports), or None (a builtin, another package)."""
    if not path or not path.startswith(package.path + "."):
        return None
    try:
        obj = package[path.removeprefix(package.path + ".")]
        return obj.final_target if obj.is_alias else obj
    except (KeyError, griffe.AliasResolutionError, griffe.CyclicAliasError):
        return None


def is_dataclass(obj: griffe.Object | None) -> bool:
    return obj is not None and obj.is_class and "dataclass" in obj.labels


def type_text(package: griffe.Module, annotation: Any) -> str:
    """The annotation as written; a type alias defined in the package (``Encoder``) shows what it stands for."""
    target = resolve(package, getattr(annotation, "canonical_path", None))
    if target is not None and target.is_attribute and target.value is not None:
        return f"{annotation} = {target.value}"
    return str(annotation)


def default_text(value: Any) -> str:
    """The default as YAML writes it (``null``, ``false``, ``[TEST, TEST_OCC]``); ``field(default_factory=...)``
    shows the value the factory makes."""
    if value is None:
        return "required"
    text = str(value)
    if getattr(value, "function", None) is not None and str(value.function) == "field":
        for arg in value.arguments:
            if getattr(arg, "name", None) == "default":
                text = str(arg.value)
            if getattr(arg, "name", None) == "default_factory":
                body = getattr(arg.value, "body", None)  # a lambda
                text = str(body) if body is not None else {"dict": "{}", "list": "[]"}.get(str(arg.value), text)
    try:
        return yaml.safe_dump(ast.literal_eval(text), default_flow_style=True, width=1000).replace("\n...", "").strip()
    except (ValueError, SyntaxError):
        return text


def clean_doc(doc: griffe.Docstring | None) -> str | None:
    return " ".join(doc.value.split()) if doc is not None and doc.value.strip() else None


def config_sections(package: griffe.Module, root: str = CONFIG_ROOT) -> list[ConfigSection]:
    """Every dataclass of the schema, depth first from ``root``; a field whose type is a dataclass is a section."""
    sections: list[ConfigSection] = []

    def walk(cls: griffe.Class, key: str) -> None:
        fields, nested = [], []
        for name, member in cls.all_members.items():
            if not member.is_attribute or "instance-attribute" not in member.labels:
                continue
            if member.annotation is None or "ClassVar" in str(member.annotation):  # not a dataclass field
                continue
            sub_key = f"{key}.{name}" if key else name
            target = resolve(package, getattr(member.annotation, "canonical_path", None))
            if is_dataclass(target):
                nested.append((target, sub_key))
                continue
            fields.append(
                ConfigField(
                    sub_key,
                    type_text(package, member.annotation),
                    default_text(member.value),
                    clean_doc(member.docstring),
                )
            )
        sections.append(ConfigSection(key, cls.path, clean_doc(cls.docstring), fields))
        for target, sub_key in nested:
            walk(target, sub_key)

    root_cls = resolve(package, root)
    if not is_dataclass(root_cls):
        raise ValueError(f"{root}: not a dataclass in {package.path}")
    walk(root_cls, "")
    return sections


def cell(text: str) -> str:
    """Text that fits one Markdown table cell."""
    return " ".join(str(text).split()).replace("|", "\\|")


def code(text: str) -> str:
    """Text as inline code in a table cell (a pipe inside backticks does not split the cell)."""
    text = " ".join(str(text).split())
    return f"`` {text} ``" if "`" in text else f"`{text}`"


def config_page(sections: list[ConfigSection]) -> str:
    lines = [
        "# Config reference",
        "",
        "Generated from the config dataclasses when the docs are built (`docs/gen_pages.py`): each field's YAML key,",
        "type, default and the docstring written under it in the code. A YAML file sets a key by nesting",
        "(`train:`, `optimizer:`, then `lr: 0.001`); the command line by its dotted path",
        "(`train.optimizer.lr=0.001`); see",
        f"[Training and configs](../training.md). The schema is `{sections[0].path}`; its sections:",
        ", ".join(f"[`{s.key}`](#{s.key})" for s in sections if s.key and s.fields) + ".",
        "",
    ]
    for section in sections:
        if not section.fields:  # the root: its fields are the sections
            continue
        title, anchor_id = (f"`{section.key}`", section.key) if section.key else ("Top-level keys", "top-level")
        doc = f"`{section.path}`" + (f": {section.doc}" if section.doc else "")
        lines += [f"## {title} {{#{anchor_id}}}", "", doc]
        lines += ["", "| key | type | default | description |", "| --- | --- | --- | --- |"]
        for f in section.fields:
            anchor = f'<a id="{f.key}"></a>'
            lines.append(
                f"| {anchor}{code(f.key)} | {code(f.type)} | {code(f.default)} | {cell(f.doc or UNDOCUMENTED)} |"
            )
        lines.append("")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- benchmarks page


def fact_text(value: Any) -> str:
    if isinstance(value, dict):
        return ", ".join(f"{k} {fact_text(v)}" for k, v in value.items())
    if isinstance(value, list):
        return ", ".join(map(str, value)) if value else "(none of the listed flags)"
    return str(value)


@dataclass(frozen=True)
class GitStamp:
    """The commit that last changed a file, and its date (``%cs``: YYYY-MM-DD); ``changed``: the work tree's file
    differs from it."""

    commit: str
    date: str
    changed: bool = False

    def label(self) -> str:
        """How the page shows it: never as the measurement's own date or commit."""
        return f"committed in {self.commit[:7]} on {self.date}" + (", changed since" if self.changed else "")


def git_stamp(path: Path, git: str = "git") -> GitStamp | None:
    """``git log -1 --format=%H %cs -- path`` run in the file's folder; None when git is missing or fails, the
    folder is no repository or the file is untracked (nothing committed)."""
    try:
        log = subprocess.run(
            [git, "log", "-1", "--format=%H %cs", "--", path.name],
            cwd=path.parent,
            capture_output=True,
            text=True,
            timeout=30,
        )
        if log.returncode != 0 or len(log.stdout.split()) != 2:
            return None
        status = subprocess.run(
            [git, "status", "--porcelain", "--", path.name], cwd=path.parent, capture_output=True, text=True, timeout=30
        )
    except (OSError, subprocess.SubprocessError):
        return None
    commit, date = log.stdout.split()
    return GitStamp(commit, date, changed=status.returncode == 0 and bool(status.stdout.strip()))


def result_facts(result: Any, committed: GitStamp | None = None) -> dict[str, str]:
    """machine, date, commit and cpu_flags as the result recorded them (top level first, then a facts block);
    a date or commit it lacks is ``committed``'s label when given (the file's last commit), NOT_RECORDED for
    anything else it lacks. A result with no ``machine`` but ``platform``/``cpu_count`` gives those."""
    if not isinstance(result, dict):
        result = {}
    blocks = [result] + [result[b] for b in FACT_BLOCKS if isinstance(result.get(b), dict)]
    facts: dict[str, str] = {}
    for key in FACTS:
        found = [b[key] for b in blocks if b.get(key) not in (None, "")]
        if found:
            facts[key] = fact_text(found[0])
    if "machine" not in facts:
        parts = {k: result[k] for k in ("platform", "cpu_count") if k in result}
        if parts:
            facts["machine"] = fact_text(parts)
    if committed is not None:
        for key in ("date", "commit"):
            facts.setdefault(key, committed.label())
    return {key: facts.get(key, NOT_RECORDED) for key in FACTS}


def value_text(value: Any) -> str:
    if isinstance(value, bool) or value is None:
        return json.dumps(value)
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else str(value)
    return str(value)


def join(prefix: str, key: Any) -> str:
    return f"{prefix}[{key}]" if isinstance(key, int) else f"{prefix}.{key}" if prefix else str(key)


def flatten(value: Any, prefix: str = "") -> list[tuple[str, str, str]]:
    """(parent key, leaf key, shown value) for every figure; a short list of scalars is one figure, a long one its
    length and range."""
    if isinstance(value, dict | list) and not is_scalar_list(value):
        items = value.items() if isinstance(value, dict) else enumerate(value)
        rows = []
        for k, v in items:
            if isinstance(v, dict | list) and not is_scalar_list(v):
                rows += flatten(v, join(prefix, k))
            else:
                rows.append((prefix, str(k) if isinstance(value, dict) else f"[{k}]", shown(v)))
        return rows
    return [(prefix, "", shown(value))]


def is_scalar_list(value: Any) -> bool:
    return isinstance(value, list) and all(not isinstance(v, dict | list) for v in value)


def shown(value: Any) -> str:
    if not isinstance(value, list):
        return value_text(value)
    if len(value) <= MAX_INLINE:
        return ", ".join(value_text(v) for v in value) or "(empty)"
    numbers = [v for v in value if isinstance(v, int | float) and not isinstance(v, bool)]
    span = f", from {value_text(min(numbers))} to {value_text(max(numbers))}" if numbers else ""
    return f"{len(value)} values{span}"


def figure_blocks(rows: list[tuple[str, str, str]]) -> list[tuple[tuple[str, ...], list[list[str]]]]:
    """Tables of the figures: consecutive records with the same keys (e.g. one per batch size) become the rows of
    one table, headed by those keys; the other figures are (figure, value) rows."""
    groups: list[tuple[str, list[tuple[str, str]]]] = []
    for parent, leaf, text in rows:
        if groups and groups[-1][0] == parent:
            groups[-1][1].append((leaf, text))
        else:
            groups.append((parent, [(leaf, text)]))
    blocks: list[tuple[tuple[str, ...], list[list[str]]]] = []
    for parent, items in groups:
        header = ("", *(leaf for leaf, _ in items))
        if blocks and len(items) > 1 and blocks[-1][0] == header:
            blocks[-1][1].append([parent, *(t for _, t in items)])
        elif 1 < len(items) <= MAX_COLUMNS and len(groups) > 1:
            blocks.append((header, [[parent, *(t for _, t in items)]]))
        else:
            blocks.append((PAIRS, [[join(parent, leaf) if leaf else parent, t] for leaf, t in items]))
    merged: list[tuple[tuple[str, ...], list[list[str]]]] = []
    for header, table in blocks:
        if header != PAIRS and len(table) == 1:  # a lone record: one figure a row
            header, table = PAIRS, [[join(table[0][0], h), t] for h, t in zip(header[1:], table[0][1:], strict=True)]
        if merged and header == PAIRS and merged[-1][0] == PAIRS:
            merged[-1][1].extend(table)
        else:
            merged.append((header, table))
    return merged


def markdown_table(header: tuple[str, ...], table: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(code(h) if h and header != PAIRS else h for h in header) + " |"]
    lines.append("|" + " --- |" * len(header))
    for row in table:
        key = code(row[0]) if row[0] else "(the file)" if header == PAIRS else ""
        lines.append("| " + " | ".join([key, *(cell(v) for v in row[1:])]) + " |")
    return lines


def anchor(rel_path: str) -> str:
    """The section's id: the path under benchmarks/results/ without ``.json``, ``/`` as ``-``."""
    return rel_path.removesuffix(".json").replace("/", "-")


def result_section(rel_path: str, result: Any, committed: GitStamp | None = None) -> str:
    facts = result_facts(result, committed)
    lines = [f"## {rel_path} {{#{anchor(rel_path)}}}", ""]
    lines += [f"- **{key.replace('_', ' ')}**: {cell(facts[key])}" for key in FACTS]
    if isinstance(result, dict):
        result = {k: v for k, v in result.items() if k not in set(FACTS) | {"facts", "meta"}}
    rows = flatten(result)
    for header, table in figure_blocks(rows[:MAX_ROWS]):
        lines += ["", *markdown_table(header, table)]
    if len(rows) > MAX_ROWS:
        lines += ["", f"The file holds {len(rows) - MAX_ROWS} more figures than shown here."]
    return "\n".join(lines) + "\n"


def benchmarks_page(results_dir: Path, stamp: Callable[[Path], GitStamp | None] = git_stamp) -> str:
    """The page; ``stamp(path)`` gives a file's `GitStamp` or None (`git_stamp`; the tests pass their own)."""
    lines = [
        "# Benchmarks",
        "",
        "Generated from `benchmarks/results/**/*.json` when the docs are built (`docs/gen_pages.py`): each section is",
        "one file, with the machine, date, commit and CPU flags it recorded and every figure in it (floats to four",
        "significant digits). Where a file recorded no date or commit, the page gives the commit that last changed",
        'the file and its date ("committed in ... on ..."): when the file was committed, not when it was measured.',
        "The CPU flags are those that set the training speed: `avx512_bf16` or `amx_bf16` mean native bf16",
        "(`train.precision.mixed_precision=bf16` trains in bf16 there, in fp32 elsewhere). Figures from different",
        "machines or loads are not comparable: compare ratios within one file. What each script measures and how to",
        "run it:",
        "[Running the benchmarks](running-benchmarks.md).",
        "",
    ]
    paths = sorted(results_dir.rglob("*.json")) if results_dir.is_dir() else []
    if not paths:
        lines.append(f"No results: `{results_dir.name}/` holds no JSON file.")
    for path in paths:
        rel = path.relative_to(results_dir).as_posix()
        try:
            result = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            lines += [f"## {rel} {{#{anchor(rel)}}}", "", f"Unreadable: {cell(str(e))}", ""]
            continue
        lines.append(result_section(rel, result, stamp(path)))
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- the build


def main() -> None:
    import mkdocs_gen_files

    with mkdocs_gen_files.open("reference/config.md", "w") as f:
        f.write(config_page(config_sections(load_package())))
    with mkdocs_gen_files.open("benchmarks.md", "w") as f:
        f.write(benchmarks_page(ROOT / "benchmarks" / "results"))


if __name__ in {"__main__", "<run_path>"}:  # run by mkdocs-gen-files (runpy.run_path), not on import
    main()
