"""The docs: the generated config reference holds every config field with its docstring, the benchmarks page a
section per results file with the machine and date it recorded (where it recorded none, the file's last commit,
labelled as such), the README stays short and starts with the two commands, and the site builds with
``mkdocs build --strict`` (broken links and anchors fail)."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import typing
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def _load_generator():
    spec = importlib.util.spec_from_file_location("gen_pages", ROOT / "docs" / "gen_pages.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["gen_pages"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


gen = _load_generator()


@pytest.fixture(scope="module")
def sections():
    return gen.config_sections(gen.load_package())


# ---------------------------------------------------------------------------------------------- config reference


def _runtime_keys(cls: type, prefix: str = "") -> set[str]:
    """Every leaf key of the schema, walked at runtime: what `load_config` accepts (independent of griffe)."""
    keys: set[str] = set()
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}{f.name}"
        tp = hints[f.name]
        keys |= _runtime_keys(tp, key + ".") if dataclasses.is_dataclass(tp) else {key}
    return keys


def _row(page: str, key: str) -> str:
    (row,) = [line for line in page.splitlines() if line.startswith(f'| <a id="{key}"></a>')]
    return row


def test_every_config_field_is_in_the_reference_with_its_docstring(sections) -> None:
    from pico_dist.train.config import JobConfig

    fields = [f for s in sections for f in s.fields]
    assert {f.key for f in fields} == _runtime_keys(JobConfig)
    page = gen.config_page(sections)
    for f in fields:
        row = _row(page, f.key)
        assert gen.cell(f.doc) in row if f.doc else gen.UNDOCUMENTED in row, f.key
    assert "[`data.augment`](#data.augment)" in page and "{#train}" in page
    assert _row(page, "eval.splits").count("`[TEST, TEST_OCC]`") == 1  # a default_factory's value, as YAML


FAKE_SCHEMA = '''
from dataclasses import dataclass, field
from typing import Literal

import not_installed_anywhere  # read statically: nothing is imported

Mode = Literal["a", "b"]


@dataclass
class Base:
    size: int = 224
    """Side of the crop,
    px."""


@dataclass
class Inner:
    depth: int | None = None


@dataclass
class Section(Base):
    """The section."""

    inner: Inner = field(default_factory=Inner)
    mode: Mode = "a"
    """a | b."""
    names: list[str] = field(default_factory=lambda: ["x", "y"])
    flag: bool = False

    @property
    def twice(self) -> int:
        return 2 * self.size


@dataclass
class Root:
    section: Section = field(default_factory=Section)
'''


def test_the_reference_reads_attribute_docstrings_statically(tmp_path) -> None:
    pkg = tmp_path / "fakecfg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "schema.py").write_text(FAKE_SCHEMA)
    package = gen.load_package("fakecfg", [tmp_path])
    found = gen.config_sections(package, "fakecfg.schema.Root")
    assert [(s.key, s.doc) for s in found] == [("", None), ("section", "The section."), ("section.inner", None)]
    by_key = {f.key: f for s in found for f in s.fields}
    assert list(by_key) == ["section.size", "section.mode", "section.names", "section.flag", "section.inner.depth"]
    assert by_key["section.size"] == gen.ConfigField("section.size", "int", "224", "Side of the crop, px.")
    assert by_key["section.mode"].type == "Mode = Literal['a', 'b']" and by_key["section.mode"].doc == "a | b."
    assert by_key["section.names"].default == "[x, y]" and by_key["section.flag"].default == "false"
    assert by_key["section.inner.depth"] == gen.ConfigField("section.inner.depth", "int | None", "null", None)
    page = gen.config_page(found)
    assert gen.UNDOCUMENTED in _row(page, "section.flag") and "a \\| b." in _row(page, "section.mode")


# ---------------------------------------------------------------------------------------------- benchmarks page


def _section(page: str, rel: str) -> str:
    start = page.index(f"## {rel} {{#{gen.anchor(rel)}}}")
    end = page.find("\n## ", start + 1)
    return page[start : end if end > 0 else None]


def test_each_results_file_has_a_section_with_its_machine_and_date() -> None:
    paths = sorted(RESULTS.rglob("*.json"))
    assert paths, "no committed results"
    page = gen.benchmarks_page(RESULTS)
    for path in paths:
        committed = gen.git_stamp(path)
        rel = path.relative_to(RESULTS).as_posix()
        section = _section(page, rel)
        result = json.loads(path.read_text())
        blocks = [result] + [result[b] for b in ("facts", "meta") if isinstance(result, dict) and b in result]
        for fact in ("machine", "date", "commit"):
            value = next((b[fact] for b in blocks if isinstance(b, dict) and b.get(fact)), None)
            line = next(x for x in section.splitlines() if x.startswith(f"- **{fact}**: "))
            if value:
                assert all(str(v) in line for v in (value.values() if isinstance(value, dict) else [value])), rel
            elif fact != "machine" and committed is not None:  # the file's last commit, labelled as such
                assert line.endswith(committed.label()) and line.startswith(f"- **{fact}**: committed in "), rel
            elif fact != "machine" or not (isinstance(result, dict) and {"platform", "cpu_count"} & set(result)):
                assert line.endswith(gen.NOT_RECORDED), (rel, fact)  # said, not invented


def test_result_facts_are_read_where_they_are_and_never_invented() -> None:
    flags = ["amx_bf16", "avx512_bf16"]
    top = {"machine": "x86_64, 2 CPUs", "date": "2026-12-18", "commit": "abc1234", "cpu_flags": flags, "fps": 35.26}
    assert gen.result_facts(top) == {
        "machine": "x86_64, 2 CPUs",
        "date": "2026-12-18",
        "commit": "abc1234",
        "cpu_flags": "amx_bf16, avx512_bf16",
    }
    nested = {"facts": {"date": "2026-12-21", "machine": "x86_64", "cpu_flags": []}, "value": 1}
    assert gen.result_facts(nested) == {
        "machine": "x86_64",
        "date": "2026-12-21",
        "commit": gen.NOT_RECORDED,
        "cpu_flags": "(none of the listed flags)",
    }
    assert gen.result_facts({"machine": {"cpu_count": 2, "torch": "2.14.1"}})["machine"] == "cpu_count 2, torch 2.14.1"
    platform = {"platform": "Linux-x86_64", "cpu_count": 2}
    assert gen.result_facts(platform)["machine"] == "platform Linux-x86_64, cpu_count 2"
    assert set(gen.result_facts([{"a": 1}]).values()) == set(gen.result_facts({"a": 1}).values()) == {gen.NOT_RECORDED}


def _git(repo: Path, *args: str, date: str = "2026-12-20T10:00:00+00:00") -> str:
    env = {**os.environ, "GIT_AUTHOR_DATE": date, "GIT_COMMITTER_DATE": date, "GIT_CONFIG_GLOBAL": os.devnull}
    ident = ["-c", "user.name=t", "-c", "user.email=t@example.com", "-c", "commit.gpgsign=false"]
    run = subprocess.run(["git", *ident, *args], cwd=repo, env=env, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    return run.stdout.strip()


@pytest.mark.skipif(not shutil.which("git"), reason="no git here")
def test_a_file_without_date_or_commit_gets_its_last_commit_labelled_as_such(tmp_path) -> None:
    repo, results = tmp_path / "repo", tmp_path / "repo" / "benchmarks" / "results"
    results.mkdir(parents=True)
    _git(repo, "init", "-q")
    (results / "bare.json").write_text(json.dumps({"fps": 35.26}))
    (results / "stamped.json").write_text(json.dumps({"date": "2026-12-01", "commit": "abc1234", "fps": 1.0}))
    _git(repo, "add", ".")
    _git(repo, "commit", "-q", "-m", "results")
    sha = _git(repo, "rev-parse", "HEAD")
    (results / "untracked.json").write_text(json.dumps({"fps": 2.0}))

    stamp = gen.git_stamp(results / "bare.json")
    assert stamp == gen.GitStamp(sha, "2026-12-20") and stamp.label() == f"committed in {sha[:7]} on 2026-12-20"
    assert gen.git_stamp(results / "untracked.json") is None
    assert gen.git_stamp(results / "bare.json", git="no-such-git-here") is None  # git unavailable
    page = gen.benchmarks_page(results)
    bare, stamped, untracked = (_section(page, f"{n}.json") for n in ("bare", "stamped", "untracked"))
    assert f"- **date**: committed in {sha[:7]} on 2026-12-20" in bare
    assert f"- **commit**: committed in {sha[:7]} on 2026-12-20" in bare
    assert "- **machine**: not recorded" in bare and "- **cpu flags**: not recorded" in bare
    assert "- **date**: 2026-12-01" in stamped and "- **commit**: abc1234" in stamped  # its own stamp wins
    assert "- **date**: not recorded" in untracked and "- **commit**: not recorded" in untracked
    offline = _section(gen.benchmarks_page(results, stamp=lambda p: gen.git_stamp(p, git="no-such-git")), "bare.json")
    assert "- **date**: not recorded" in offline and "committed in" not in offline
    (results / "bare.json").write_text(json.dumps({"fps": 36.0}))  # changed after its commit: said so
    assert "- **commit**: committed in " + sha[:7] + " on 2026-12-20, changed since" in gen.benchmarks_page(results)
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "x.json").write_text("{}")
    in_a_repo = subprocess.run(["git", "rev-parse"], cwd=outside, capture_output=True, timeout=60).returncode == 0
    assert in_a_repo or gen.git_stamp(outside / "x.json") is None  # no repository


def test_a_result_section_shows_its_figures() -> None:
    result = {
        "date": "2026-12-18",
        "threads": 2,
        "load": [1.4412, 1.5, 1.8],
        "per_frame_ms": list(range(100)),
        "batch_1": {"torch": {"ms": 111.66, "fps": 8.953}, "ort": {"ms": 35.67, "fps": 28.03}},
        "ok": True,
    }
    section = gen.result_section("latency.json", result)
    assert section.startswith("## latency.json {#latency}")
    assert "- **date**: 2026-12-18" in section and "- **commit**: not recorded" in section
    for row in ("| `threads` | 2 |", "| `load` | 1.441, 1.5, 1.8 |", "| `per_frame_ms` | 100 values, from 0 to 99 |"):
        assert row in section
    assert "|  | `ms` | `fps` |" in section and "| `batch_1.ort` | 35.67 | 28.03 |" in section  # records as rows
    assert "| `ok` | true |" in section


# ---------------------------------------------------------------------------------------------- README and site


def test_the_readme_is_short_and_starts_with_the_two_commands() -> None:
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 250
    assert lines[0].startswith("# ") and lines[1] == "" and lines[2] == "```", "the commands come first"
    assert lines[3].startswith("make demo ") and lines[4].startswith("make test ") and lines[5] == "```"
    targets = re.findall(r"^(\w[\w-]*):", (ROOT / "Makefile").read_text(), re.M)
    assert {"demo", "test"} <= set(targets)


def test_the_readmes_links_point_at_files_of_the_repository() -> None:
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", (ROOT / "README.md").read_text())
    local = [link for link in links if "://" not in link]
    assert local and all((ROOT / link).exists() for link in local), [x for x in local if not (ROOT / x).exists()]


def test_the_site_builds_strictly(tmp_path) -> None:
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "DISABLE_MKDOCS_2_WARNING": "true"}
    run = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-4000:]
    for page in ("index.html", "reference/config/index.html", "benchmarks/index.html", "design/metrics/index.html"):
        assert (tmp_path / "site" / page).is_file(), page
    assert not list((tmp_path / "site").rglob("*.py")), "the generator is not published"


def test_the_code_cites_design_notes_that_are_in_the_repository() -> None:
    files = [p for d in ("pico_dist", "tests", "benchmarks", "sweeps", "scripts") for p in (ROOT / d).rglob("*.py")]
    texts = {p: p.read_text() for p in files}
    old = "DESIGN " + "§"  # the notes that lived outside the repository
    assert not [p for p, t in texts.items() if old in t], "cite the page under docs/design/ instead"
    cited = {m for t in texts.values() for m in re.findall(r"docs/design/[\w-]+\.md", t)}
    assert cited and all((ROOT / c).is_file() for c in cited), sorted(cited)
